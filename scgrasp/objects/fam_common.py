"""Geometry kernels and shared vocabulary for the procedural object families.

Everything here is pure: numpy in, ``trimesh.Trimesh`` out, no global state. All lengths are
metres. The kernels build closed, consistently wound meshes by construction:

- ``loft``: rings of vertices closed by two pole vertices (the workhorse);
- ``lathe``: a solid of revolution from an axis-to-axis (r, z) profile, optionally with a
  non-circular cross-section (rounded rectangle) and a radial modulation;
- ``sweep``: cross-sections carried along a planar path (handles, claws);
- ``rounded_box`` / ``chamfered_box`` / ``hull``: convex hulls of corner points;
- ``union``: boolean union of watertight parts through manifold3d.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import numpy as np
import trimesh

# Colour words people use in prompts -> base RGB in [0, 1]. "clear" carries its own alpha.
PALETTE: dict[str, tuple[float, float, float]] = {
    "red": (0.80, 0.08, 0.08),
    "dark red": (0.50, 0.05, 0.07),
    "orange": (0.95, 0.50, 0.08),
    "yellow": (0.95, 0.85, 0.12),
    "green": (0.12, 0.55, 0.18),
    "light green": (0.55, 0.80, 0.30),
    "blue": (0.10, 0.32, 0.82),
    "light blue": (0.50, 0.72, 0.92),
    "navy blue": (0.05, 0.10, 0.35),
    "purple": (0.48, 0.18, 0.60),
    "pink": (0.95, 0.50, 0.70),
    "brown": (0.50, 0.30, 0.14),
    "beige": (0.86, 0.76, 0.56),
    "white": (0.93, 0.93, 0.90),
    "grey": (0.50, 0.50, 0.52),
    "black": (0.08, 0.08, 0.09),
    "silver": (0.76, 0.76, 0.80),
    "gold": (0.83, 0.68, 0.21),
    "clear": (0.85, 0.92, 0.95),
}
CLEAR_ALPHA = 0.45

# Lateral friction by material (all in [0.4, 0.8]).
FRICTION: dict[str, float] = {
    "plastic": 0.5,
    "glass": 0.4,
    "metal": 0.45,
    "wood": 0.6,
    "cardboard": 0.6,
    "organic": 0.6,
    "ceramic": 0.5,
}


def pick_color(
    rng: np.random.Generator, names: Sequence[str], jitter: float = 0.04
) -> tuple[str, tuple[float, float, float, float]]:
    """Choose one colour word from ``names`` and a slightly jittered rgba for it."""
    name = str(names[int(rng.integers(len(names)))])
    return name, color_rgba(name, rng, jitter)


def color_rgba(
    name: str, rng: np.random.Generator | None = None, jitter: float = 0.04
) -> tuple[float, float, float, float]:
    """rgba (4,) for a palette colour word, jittered by up to ``jitter`` per channel."""
    rgb = np.asarray(PALETTE[name], dtype=float)
    if rng is not None and jitter > 0:
        rgb = np.clip(rgb + rng.uniform(-jitter, jitter, 3), 0.0, 1.0)
    alpha = CLEAR_ALPHA if name == "clear" else 1.0
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), alpha)


def nearest_color_name(rgba: Sequence[float]) -> str:
    """The palette word closest (Euclidean in RGB) to ``rgba``; "clear" only if alpha < 0.7."""
    rgb = np.asarray(rgba[:3], dtype=float)
    if len(rgba) > 3 and rgba[3] < 0.7:
        return "clear"
    names = [n for n in PALETTE if n != "clear"]
    dist = [float(np.sum((np.asarray(PALETTE[n]) - rgb) ** 2)) for n in names]
    return names[int(np.argmin(dist))]


def friction_for(material: str, rng: np.random.Generator | None = None) -> float:
    """Friction coefficient for a material, jittered by +-0.05 and kept in [0.4, 0.8]."""
    mu = FRICTION.get(material, 0.5)
    if rng is not None:
        mu += float(rng.uniform(-0.05, 0.05))
    return float(np.clip(mu, 0.4, 0.8))


# --------------------------------------------------------------------------- kernels


def loft(rings: np.ndarray, bottom: np.ndarray, top: np.ndarray) -> trimesh.Trimesh:
    """Closed mesh through ``rings`` (M, N, 3), capped by pole vertices ``bottom``/``top`` (3,).

    Ring ``i`` is joined to ring ``i + 1`` by quads; the first ring is fanned to ``bottom`` and
    the last to ``top``. The result is a topological sphere; it is flipped if needed so that the
    signed volume is positive (outward normals).
    """
    rings = np.asarray(rings, dtype=float)
    m, n = rings.shape[:2]
    verts = np.vstack(
        [np.asarray(bottom, float)[None], rings.reshape(-1, 3), np.asarray(top, float)[None]]
    )
    idx = 1 + np.arange(m * n).reshape(m, n)
    nxt = np.roll(idx, -1, axis=1)
    a, b = idx[:-1].ravel(), nxt[:-1].ravel()
    c, d = nxt[1:].ravel(), idx[1:].ravel()
    quads = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    top_i = m * n + 1
    fan_b = np.stack([np.zeros(n, int), nxt[0], idx[0]], 1)
    fan_t = np.stack([np.full(n, top_i), idx[-1], nxt[-1]], 1)
    faces = np.concatenate([fan_b, quads, fan_t])
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def superellipse(theta: np.ndarray, aspect: float, power: float) -> np.ndarray:
    """(N, 2) points of a superellipse |x|^p + |y/aspect|^p = 1 at angles ``theta`` (rad)."""
    c, s = np.cos(theta), np.sin(theta)
    e = 2.0 / power
    return np.stack([np.sign(c) * np.abs(c) ** e, aspect * np.sign(s) * np.abs(s) ** e], 1)


def lathe(
    profile: np.ndarray,
    segments: int = 48,
    section: np.ndarray | None = None,
    blend: np.ndarray | None = None,
    modulate: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    min_step: float = 2e-4,
) -> trimesh.Trimesh:
    """Solid of revolution about +Z from an axis-to-axis profile.

    Args:
        profile: (K, 2) (r, z) points in metres; ``r[0] == r[-1] == 0`` (the poles), every other
            ``r > 0``. The polyline plus the axis must bound a simple polygon.
        segments: vertices per ring.
        section: optional (segments, 2) unit cross-section replacing the circle (e.g. from
            ``superellipse``), scaled by ``r``.
        blend: optional (K,) weight in [0, 1] per profile point: 0 = circle, 1 = ``section``.
        modulate: optional f(theta (N,), z (K-2,)) -> (K-2, N) radial multiplier.
        min_step: profile points closer than this (m) to the previous kept point are dropped.
    """
    profile = np.asarray(profile, dtype=float)
    if abs(profile[0, 0]) > 1e-12 or abs(profile[-1, 0]) > 1e-12:
        raise ValueError("lathe profile must start and end on the axis (r = 0)")
    # drop points closer than min_step to their predecessor (they would collapse in float32)
    keep = np.ones(len(profile), bool)
    last = profile[0]
    for i in range(1, len(profile)):
        if np.linalg.norm(profile[i] - last) < min_step and i != len(profile) - 1:
            keep[i] = False
        else:
            last = profile[i]
    profile = profile[keep]
    if blend is not None:
        blend = np.asarray(blend, float)[keep]
    theta = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    circle = np.stack([np.cos(theta), np.sin(theta)], 1)
    inner = profile[1:-1]
    r, z = inner[:, 0], inner[:, 1]
    if section is None:
        xy = np.broadcast_to(circle, (len(inner), segments, 2))
    else:
        w = np.ones(len(profile)) if blend is None else np.asarray(blend, float)
        w = w[1:-1, None, None]
        xy = (1 - w) * circle[None] + w * np.asarray(section)[None]
    xy = xy * r[:, None, None]
    if modulate is not None:
        xy = xy * modulate(theta, z)[:, :, None]
    rings = np.concatenate([xy, np.broadcast_to(z[:, None, None], (len(z), segments, 1))], 2)
    return loft(rings, [0.0, 0.0, profile[0, 1]], [0.0, 0.0, profile[-1, 1]])


def sweep(
    path: np.ndarray, section: np.ndarray, end_caps: tuple[np.ndarray, np.ndarray]
) -> trimesh.Trimesh:
    """Cross-sections carried along a path in the XY plane.

    Args:
        path: (M, 3) centre points.
        section: (M, N, 2) per-point cross-section offsets: [..., 0] along the in-plane normal
            (Z x tangent), [..., 1] along +Z.
        end_caps: the two pole points (3,) closing the start and the end.
    """
    path = np.asarray(path, dtype=float)
    tangent = np.gradient(path, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.cross(np.array([0.0, 0.0, 1.0]), tangent)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    up = np.array([0.0, 0.0, 1.0])
    rings = (
        path[:, None, :]
        + section[..., :1] * normal[:, None, :]
        + section[..., 1:] * up[None, None, :]
    )
    return loft(rings, end_caps[0], end_caps[1])


def hull(points: np.ndarray) -> trimesh.Trimesh:
    """Convex hull (watertight, outward) of (P, 3) points.

    scipy's qhull directly (about 5x faster than ``trimesh.convex.convex_hull``), each facet
    wound to agree with qhull's outward plane normal; unused points are dropped.
    """
    from scipy.spatial import ConvexHull

    pts = np.asarray(points, dtype=float)
    h = ConvexHull(pts)
    faces = h.simplices.copy()
    n = np.cross(pts[faces[:, 1]] - pts[faces[:, 0]], pts[faces[:, 2]] - pts[faces[:, 0]])
    flip = np.einsum("ij,ij->i", n, h.equations[:, :3]) < 0
    faces[flip] = faces[flip][:, ::-1]
    used, inv = np.unique(faces, return_inverse=True)
    return trimesh.Trimesh(pts[used], inv.reshape(-1, 3), process=False)


def _octant_dirs(steps: int) -> np.ndarray:
    """(P, 3) unit directions covering the +++ octant of a sphere, poles included."""
    dirs = []
    for i in range(steps + 1):
        phi = 0.5 * np.pi * i / steps
        k = max(1, i)
        for j in range(k + 1):
            th = 0.5 * np.pi * j / k
            dirs.append((np.sin(phi) * np.cos(th), np.sin(phi) * np.sin(th), np.cos(phi)))
    return np.unique(np.round(np.asarray(dirs), 12), axis=0)


def rounded_box(size: Sequence[float], radius: float, steps: int = 3) -> trimesh.Trimesh:
    """Box of full ``size`` (3,) centred at the origin with edges rounded to ``radius``."""
    half = np.asarray(size, dtype=float) / 2.0
    radius = float(min(radius, half.min() * 0.95))
    core = half - radius
    dirs = _octant_dirs(steps)
    pts = []
    for sign in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3):
        pts.append(sign * (core + radius * dirs))
    return hull(np.concatenate(pts))


def chamfered_box(size: Sequence[float], chamfer: float) -> trimesh.Trimesh:
    """Box of full ``size`` (3,) centred at the origin with every edge bevelled by ``chamfer``."""
    half = np.asarray(size, dtype=float) / 2.0
    c = float(min(chamfer, half.min() * 0.9))
    pts = []
    for sign in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3):
        for axis in range(3):
            p = half.copy()
            p[axis] -= c
            pts.append(sign * p)
    return hull(np.asarray(pts))


def union(meshes: Sequence[trimesh.Trimesh], tolerance: float = 1e-5) -> trimesh.Trimesh:
    """Boolean union of watertight meshes through manifold3d; raises if a part is invalid.

    ``tolerance`` (m): features smaller than this are simplified away after the union.
    """
    import manifold3d

    parts = []
    for m in meshes:
        mm = manifold3d.Mesh(
            vert_properties=np.ascontiguousarray(m.vertices, dtype=np.float32),
            tri_verts=np.ascontiguousarray(m.faces, dtype=np.uint32),
        )
        man = manifold3d.Manifold(mm)
        if man.status() != manifold3d.Error.NoError:
            raise ValueError(f"union part is not a manifold: {man.status()}")
        parts.append(man)
    out = manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add)
    # collapse the sub-micron edges and slivers booleans create, so the mesh survives float32
    out = out.simplify(tolerance)
    res = out.to_mesh()
    mesh = trimesh.Trimesh(
        np.asarray(res.vert_properties[:, :3], dtype=float),
        np.asarray(res.tri_verts, dtype=np.int64),
        process=True,
    )
    pieces = mesh.split(only_watertight=False)
    if len(pieces) > 1:  # drop zero-volume slivers boolean ops leave where parts graze
        with np.errstate(invalid="ignore", divide="ignore"):
            keep = [p for p in pieces if abs(p.volume) > 1e-9]
        mesh = trimesh.util.concatenate(keep) if len(keep) > 1 else keep[0]
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def rotation_z_to(axis: str) -> np.ndarray:
    """(4, 4) rotation taking +Z onto ``axis`` in {"x", "y"} (for lathes about other axes)."""
    if axis == "y":
        return trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])
    if axis == "x":
        return trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0])
    raise ValueError(f"unknown axis {axis!r}")


def arc(center: Sequence[float], radius: float, a0: float, a1: float, n: int) -> np.ndarray:
    """(n, 2) points on a circle in the (r, z) plane from angle ``a0`` to ``a1`` (rad)."""
    a = np.linspace(a0, a1, n)
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)], 1)


def loft_hulls(
    mesh: trimesh.Trimesh, ring_size: int, rings_per_piece: int
) -> list[trimesh.Trimesh]:
    """Convex pieces of a ``loft`` mesh: hulls of runs of ``rings_per_piece`` + 1 rings.

    Relies on ``loft``'s vertex layout (bottom pole, rings of ``ring_size``, top pole), which
    transforms keep. Consecutive pieces share a ring, so they touch without gaps.
    """
    v = np.asarray(mesh.vertices)
    m = (len(v) - 2) // ring_size
    rings = v[1:-1].reshape(m, ring_size, 3)
    out = []
    for s in range(0, m - 1, rings_per_piece):
        e = min(m, s + rings_per_piece + 1)
        pts = [rings[s:e].reshape(-1, 3)]
        if s == 0:
            pts.append(v[:1])
        if e == m:
            pts.append(v[-1:])
        out.append(hull(np.concatenate(pts)))
    return out


def slab_hulls(mesh: trimesh.Trimesh, z_edges: Sequence[float]) -> list[trimesh.Trimesh]:
    """Convex pieces of a Z-stacked solid: hulls of the vertices within each [z_i, z_i+1]."""
    z = mesh.vertices[:, 2]
    out = []
    for lo, hi in itertools.pairwise(z_edges):
        pts = mesh.vertices[(z >= lo - 1e-7) & (z <= hi + 1e-7)]
        if len(pts) >= 4:
            out.append(hull(pts))
    return out


def revolved_hulls(groups: Sequence[np.ndarray], sectors: int) -> list[trimesh.Trimesh]:
    """Convex pieces of a solid of revolution: each (K, 2) (r, z) point group revolved over each
    of ``sectors`` equal angular sectors (3 angles per sector) and hulled."""
    th = np.linspace(0.0, 2 * np.pi, sectors + 1)
    out = []
    for pts in groups:
        pts = np.asarray(pts, dtype=float)
        for k in range(sectors):
            a = np.linspace(th[k], th[k + 1], 3)
            r, z = pts[:, :1], pts[:, 1:]
            p3 = np.stack([r * np.cos(a), r * np.sin(a), np.broadcast_to(z, (len(pts), 3))], -1)
            out.append(hull(p3.reshape(-1, 3)))
    return out


def finish(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Outward winding and the centre of mass (uniform density) moved to the origin."""
    if mesh.volume < 0:
        mesh.invert()
    mesh.apply_translation(-mesh.center_mass)
    return mesh
