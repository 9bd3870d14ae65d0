"""How viewers draw a grasp: the gripper marker as one polyline, so a viewer draws each grasp
as a single instance (hovering or selecting it names the grasp, not one of its segments).

The marker's segments need not touch (a finger may end short of the palm bar): pieces are joined
by their shortest connector, then walked as a tree with as little retracing as possible (every
edge twice except those on the longest path, which is walked once, end to end). Live views
colour markers by whether the grasp is kept at that step (:func:`kept_colours`)."""

from __future__ import annotations

import numpy as np

from cgdf.runlog.records import kept_mask

_TOL = 1e-6

KEPT_COLOUR = (0.15, 0.75, 0.25, 1.0)
NOT_KEPT_COLOUR = (0.95, 0.45, 0.1, 1.0)
NO_THRESHOLD_COLOUR = (0.6, 0.6, 0.6, 1.0)
"""RGBA (0–1) of a marker while it is kept, while not, and when the run has no threshold δ."""


def kept_colours(e_full: np.ndarray, e_part: np.ndarray, threshold: float | None) -> np.ndarray:
    """RGBA ``(…, 4)`` of markers by :func:`~cgdf.runlog.records.kept_mask` at their step: the
    same energies give the same colour at every step."""
    shape = np.shape(e_full)
    if threshold is None:
        return np.broadcast_to(np.array(NO_THRESHOLD_COLOUR), (*shape, 4)).copy()
    kept = kept_mask(e_full, e_part, threshold)
    return np.where(kept[..., None], np.array(KEPT_COLOUR), np.array(NOT_KEPT_COLOUR))


def marker_polyline(segments: np.ndarray) -> np.ndarray:
    """``(P, 3)`` points of one polyline covering every segment of ``segments (S, 2, 3)``."""
    segs = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 3)
    if len(segs) == 0:
        raise ValueError("marker_polyline: no segments")
    points, edges = _graph(segs)
    adjacency = _adjacency(len(points), edges)
    start = _farthest(adjacency, 0)[0]
    end, parent = _farthest(adjacency, start)
    spine = {end}
    while end != start:
        end = parent[end]
        spine.add(end)
    walk: list[int] = []
    _walk(adjacency, start, -1, spine, walk)
    return points[walk]


def gripper_strips(object_from_grasp: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """The polyline ``(P, 3)`` placed at every pose ``(G, 4, 4)``: ``(G, P, 3)``."""
    poses = np.asarray(object_from_grasp, dtype=np.float64)
    return polyline @ np.swapaxes(poses[:, :3, :3], 1, 2) + poses[:, None, :3, 3]


def _graph(segs: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Nodes (merged endpoints and junction points) and edges, joined into one piece."""
    pieces = [list(s) for s in segs]
    while True:
        points, edges = _split(pieces)
        comp = _components(len(points), edges)
        if comp.max() == 0:
            return points, edges
        a, foot = _closest_link(points, edges, comp)
        pieces.append([points[a], foot])


def _split(pieces: list) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Every segment cut where another segment's endpoint lies on it; equal points merged."""
    ends = np.array([p for seg in pieces for p in seg])
    nodes: list[np.ndarray] = []

    def node(p) -> int:
        for i, q in enumerate(nodes):
            if np.linalg.norm(p - q) < _TOL:
                return i
        nodes.append(np.asarray(p, np.float64))
        return len(nodes) - 1

    edges = set()
    for a, b in pieces:
        d = b - a
        length2 = float(d @ d)
        cuts = [0.0, 1.0]
        for p in ends:
            t = float((p - a) @ d / length2) if length2 > 0 else 0.0
            if 0 < t < 1 and np.linalg.norm(a + t * d - p) < _TOL:
                cuts.append(t)
        ids = [node(a + t * d) for t in sorted(set(cuts))]
        edges |= {tuple(sorted(e)) for e in zip(ids, ids[1:]) if e[0] != e[1]}
    return np.array(nodes), sorted(edges)


def _closest_link(points, edges, comp) -> tuple[int, np.ndarray]:
    """The node and the point on another piece's edge nearest to each other."""
    best = (np.inf, 0, points[0])
    for i in range(len(points)):
        for u, v in edges:
            if comp[u] == comp[i]:
                continue
            d = points[v] - points[u]
            t = np.clip((points[i] - points[u]) @ d / max(float(d @ d), 1e-300), 0, 1)
            foot = points[u] + t * d
            dist = float(np.linalg.norm(foot - points[i]))
            if dist < best[0]:
                best = (dist, int(i), foot)
    return best[1], best[2]


def _components(n: int, edges) -> np.ndarray:
    comp = np.full(n, -1)
    adjacency = _adjacency(n, edges)
    for root in range(n):
        if comp[root] >= 0:
            continue
        label, stack = comp.max() + 1, [root]
        while stack:
            u = stack.pop()
            if comp[u] < 0:
                comp[u] = label
                stack += adjacency[u]
    return comp


def _adjacency(n: int, edges) -> list[list[int]]:
    adjacency: list[list[int]] = [[] for _ in range(n)]
    for u, v in edges:
        adjacency[u].append(v)
        adjacency[v].append(u)
    return adjacency


def _farthest(adjacency, start: int) -> tuple[int, dict[int, int]]:
    """The node most edges away from ``start`` (breadth first) and the parent of each node."""
    parent, order = {start: start}, [start]
    for u in order:
        for v in adjacency[u]:
            if v not in parent:
                parent[v] = u
                order.append(v)
    return order[-1], parent


def _walk(adjacency, u: int, came_from: int, spine: set[int], out: list[int]) -> None:
    """Depth first from ``u``; branches off the spine are walked out and back, the spine last
    and once."""
    out.append(u)
    children = [v for v in adjacency[u] if v != came_from]
    children.sort(key=lambda v: v in spine)
    for v in children:
        _walk(adjacency, v, u, spine, out)
        if v not in spine:
            out.append(u)
