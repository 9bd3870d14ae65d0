"""The ``cgdf`` command line. Subcommands are added as their components land."""

from __future__ import annotations

import argparse
import sys

import cgdf


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cgdf",
        description="Constrained dual-arm grasp generation with SE(3) grasp diffusion fields.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"cgdf {cgdf.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    geo = sub.add_parser(
        "geometry-demo",
        help="run the geometry core on a mesh: collision, contacts, dual-arm force closure",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    geo.add_argument("--mesh", help="mesh file (OBJ/STL/PLY/GLB); default: a built-in ring")
    geo.add_argument("--gripper", default="da2", help="gripper model (da2 or franka_long)")
    geo.add_argument("--n-poses", type=int, default=2000, help="candidate grasps to sample")
    geo.add_argument("--seed", type=int, default=0, help="random seed")
    geo.set_defaults(func=_geometry_demo)
    return parser


def _geometry_demo(args: argparse.Namespace) -> int:
    from cgdf import geometry_demo, kin

    if args.n_poses <= 0:
        raise ValueError(f"--n-poses must be positive, got {args.n_poses}")
    if args.mesh:
        import trimesh

        loaded = trimesh.load(args.mesh, force="mesh")
        mesh = kin.Mesh.from_trimesh(loaded)
        label = args.mesh
    else:
        mesh = geometry_demo.default_mesh()
        label = "built-in ring"
    print(f"mesh: {label}: {mesh.n_faces} faces, watertight={mesh.is_watertight}, "
          f"dropped {mesh.dropped_faces} degenerate faces")
    r = geometry_demo.run(mesh, gripper_name=args.gripper, n_poses=args.n_poses, seed=args.seed)
    print(f"{r.n_poses} candidate grasps ({args.gripper}): {r.collision_free} collision-free, "
          f"{r.contacts_ok} with two jaw contacts")
    print(f"{r.pairs} random dual-arm pairs of usable grasps: DA² estimator accepts "
          f"{r.da2_accepted}, friction-cone force closure (mu=0.4) holds for {r.friction_closed}")
    print("time: " + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in r.seconds.items()))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"cgdf {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
