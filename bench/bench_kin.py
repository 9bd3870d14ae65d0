"""Benchmarks of the Rust geometry core against reference implementations, side by side.

Run by hand (never part of the tests): ``tools/dev.sh bench`` or
``python bench/bench_kin.py [--quick] [--baseline LIB]``. Prints throughput and the ratio
ours / reference. Goals on the 2-core CPU machine: >= 1 M rays/s, >= 500k signed-distance
points/s, >= 50k gripper poses/s on a 20k-face mesh; Lie-group ops >= 10x vectorised numpy/scipy.

``--baseline LIB`` also times a build of the extension from another commit, side by side (calls
interleaved, best of five, so that load on the machine hits both alike). Build one with
``git worktree add /tmp/base <commit> && cd /tmp/base && cargo build --release -p cgdf-py`` and
pass ``/tmp/base/target/release/lib_kin.so`` (or wherever ``CARGO_TARGET_DIR`` put it).
"""

from __future__ import annotations

import argparse
import time

import fcl
import igl
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from cgdf import kin


def query_points(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    """``n`` points near the 0.5 m sphere's surface (where SDF training samples live), and
    ``n`` uniform in a box, which puts many deep inside, where every face is almost equally far
    and a BVH prunes little."""
    radial = rng.normal(size=(n, 3))
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    return {"near surface": radial * rng.uniform(0.45, 0.55, size=(n, 1)),
            "uniform in box": rng.uniform(-0.8, 0.8, size=(n, 3))}

def best_of(fn, repeat=3):
    """Best wall time of ``repeat`` calls (s)."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def best_of_pair(a, b, repeat=5):
    """Best wall times of ``a`` and ``b``, called alternately ``repeat`` times each (s)."""
    ta, tb = [], []
    for _ in range(repeat):
        for fn, times in ((a, ta), (b, tb)):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
    return min(ta), min(tb)


def load_extension(path):
    """The ``_kin`` extension module built at ``path`` (another build of this crate)."""
    import importlib.machinery
    import importlib.util

    loader = importlib.machinery.ExtensionFileLoader("_kin", str(path))
    spec = importlib.util.spec_from_file_location("_kin", str(path), loader=loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def baseline_rows(base, sphere, rng, scale):
    """This build against ``base`` on the same inputs, raw extension calls on both sides."""
    from cgdf import _kin

    V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces, dtype=np.int64)
    ours, theirs = _kin.Mesh(V, F), base.Mesh(V, F)
    print(f"\nagainst the baseline build (same inputs; ours: sign_method {ours.sign_method})")
    n = int(1_000_000 * scale)
    o, d = rng.uniform(-1, 1, size=(n, 3)), rng.normal(size=(n, 3))
    a, b = best_of_pair(lambda: ours.ray_cast(o, d, np.inf), lambda: theirs.ray_cast(o, d, np.inf))
    row("ray cast (first hit)", n, a, "baseline build", b)
    n = int(500_000 * scale)
    for label, points in query_points(rng, n).items():
        for query in ("signed_distance", "contains"):
            a, b = best_of_pair(lambda q=query, p=points: getattr(ours, q)(p),
                                lambda q=query, p=points: getattr(theirs, q)(p))
            row(f"{query.replace('_', ' ')}, {label}", n, a, "baseline build", b)
    n = int(200_000 * scale)
    poses = random_poses(n, rng, 0.6)
    g_ours, g_theirs = _kin.Gripper.named("da2"), base.Gripper.named("da2")
    a, b = best_of_pair(lambda: g_ours.in_collision(ours, poses),
                        lambda: g_theirs.in_collision(theirs, poses))
    row("gripper collision", n, a, "baseline build", b)
    n = int(50_000 * scale)
    a, b = best_of_pair(lambda: g_ours.contacts(ours, poses[:n]),
                        lambda: g_theirs.contacts(theirs, poses[:n]))
    row("jaw contacts", n, a, "baseline build", b)


def row(name, n, ours, ref_name, ref, ref_n=None):
    ref_n = n if ref_n is None else ref_n
    ours_rate, ref_rate = n / ours, ref_n / ref
    print(f"{name:<34} ours {ours_rate:>12,.0f}/s   {ref_name:<26} {ref_rate:>12,.0f}/s   "
          f"ratio {ours_rate / ref_rate:8.1f}x")


def random_poses(n, rng, spread):
    H = np.tile(np.eye(4), (n, 1, 1))
    H[:, :3, :3] = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    H[:, :3, 3] = rng.uniform(-spread, spread, size=(n, 3))
    return H


def numpy_se3_exp(xi):
    """Vectorised reference: scipy rotation + closed-form V."""
    w, rho = xi[:, 3:], xi[:, :3]
    th = np.linalg.norm(w, axis=1)[:, None, None]
    K = np.zeros((len(xi), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    K -= K.transpose(0, 2, 1)
    V = np.eye(3) + (1 - np.cos(th)) / th**2 * K + (th - np.sin(th)) / th**3 * (K @ K)
    H = np.tile(np.eye(4), (len(xi), 1, 1))
    H[:, :3, :3] = Rotation.from_rotvec(w).as_matrix()
    H[:, :3, 3] = np.einsum("nij,nj->ni", V, rho)
    return H


def numpy_se3_log(H):
    w = Rotation.from_matrix(H[:, :3, :3]).as_rotvec()
    th = np.linalg.norm(w, axis=1)[:, None, None]
    K = np.zeros((len(H), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    K -= K.transpose(0, 2, 1)
    half = th / 2
    Vinv = np.eye(3) - 0.5 * K + (1 - half / np.tan(half)) / th**2 * (K @ K)
    return np.concatenate([np.einsum("nij,nj->ni", Vinv, H[:, :3, 3]), w], axis=1)


def gripper_fcl(gripper):
    boxes = []
    for part in gripper.parts:
        tf = fcl.Transform(part.center)
        boxes.append((fcl.Box(*(2 * part.half_extents)), tf))
    return boxes


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller batches")
    ap.add_argument("--baseline", metavar="LIB",
                    help="another build of the extension (lib_kin.so) to time side by side")
    args, _ = ap.parse_known_args()  # tools/dev.sh bench passes one set of flags to all
    scale = 0.2 if args.quick else 1.0
    rng = np.random.default_rng(0)
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.5)  # 20480 faces
    mesh = kin.Mesh.from_trimesh(sphere)
    print(f"mesh: icosphere, {mesh.n_faces} faces; embree in trimesh: {trimesh.ray.has_embree}")

    n = int(1_000_000 * scale)
    origins = rng.uniform(-1, 1, size=(n, 3))
    dirs = rng.normal(size=(n, 3))
    ours = best_of(lambda: mesh.ray_cast(origins, dirs))
    unit = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    ref = best_of(lambda: sphere.ray.intersects_first(origins, unit))
    row("ray cast (first hit)", n, ours, "trimesh embree", ref)
    m = 200
    V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces, dtype=np.int64)
    ref = best_of(lambda: [igl.ray_mesh_intersect(origins[i], unit[i], V, F, True)
                           for i in range(m)], 1)
    row("ray cast (first hit)", n, ours, "libigl ray_mesh_intersect", ref, m)

    n = int(500_000 * scale)
    for label, points in query_points(rng, n).items():
        ours = best_of(lambda p=points: mesh.signed_distance(p))
        ref = best_of(lambda p=points: igl.signed_distance(p, V, F), 1)
        row(f"signed distance, {label}", n, ours, "libigl signed_distance", ref)

    gripper = kin.Gripper.named("da2")
    n = int(200_000 * scale)
    poses = random_poses(n, rng, 0.6)
    ours = best_of(lambda: gripper.in_collision(mesh, poses))
    hit = gripper.in_collision(mesh, poses)
    manager = trimesh.collision.CollisionManager()
    manager.add_object("mesh", sphere)
    boxes = gripper_fcl(gripper)
    m = 2000
    mesh_obj = manager._objs["mesh"]["obj"]

    def fcl_poses():
        for H in poses[:m]:
            for box, local in boxes:
                tf = fcl.Transform(H[:3, :3], H[:3, :3] @ local.getTranslation() + H[:3, 3])
                if fcl.collide(fcl.CollisionObject(box, tf), mesh_obj, fcl.CollisionRequest()):
                    break

    ref = best_of(fcl_poses, 1)
    row("gripper collision", n, ours, "FCL (trimesh's backend)", ref, m)
    print(f"{'':<34} ({hit.mean():.0%} of poses collide; FCL checks surface crossings only)")

    n = int(1_000_000 * scale)
    xi = rng.normal(size=(n, 6))
    ours = best_of(lambda: kin.se3_exp(xi))
    ref = best_of(lambda: numpy_se3_exp(xi))
    row("se3_exp", n, ours, "numpy + scipy Rotation", ref)
    H = kin.se3_exp(xi)
    ours = best_of(lambda: kin.se3_log(H))
    ref = best_of(lambda: numpy_se3_log(H))
    row("se3_log", n, ours, "numpy + scipy Rotation", ref)

    n = int(20_000 * scale)
    p = rng.uniform(-0.3, 0.3, size=(n, 4, 3))
    nrm = -p + rng.normal(scale=0.1, size=p.shape)
    t = best_of(lambda: kin.friction_cone_closure(p, nrm, mu=0.4), 1)
    t_da2 = best_of(lambda: kin.da2_qualities(p, nrm), 1)
    print(f"{'force closure (4 contacts)':<34} friction cone {n / t:,.0f} sets/s, "
          f"DA² estimator {n / t_da2:,.0f} sets/s")

    if args.baseline:
        baseline_rows(load_extension(args.baseline), sphere, rng, scale)


if __name__ == "__main__":
    main()
