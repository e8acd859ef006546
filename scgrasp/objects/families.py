"""Procedural object families: ``generate(category, seed, variant)`` -> ``ObjectModel``.

Every object is a deterministic function of ``(category, seed, variant)``: a fresh
``numpy.random.default_rng(seed)`` draws the variant first (always, so that naming the variant
the seed would have chosen gives the identical object) and then the shape, colour and mass.

Object frame (see ``model.py``): metres, +Z up as the object rests on a table, origin at the
centre of mass of the uniform-density solid, watertight with outward normals.

Naming: ``name = f"{category}-{seed:05d}"``, with ``f"-{variant}"`` appended when the variant was
passed explicitly; ``source = f"procedural:{category}:{seed}"`` (``":{variant}"`` appended the
same way), so ``name`` and ``source`` both regenerate the object.

Masses: each family draws a plausible total mass (a full soda can, a partly filled bottle, ...)
or uses a material density (apple, wood), and ``density = mass / volume``; the density is then
clamped so that every mass lies in [0.05, 1.0] kg (hammers in [0.3, 0.9] kg). Hammers have one
*effective* density: (wooden handle volume * 600 + steel head volume * 7850) / total volume, so
the mass is right; the centre of mass is that of the uniform solid (nearer the handle's middle
than a real hammer's, which sits close to the head).

Collision pieces (``ObjectModel.parts``, same frame as the mesh, each a convex watertight hull):
bowls (54: 4 wall bands x 12 sectors + 6 floor sectors; the foot recess is filled), hammers
(5-15: each head part, the tines and the handle in runs) and bottles (6 slabs: body, 3 shoulder
slabs, neck, cap). Their union covers the mesh (vertices within 1 mm) and exceeds its volume by
at most ~40% (bowls: hull of each curved wall band). Apples, boxes and cans leave ``parts``
empty: their convex hull is a faithful collision shape (boxes are exactly convex; apple dimples
and can lid recesses are a few mm).

Some meshes carry per-face colours (``mesh.visual.face_colors``: bottle caps, apple stems,
hammer heads) for rendering; ``ObjectModel.rgba`` is always the dominant colour, the one
``color_name`` describes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from scgrasp.objects import fam_common as fc
from scgrasp.objects.model import CATEGORIES, ObjectModel

VARIANTS: dict[str, tuple[str, ...]] = {
    "apple": ("red", "green", "yellow"),
    "bottle": ("water", "flat", "long_neck"),
    "bowl": ("deep", "shallow"),
    "box": ("wooden_block", "cereal", "carton"),
    "can": ("soda", "soup", "pringles", "slim"),
    "hammer": ("claw", "ball_peen", "club", "mallet"),
}
# Probability of each variant when none is named (same order as VARIANTS).
_WEIGHTS: dict[str, tuple[float, ...]] = {
    "apple": (0.5, 0.3, 0.2),
    "bottle": (0.4, 0.3, 0.3),
    "bowl": (0.5, 0.5),
    "box": (0.35, 0.25, 0.4),
    "can": (0.35, 0.3, 0.2, 0.15),
    "hammer": (0.45, 0.2, 0.15, 0.2),
}

_MASS_RANGE = (0.05, 1.0)


class _Spec:
    """What a family returns besides the mesh (filled in by the family functions)."""

    def __init__(
        self,
        label: str,
        color_name: str,
        rgba,
        material: str,
        mass: float | None = None,
        density: float | None = None,
        parts: tuple[trimesh.Trimesh, ...] = (),
    ):
        self.parts = parts
        self.label = label
        self.color_name = color_name
        self.rgba = tuple(float(v) for v in rgba)
        self.material = material
        self.mass = mass
        self.density = density


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _paint(mesh: trimesh.Trimesh, base_rgba, mask: np.ndarray, other_rgba) -> None:
    """Per-face colours: ``other_rgba`` where ``mask`` (F,) is true, ``base_rgba`` elsewhere."""
    cols = np.tile(np.round(np.asarray(base_rgba) * 255).astype(np.uint8), (len(mesh.faces), 1))
    cols[mask] = np.round(np.asarray(other_rgba) * 255).astype(np.uint8)
    mesh.visual.face_colors = cols


# --------------------------------------------------------------------------- apple


def _apple(rng: np.random.Generator, variant: str) -> tuple[trimesh.Trimesh, _Spec]:
    """Lobed, dimpled, star-shaped solid; diameter 5.5-7.5 cm; optional tilted stem."""
    diameter = _u(rng, 0.056, 0.074)
    height_ratio = _u(rng, 0.82, 1.0)
    lobes = int(rng.choice([4, 5]))
    lobe_amp = _u(rng, 0.01, 0.035)
    lobe_phase = _u(rng, 0, 2 * np.pi)
    taper = _u(rng, 0.0, 0.18)
    top_depth, top_width = _u(rng, 0.12, 0.22), _u(rng, 0.28, 0.4)
    bot_depth, bot_width = _u(rng, 0.05, 0.12), _u(rng, 0.2, 0.3)
    wobble, wobble_phase = _u(rng, 0.0, 0.025), _u(rng, 0, 2 * np.pi)

    n_phi, n_th = 40, 48
    phi = np.linspace(0, np.pi, n_phi)[1:-1]
    theta = np.linspace(0, 2 * np.pi, n_th, endpoint=False)
    ph, th = np.meshgrid(phi, theta, indexing="ij")

    def radius(ph, th):
        lower = 0.5 * (1 - np.cos(ph))  # 0 at the top, 1 at the bottom
        rad = 1.0 + lobe_amp * np.cos(lobes * (th - lobe_phase)) * np.sin(ph) ** 2 * (0.4 + lower)
        rad += wobble * np.cos(2 * (th - wobble_phase)) * np.sin(ph) ** 2
        rad -= top_depth * np.exp(-((ph / top_width) ** 2))
        rad -= bot_depth * np.exp(-(((np.pi - ph) / bot_width) ** 2))
        return rad

    def point(ph, th):
        rad = radius(ph, th)
        lower = 0.5 * (1 - np.cos(ph))
        side = 1.0 - taper * lower**2
        return np.stack(
            [
                rad * side * np.sin(ph) * np.cos(th),
                rad * side * np.sin(ph) * np.sin(th),
                rad * height_ratio * np.cos(ph),
            ],
            -1,
        )

    rings = point(ph, th)
    top = point(np.array(0.0), np.array(0.0))
    bottom = point(np.array(np.pi), np.array(0.0))
    mesh = fc.loft(rings, bottom, top)
    width = max(np.ptp(mesh.vertices[:, 0]), np.ptp(mesh.vertices[:, 1]))
    scale = diameter / width
    mesh.apply_scale(scale)

    name = variant
    palettes = {"red": ["red", "dark red"], "green": ["green", "light green"], "yellow": ["yellow"]}
    color_word, rgba = fc.pick_color(rng, palettes[name])
    color_word = {"dark red": "red", "light green": "green"}.get(color_word, color_word)
    density = _u(rng, 780, 880)
    stem_mask = None
    if rng.random() < 0.7:
        stem_r = _u(rng, 0.0013, 0.002)
        stem_len = _u(rng, 0.010, 0.022)
        tilt = _u(rng, 0.1, 0.5)
        az = _u(rng, 0, 2 * np.pi)
        z0 = float(top[2]) * scale - 0.004
        stem = trimesh.creation.cylinder(radius=stem_r, height=stem_len + 0.004, sections=10)
        stem.apply_translation([0, 0, (stem_len + 0.004) / 2])
        rot = trimesh.transformations.rotation_matrix(
            tilt, [np.cos(az + np.pi / 2), np.sin(az + np.pi / 2), 0]
        )
        stem.apply_transform(rot)
        stem.apply_translation([0, 0, z0])
        axis = rot[:3, 2]
        mesh = fc.union([mesh, stem])
        rel = mesh.triangles_center - np.array([0, 0, z0])
        along = rel @ axis
        off = np.linalg.norm(rel - along[:, None] * axis, axis=1)
        stem_mask = (off < stem_r * 1.6) & (along > 0.0025)
    mesh = fc.finish(mesh)
    if stem_mask is not None:
        _paint(mesh, rgba, stem_mask, fc.color_rgba("brown"))
    return mesh, _Spec("apple", color_word, rgba, "organic", density=density)


# --------------------------------------------------------------------------- bottle


def _bottle(rng: np.random.Generator, variant: str) -> tuple[trimesh.Trimesh, _Spec]:
    """Round / flat-sided / long-necked bottle with shoulders, neck finish and cap."""
    if variant == "water":
        height = _u(rng, 0.18, 0.26)
        r_body = _u(rng, 0.026, 0.036)
        r_neck = _u(rng, 0.0125, 0.016)
        body_frac, neck_len = _u(rng, 0.55, 0.72), _u(rng, 0.009, 0.018)
        cap_h = _u(rng, 0.012, 0.022)
        material = "plastic" if rng.random() < 0.8 else "metal"
        colors = (
            ["clear", "clear", "light blue", "blue", "navy blue", "green", "white"]
            if material == "plastic"
            else ["silver", "black", "navy blue", "pink", "purple", "green", "white"]
        )
        label, mass_rng = "water bottle", (0.2, 0.6)
    elif variant == "flat":
        height = _u(rng, 0.15, 0.24)
        r_body = _u(rng, 0.027, 0.0372)
        r_neck = _u(rng, 0.010, 0.0145)
        body_frac, neck_len = _u(rng, 0.62, 0.78), _u(rng, 0.009, 0.016)
        cap_h = _u(rng, 0.015, 0.03)
        material = "plastic"
        colors = [
            "white",
            "navy blue",
            "blue",
            "green",
            "yellow",
            "orange",
            "pink",
            "purple",
            "red",
        ]
        label, mass_rng = "bottle", (0.15, 0.5)
    elif variant == "long_neck":
        height = _u(rng, 0.22, 0.28)
        r_body = _u(rng, 0.028, 0.0372)
        r_neck = _u(rng, 0.0102, 0.0135)
        body_frac, neck_len = _u(rng, 0.5, 0.62), _u(rng, 0.05, 0.08)
        cap_h = _u(rng, 0.008, 0.014)
        material = "glass"
        colors = ["green", "brown", "clear", "clear", "navy blue"]
        label, mass_rng = "glass bottle", (0.35, 0.85)
    else:  # pragma: no cover - guarded by generate()
        raise ValueError(variant)

    r_cap = r_neck + _u(rng, 0.0008, 0.0025)
    corner = _u(rng, 0.003, 0.008)
    punt = _u(rng, 0.001, 0.006 if material == "glass" else 0.003)
    z_shoulder = height * body_frac
    z_neck = height - cap_h - neck_len
    if z_neck - z_shoulder < 0.015:
        z_shoulder = z_neck - 0.015
    ribs = rng.random() < 0.5 and variant == "water"
    pts: list[tuple[float, float]] = [(0.0, punt), (0.6 * r_body, punt * 0.3)]
    pts += [tuple(p) for p in fc.arc((r_body - corner, corner), corner, -np.pi / 2, 0.0, 6)]
    n_body = 12
    for z in np.linspace(corner + 0.004, z_shoulder, n_body):
        r = r_body
        if ribs:
            r -= 0.0012 * max(0.0, np.sin(2 * np.pi * (z - corner) / 0.018)) ** 4
        pts.append((r, float(z)))
    shoulder_shape = rng.integers(2)  # 0: cosine S, 1: dome (round-shouldered)
    for t in np.linspace(0, 1, 14)[1:]:
        if shoulder_shape == 0:
            r = r_neck + (r_body - r_neck) * 0.5 * (1 + np.cos(np.pi * t))
        else:
            r = r_neck + (r_body - r_neck) * np.sqrt(max(0.0, 1 - t**2.2))
        pts.append((float(r), float(z_shoulder + t * (z_neck - z_shoulder))))
    z_cap = height - cap_h
    # neck with a small finish bead under the cap
    pts += [
        (r_neck, z_cap - 0.006),
        (r_neck + 0.0012, z_cap - 0.0045),
        (r_neck + 0.0012, z_cap - 0.0032),
        (r_neck, z_cap - 0.002),
        (r_neck, z_cap),
    ]
    cap_round = min(0.003, cap_h * 0.3)
    pts += [(r_cap, z_cap + 0.0002), (r_cap, height - cap_round)]
    pts += [
        tuple(p)
        for p in fc.arc((r_cap - cap_round, height - cap_round), cap_round, 0.0, np.pi / 2, 4)
    ]
    pts.append((0.0, height))
    profile = np.asarray(pts)

    section = blend = None
    segments = 48
    if variant == "flat":
        theta = np.linspace(0, 2 * np.pi, segments, endpoint=False)
        section = fc.superellipse(theta, _u(rng, 0.5, 0.75), _u(rng, 3.0, 6.0))
        z = profile[:, 1]
        blend = 1.0 - _smoothstep((z - z_shoulder) / max(1e-6, 0.8 * (z_neck - z_shoulder)))
        blend[z > z_neck] = 0.0
    mesh = fc.lathe(profile, segments, section=section, blend=blend)
    dz = z_neck - z_shoulder
    edges = [
        -np.inf,
        z_shoulder,
        z_shoulder + 4 / 13 * dz,
        z_shoulder + 8 / 13 * dz,
        z_neck,
        z_cap,
        np.inf,
    ]
    parts = fc.slab_hulls(mesh, edges)
    shift = -mesh.center_mass
    mesh = fc.finish(mesh)
    for part in parts:
        part.apply_translation(shift)

    color_word, rgba = fc.pick_color(rng, colors)
    cap_color = fc.color_rgba(
        str(
            rng.choice(
                ["white", "blue", "black", "red", "green", "silver"]
                if variant != "long_neck"
                else ["gold", "silver", "red", "black"]
            )
        )
    )
    z_cap_obj = z_cap + float(mesh.vertices[:, 2].max() - height)
    _paint(mesh, rgba, mesh.triangles_center[:, 2] > z_cap_obj - 1e-4, cap_color)
    mass = _u(rng, *mass_rng)
    return mesh, _Spec(label, color_word, rgba, material, mass=mass, parts=tuple(parts))


# --------------------------------------------------------------------------- bowl


def _bowl(rng: np.random.Generator, variant: str) -> tuple[trimesh.Trimesh, _Spec]:
    """Open hollow bowl (the solid is the wall): elliptical wall, rim, optional foot ring."""
    material = "ceramic" if rng.random() < 0.6 else "plastic"
    diameter = _u(rng, 0.112, 0.176)
    r_out = diameter / 2
    if variant == "deep":
        height = float(np.clip(diameter * _u(rng, 0.42, 0.56), 0.05, 0.088))
        phi_end = _u(rng, 0.82, 1.0) * np.pi / 2
    else:
        height = float(np.clip(diameter * _u(rng, 0.27, 0.37), 0.042, 0.06))
        phi_end = _u(rng, 0.62, 0.85) * np.pi / 2
    t = _u(rng, 0.004, 0.0095) if material == "ceramic" else _u(rng, 0.003, 0.005)
    foot = material == "ceramic" and rng.random() < 0.7
    z0 = _u(rng, 0.004, 0.008) if foot else 0.0
    r_b = r_out * _u(rng, 0.35, 0.55)
    flare = _u(rng, 0.004, 0.01) if rng.random() < 0.35 else 0.0
    h_wall = height - z0 - t / 2  # the rounded lip adds about t/2

    a = (r_out - flare - r_b) / np.sin(phi_end)
    b = h_wall / (1 - np.cos(phi_end))
    phis = np.linspace(0, phi_end, 24)
    outer = np.stack([r_b + a * np.sin(phis), z0 + b * (1 - np.cos(phis))], 1)
    tang = np.stack([a * np.cos(phis), b * np.sin(phis)], 1)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    n_out = np.stack([tang[:, 1], -tang[:, 0]], 1)
    inner = outer - t * n_out
    if flare > 0:
        s = _smoothstep((phis / phi_end - 0.6) / 0.4) ** 2
        outer[:, 0] += flare * s
        inner[:, 0] += flare * s
    # flat parts of the floor
    outer_pts = [(0.0, z0)]
    if foot:
        r_fo = 0.85 * r_b
        r_fi = r_fo - _u(rng, 0.004, 0.008)
        outer_pts = [(0.0, z0), (r_fi, z0), (r_fi + 0.0015, 0.0), (r_fo - 0.0015, 0.0), (r_fo, z0)]
    else:
        outer_pts += [(0.6 * r_b, 0.0)]
    inner_floor = [(0.0, z0 + t), (0.6 * inner[0, 0], z0 + t)]
    # rounded lip: half circle from the outer end over the top to the inner end
    m = 0.5 * (outer[-1] + inner[-1])
    tau = tang[-1] if flare == 0 else np.array([0.0, 1.0])
    nn = (outer[-1] - m) / np.linalg.norm(outer[-1] - m)
    lip = [
        m + 0.5 * t * (np.cos(al) * nn + np.sin(al) * tau) for al in np.linspace(0, np.pi, 9)[1:-1]
    ]
    profile = np.asarray(
        outer_pts
        + [tuple(p) for p in outer]
        + [tuple(p) for p in lip]
        + [tuple(p) for p in inner[::-1]]
        + inner_floor[::-1]
    )
    mesh = fc.lathe(profile, 56)
    bands = [(0, 6), (6, 12), (12, 18), (18, len(outer) - 1)]
    groups = [np.vstack([outer[a : b + 1], inner[a : b + 1]]) for a, b in bands]
    groups[-1] = np.vstack([groups[-1], np.asarray(lip)])
    floor = np.vstack([np.asarray(outer_pts), outer[:1], inner[:1], np.asarray(inner_floor)])
    parts = fc.revolved_hulls(groups, 12) + fc.revolved_hulls([floor], 6)
    shift = -mesh.center_mass
    mesh = fc.finish(mesh)
    for part in parts:
        part.apply_translation(shift)

    if material == "ceramic":
        colors = ["white", "white", "blue", "black", "green", "red", "yellow", "beige", "grey"]
        mass = float(np.clip(mesh.volume * _u(rng, 2000, 2400), 0.1, 0.6))
    else:
        colors = ["red", "blue", "green", "orange", "pink", "purple", "yellow", "white"]
        mass = float(np.clip(mesh.volume * _u(rng, 950, 1200), 0.05, 0.3))
    color_word, rgba = fc.pick_color(rng, colors)
    return mesh, _Spec("bowl", color_word, rgba, material, mass=mass, parts=tuple(parts))


# --------------------------------------------------------------------------- box


def _box(rng: np.random.Generator, variant: str) -> tuple[trimesh.Trimesh, _Spec]:
    """Wooden blocks, cereal boxes and small cartons; at least one side <= 7 cm."""
    if variant == "wooden_block":
        size = rng.uniform(0.04, 0.08, 3)
        if rng.random() < 0.5:  # cube-ish
            size = np.clip(np.full(3, size[0]) * rng.uniform(0.92, 1.08, 3), 0.04, 0.08)
        # a 78 mm Franka hand must be able to take it from above: one horizontal side <= 7 cm
        if size[:2].min() > 0.07:
            size[int(np.argmin(size[:2]))] = _u(rng, 0.04, 0.07)
        if rng.random() < 0.5:
            mesh = fc.chamfered_box(size, _u(rng, 0.001, 0.004))
        else:
            mesh = fc.rounded_box(size, _u(rng, 0.0015, 0.005), steps=4)
        colors = ["brown", "beige", "red", "blue", "green", "yellow", "orange", "purple"]
        color_word, rgba = fc.pick_color(rng, colors)
        density = _u(rng, 550, 800)
        return fc.finish(mesh), _Spec("wooden block", color_word, rgba, "wood", density=density)
    if variant == "cereal":
        size = np.array([_u(rng, 0.17, 0.20), _u(rng, 0.055, 0.07), _u(rng, 0.24, 0.30)])
        mesh = fc.rounded_box(size, _u(rng, 0.001, 0.003), steps=3)
        colors = ["yellow", "red", "blue", "orange", "white", "green", "purple", "brown"]
        color_word, rgba = fc.pick_color(rng, colors)
        mass = _u(rng, 0.3, 0.6)
        return fc.finish(mesh), _Spec("cereal box", color_word, rgba, "cardboard", mass=mass)
    # carton: gable-top juice carton or a small box (tea, crackers, ...)
    if rng.random() < 0.45:
        side = _u(rng, 0.06, 0.07)
        depth = side * _u(rng, 0.9, 1.0)
        body_h = _u(rng, 0.13, 0.20)
        gable = side * _u(rng, 0.3, 0.45)
        body = fc.rounded_box([side, depth, body_h], 0.002, steps=2)
        body.apply_translation([0, 0, body_h / 2])
        fin = 0.006
        ridge = np.array(
            [
                [sx * side / 2 * 0.999, sy * 0.0015, body_h + gable + dz]
                for sx in (-1, 1)
                for sy in (-1, 1)
                for dz in (0.0, fin)
            ]
        )
        mesh = fc.hull(np.vstack([body.vertices, ridge]))
        colors = ["white", "orange", "yellow", "green", "red", "blue", "pink"]
        label = "juice carton"
        mass = _u(rng, 0.2, 0.9)
    else:
        size = np.array([_u(rng, 0.04, 0.07), _u(rng, 0.08, 0.16), _u(rng, 0.08, 0.2)])
        # standing on its smallest face, or lying on a long side; never flat on its largest
        # face, where both horizontal sides exceed what a 78 mm hand can take from above
        size = np.sort(size)[[0, 1, 2] if rng.random() < 0.6 else [0, 2, 1]]
        mesh = fc.rounded_box(size, _u(rng, 0.001, 0.003), steps=3)
        colors = ["red", "blue", "green", "yellow", "orange", "white", "purple", "pink", "black"]
        label = "box"
        mass = _u(rng, 0.08, 0.4)
    color_word, rgba = fc.pick_color(rng, colors)
    return fc.finish(mesh), _Spec(label, color_word, rgba, "cardboard", mass=mass)


# --------------------------------------------------------------------------- can


def _can(rng: np.random.Generator, variant: str) -> tuple[trimesh.Trimesh, _Spec]:
    """Cans with rolled lips, a recessed lid and (soda) a necked top and domed bottom."""
    if variant in ("soda", "slim"):
        if variant == "soda":
            r, height = _u(rng, 0.0326, 0.0334), _u(rng, 0.119, 0.124)
            colors = [
                "red",
                "silver",
                "blue",
                "green",
                "orange",
                "white",
                "black",
                "yellow",
                "purple",
            ]
            label, mass = "soda can", _u(rng, 0.33, 0.39)
        else:
            r, height = _u(rng, 0.026, 0.0295), _u(rng, 0.135, 0.17)
            colors = ["black", "blue", "silver", "green", "pink", "white", "orange"]
            label, mass = "energy drink can", _u(rng, 0.27, 0.37)
        neck_h = _u(rng, 0.009, 0.014)
        r_top = r * _u(rng, 0.8, 0.86)
        dome = _u(rng, 0.006, 0.011)
        lid = _u(rng, 0.003, 0.005)
        pts = [
            (0.0, dome),
            (0.55 * r, dome * 0.55),
            (0.78 * r, 0.0012),
            (0.82 * r, 0.0),
            (0.86 * r, 0.0),
            (0.93 * r, 0.002),
            (0.985 * r, 0.005),
            (r, 0.008),
        ]
        pts += [(r, float(z)) for z in np.linspace(0.012, height - neck_h - 0.002, 6)]
        for s in np.linspace(0, 1, 8)[1:]:
            rr = r_top + (r - r_top) * 0.5 * (1 + np.cos(np.pi * s))
            pts.append((float(rr), float(height - neck_h - 0.002 + s * (neck_h - 0.0005))))
        # rolled lip and recessed lid
        pts += [
            (r_top + 0.0008, height - 0.0015),
            (r_top + 0.0006, height - 0.0002),
            (r_top - 0.0004, height),
            (r_top - 0.0012, height - 0.001),
            (r_top - 0.0018, height - lid),
            (0.0, height - lid),
        ]
        material = "metal"
    elif variant == "soup":
        r, height = _u(rng, 0.031, 0.0362), _u(rng, 0.075, 0.118)
        ribs = int(rng.integers(0, 6))
        lid = _u(rng, 0.002, 0.0035)
        bead = 0.0009
        pts = [
            (0.0, lid),
            (r - 0.0025, lid),
            (r - 0.0012, 0.0002),
            (r + bead * 0.6, 0.0),
            (r + bead, 0.0015),
            (r + bead * 0.5, 0.003),
            (r, 0.0045),
        ]
        zs = np.linspace(0.006, height - 0.006, 40)
        for z in zs:
            rr = r
            if ribs:
                phase = (z - 0.006) / (height - 0.012) * (ribs + 1)
                rr -= (
                    0.0007
                    * np.exp(-(((phase - np.round(phase)) / 0.08) ** 2))
                    * (0.5 < phase < ribs + 0.5)
                )
            pts.append((rr, float(z)))
        pts += [
            (r, height - 0.0045),
            (r + bead * 0.5, height - 0.003),
            (r + bead, height - 0.0015),
            (r + bead * 0.6, height),
            (r - 0.0012, height - 0.0002),
            (r - 0.0025, height - lid),
            (0.0, height - lid),
        ]
        colors = ["red", "white", "orange", "green", "blue", "yellow"]
        label, mass, material = "soup can", _u(rng, 0.3, 0.45), "metal"
    elif variant == "pringles":
        r, height = _u(rng, 0.0362, 0.0366), _u(rng, 0.228, 0.232)
        lid_h = _u(rng, 0.010, 0.013)
        r_lid = r + 0.0004
        pts = [
            (0.0, 0.0015),
            (r - 0.002, 0.0015),
            (r - 0.001, 0.0),
            (r + 0.0003, 0.0008),
            (r, 0.003),
        ]
        pts += [(r, float(z)) for z in np.linspace(0.006, height - lid_h - 0.001, 8)]
        pts += [
            (r_lid, height - lid_h),
            (r_lid, height - 0.0015),
            (r_lid - 0.0012, height),
            (r - 0.004, height),
            (r - 0.005, height - 0.0012),
            (0.0, height - 0.0012),
        ]
        colors = ["red"]
        label, mass, material = "pringles can", _u(rng, 0.15, 0.22), "cardboard"
    else:  # pragma: no cover - guarded by generate()
        raise ValueError(variant)
    mesh = fc.finish(fc.lathe(np.asarray(pts), 56))
    color_word, rgba = fc.pick_color(rng, colors, jitter=0.03)
    return mesh, _Spec(label, color_word, rgba, material, mass=mass)


# --------------------------------------------------------------------------- hammer

_WOOD, _STEEL = 600.0, 7850.0


def _handle(
    rng: np.random.Generator, length: float, major: float, minor: float, x_end: float
) -> trimesh.Trimesh:
    """Handle along +X from x=0 (butt) to ``x_end``: elliptical section, swelled grip."""
    flare = _u(rng, 0.05, 0.18)
    waist = _u(rng, 0.0, 0.12)
    xs = np.concatenate(
        [0.008 * (1 - np.cos(np.linspace(0.25, np.pi / 2, 5))), np.linspace(0.012, x_end, 22)]
    )
    s = xs / length
    prof = (
        1
        + flare * np.exp(-(((s - 0.05) / 0.08) ** 2))
        - waist * np.exp(-(((s - 0.55) / 0.2) ** 2))
        - 0.08 * _smoothstep((s - 0.7) / 0.3)
    )
    cap = np.sqrt(np.clip(1 - ((0.008 - np.minimum(xs, 0.008)) / 0.008) ** 2, 0, 1))
    prof = prof * np.maximum(cap, 0.25)
    theta = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    sec = np.stack([np.cos(theta) * major / 2, np.sin(theta) * minor / 2], -1)
    section = prof[:, None, None] * sec[None]
    path = np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)], 1)
    return fc.sweep(path, section, (np.array([-0.0005, 0, 0]), np.array([x_end + 0.002, 0, 0])))


def _rod_y(
    profile: np.ndarray, y0: float, direction: float, x: float, segments: int = 32
) -> trimesh.Trimesh:
    """A lathe about the Y axis: profile (r, d) with d the distance from ``y0`` along
    ``direction`` (+1 / -1), centred on the line (x, *, 0)."""
    mesh = fc.lathe(profile, segments)
    mesh.apply_transform(fc.rotation_z_to("y"))
    if direction < 0:
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [0, 0, 1]))
    mesh.apply_translation([x, y0, 0])
    return mesh


def _face_profile(r_face: float, r_neck: float, length: float, chamfer: float) -> np.ndarray:
    """(r, d) lathe profile of a striking face: neck radius -> face radius, chamfered face."""
    return np.array(
        [
            (0.0, 0.0),
            (r_neck, 0.0),
            (r_neck, 0.3 * length),
            (r_face * 0.98, 0.8 * length),
            (r_face, length - chamfer),
            (r_face - chamfer, length),
            (0.0, length),
        ]
    )


def _claw(
    rng: np.random.Generator, x_h: float, eye: float, hd: float, hz: float, reach: float
) -> list[trimesh.Trimesh]:
    """A curved, split claw leaving the eye block towards -Y and bending towards -X.

    A solid root (slightly larger cross-section) holds two tapering tines separated along Z by a
    gap that widens towards the tips; the tines never touch each other and leave the root through
    its end face, so every boolean join is transverse (no grazing slivers).
    """
    bend = _u(rng, 0.5, 1.1)  # radians the claw turns towards the handle
    r_bend = _u(rng, 0.04, 0.08)
    straight = max(0.0, reach - r_bend * np.sin(bend))
    if straight == 0.0:
        r_bend = reach / np.sin(bend)
    n = 20
    u = np.linspace(0, 1, n)
    sl = u * (straight + r_bend * bend)
    y0 = -eye + 0.004
    a = np.clip((sl - straight) / r_bend, 0.0, None)
    px = np.where(sl <= straight, x_h, x_h - r_bend * (1 - np.cos(a)))
    py = np.where(sl <= straight, y0 - sl, y0 - straight - r_bend * np.sin(a))
    path = np.stack([px, py, np.zeros(n)], 1)
    depth = hd * (0.95 - 0.7 * u**1.3)  # in-plane thickness, tapering
    tine_w = hz * 0.5 * (1 - 0.35 * u) - 0.0006
    gap = 0.0008 + _u(rng, 0.0015, 0.004) * _smoothstep((u - 0.3) / 0.6)
    theta = np.linspace(0, 2 * np.pi, 16, endpoint=False)

    def tangent(i: int, j: int) -> np.ndarray:
        t = path[j] - path[i]
        return t / np.linalg.norm(t)

    k = int(np.searchsorted(u, 0.35))  # the root spans path[0 .. k]
    root_sec = fc.superellipse(theta, 1.0, 6.0)
    root_h = 1.08 * (tine_w + gap / 2)
    section = np.stack(
        [
            root_sec[None, :, 0] * 1.08 * depth[: k + 1, None] / 2,
            root_sec[None, :, 1] * root_h[: k + 1, None],
        ],
        -1,
    )
    caps = (path[0] - 0.002 * tangent(0, 1), path[k] + 0.0005 * tangent(k - 1, k))
    out = [fc.sweep(path[: k + 1], section, caps)]
    j = max(1, k // 2)  # tines start inside the root
    tine_sec = fc.superellipse(theta, 1.0, 3.0)
    for side in (-1.0, 1.0):
        zc = side * (tine_w / 2 + gap / 2)
        section = np.stack(
            [
                tine_sec[None, :, 0] * depth[j:, None] / 2,
                tine_sec[None, :, 1] * tine_w[j:, None] / 2 + zc[j:, None],
            ],
            -1,
        )
        caps = (
            path[j] - 0.001 * tangent(j, j + 1) + [0, 0, zc[j]],
            path[-1] + 0.001 * tangent(n - 2, n - 1) + [0, 0, zc[-1]],
        )
        out.append(fc.sweep(path[j:], section, caps))
    return out


def _hammer(rng: np.random.Generator, variant: str) -> tuple[trimesh.Trimesh, _Spec]:
    """Handle along X, head along Y at the +X end, lying flat (head and handle in the XY plane)."""
    length = _u(rng, 0.22, 0.35)
    major = _u(rng, 0.027, 0.034)
    minor = major * _u(rng, 0.72, 0.85)
    head_len = _u(rng, 0.092, 0.128)
    parts: list[trimesh.Trimesh] = []
    if variant == "mallet":
        r_head = _u(rng, 0.025, 0.033)
        hd = 2 * r_head
        x_h = length - r_head
        prof = np.array(
            [
                (0.0, 0.0),
                (r_head - 0.003, 0.0),
                (r_head, 0.003),
                (r_head, head_len - 0.003),
                (r_head - 0.003, head_len),
                (0.0, head_len),
            ]
        )
        parts.append(_rod_y(prof, -head_len / 2, 1.0, x_h, 40))
        head_density = _u(rng, 900, 1400)  # hardwood or rubber
    else:
        # the eye block is at least 2 mm larger than the handle end it holds (no grazing joins)
        hd = _u(rng, 0.022, 0.03)
        hz = max(_u(rng, 0.022, 0.028), 0.92 * minor + 0.004)
        x_h = length - hd / 2
        eye = max(_u(rng, 0.012, 0.016), 0.46 * major + _u(rng, 0.002, 0.004))
        parts.append(fc.rounded_box([hd, 2 * eye, hz], 0.003, steps=2))
        parts[-1].apply_translation([x_h, 0, 0])
        r_face = min(hd, hz) / 2 * _u(rng, 0.95, 1.15)
        head_density = _STEEL
        if variant == "club":
            body = fc.chamfered_box([hd, head_len, hz], _u(rng, 0.003, 0.006))
            body.apply_translation([x_h, 0, 0])
            parts = [body]
        elif variant == "ball_peen":
            face_len = head_len * _u(rng, 0.45, 0.55)
            parts.append(
                _rod_y(
                    _face_profile(r_face, 0.75 * r_face, face_len - 0.8 * eye, 0.0015),
                    eye * 0.8,
                    1.0,
                    x_h,
                )
            )
            r_ball = r_face * _u(rng, 0.75, 0.95)
            peen_len = head_len - face_len  # the head spans y in [-peen_len, face_len]
            neck_len = peen_len - 0.8 * eye - r_ball
            neck = np.array(
                [
                    (0.0, 0.0),
                    (0.7 * r_face, 0.0),
                    (0.55 * r_face, 0.5 * neck_len),
                    (0.6 * r_face, neck_len),
                    (0.0, neck_len),
                ]
            )
            parts.append(_rod_y(neck, -eye * 0.8, -1.0, x_h))
            ball = trimesh.creation.icosphere(subdivisions=2, radius=r_ball)
            ball.apply_translation([x_h, -(peen_len - r_ball), 0])
            parts.append(ball)
        else:  # claw
            face_len = head_len * _u(rng, 0.38, 0.48)
            parts.append(
                _rod_y(
                    _face_profile(r_face, 0.8 * r_face, face_len - 0.8 * eye, 0.002),
                    eye * 0.8,
                    1.0,
                    x_h,
                )
            )
            claw_root = len(parts)
            parts += _claw(rng, x_h, eye, hd, hz, head_len - face_len - eye + 0.002)
    # convex pieces for collision: each head part's hull, curved tines and the handle in runs
    convex: list[trimesh.Trimesh] = []
    for i, part in enumerate(parts):
        if variant == "claw" and i > claw_root:  # a tine
            convex += fc.loft_hulls(part, 16, 4)
        else:
            convex.append(fc.hull(part.vertices))
    head_parts = list(parts)
    head = fc.union(head_parts) if len(head_parts) > 1 else head_parts[0]
    x_end = x_h if variant == "mallet" else x_h + hd / 2 - 0.003
    handle = _handle(rng, length, major, minor, x_end)
    convex += fc.loft_hulls(handle, 32, 7)
    head_vol, handle_vol = head.volume, handle.volume
    mesh = fc.union([handle, head])
    # effective density: true mass of wood handle + head, spread over the whole volume
    overlap = max(0.0, head_vol + handle_vol - mesh.volume)
    mass = (handle_vol - overlap) * _WOOD + head_vol * head_density
    mass = float(np.clip(mass, 0.3, 0.9))
    x_head_start = x_h - hd / 2 - 1e-4
    head_mask = mesh.triangles_center[:, 0] > x_head_start
    head_mask |= np.abs(mesh.triangles_center[:, 1]) > major * 0.75
    shift = -mesh.center_mass
    mesh = fc.finish(mesh)
    for part in convex:
        part.apply_translation(shift)

    if variant == "mallet":
        color_word, rgba = fc.pick_color(rng, ["black", "white", "brown", "beige"])
        handle_rgba = fc.color_rgba("brown" if color_word != "brown" else "beige", rng)
        material = "plastic" if color_word in ("black", "white") else "wood"
        cols = np.tile(
            np.round(np.asarray(handle_rgba) * 255).astype(np.uint8), (len(mesh.faces), 1)
        )
        cols[head_mask] = np.round(np.asarray(rgba) * 255).astype(np.uint8)
        mesh.visual.face_colors = cols
        label = "mallet"
    else:
        wooden = rng.random() < 0.5
        colors = (
            ["brown", "beige"] if wooden else ["orange", "yellow", "red", "black", "blue", "green"]
        )
        color_word, rgba = fc.pick_color(rng, colors)
        material = "wood" if wooden else "plastic"
        head_rgba = fc.color_rgba(str(rng.choice(["silver", "silver", "grey", "black"])), rng)
        _paint(mesh, rgba, head_mask, head_rgba)
        label = {"claw": "claw hammer", "ball_peen": "ball-peen hammer", "club": "club hammer"}[
            variant
        ]
    return mesh, _Spec(label, color_word, rgba, material, mass=mass, parts=tuple(convex))


# --------------------------------------------------------------------------- API

_FAMILIES: dict[str, Callable[[np.random.Generator, str], tuple[trimesh.Trimesh, _Spec]]] = {
    "apple": _apple,
    "bottle": _bottle,
    "bowl": _bowl,
    "box": _box,
    "can": _can,
    "hammer": _hammer,
}
assert tuple(sorted(_FAMILIES)) == tuple(sorted(CATEGORIES))


def _draw_variant(category: str, rng: np.random.Generator) -> str:
    """The variant a seed's generator draws first (``_WEIGHTS``), before the family's draws."""
    known = VARIANTS[category]
    return str(known[int(rng.choice(len(known), p=np.asarray(_WEIGHTS[category])))])


def drawn_variant(category: str, seed: int) -> str:
    """The variant ``generate(category, seed)`` makes when none is named."""
    return _draw_variant(category, np.random.default_rng(int(seed)))


def generate(category: str, seed: int, variant: str | None = None) -> ObjectModel:
    """One procedural object, a pure function of its arguments.

    Args:
        category: one of ``CATEGORIES``.
        seed: any non-negative int (see ``catalog.ProceduralCatalog`` for the train/test ranges).
        variant: one of ``VARIANTS[category]`` or None to let the seed choose.

    Raises:
        ValueError: unknown category or variant (the message lists the known ones).
    """
    if category not in _FAMILIES:
        raise ValueError(f"unknown category {category!r}; known: {', '.join(CATEGORIES)}")
    known = VARIANTS[category]
    if variant is not None and variant not in known:
        raise ValueError(f"unknown {category} variant {variant!r}; known: {', '.join(known)}")
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    rng = np.random.default_rng(seed)
    drawn = _draw_variant(category, rng)
    chosen = variant or drawn
    mesh, spec = _FAMILIES[category](rng, chosen)
    volume = float(mesh.volume)
    density = spec.density if spec.density is not None else spec.mass / volume
    lo, hi = (0.3, 0.9) if category == "hammer" else _MASS_RANGE
    density = float(np.clip(density, lo / volume, hi / volume))
    suffix = f"-{variant}" if variant is not None else ""
    src_suffix = f":{variant}" if variant is not None else ""
    return ObjectModel(
        category=category,
        name=f"{category}-{seed:05d}{suffix}",
        label=spec.label,
        mesh=mesh,
        color_name=spec.color_name,
        rgba=spec.rgba,
        material=spec.material,
        density=density,
        friction=fc.friction_for(spec.material, rng),
        source=f"procedural:{category}:{seed}{src_suffix}",
        parts=spec.parts,
    )
