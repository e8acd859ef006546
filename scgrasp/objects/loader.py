"""Load mesh files into ``ObjectModel``s in the object frame (metres, +Z up, origin at the COM).

Folder layout (``load_folder``)::

    <dir>/<category>/<name>.(obj|stl|ply|glb|gltf|off)
    <dir>/<category>/<name>.json     optional sidecar for that mesh
    <dir>/<category>/meta.json       optional sidecar for the whole category folder

Sidecar keys (all optional): ``up`` ("x" | "y" | "z" | "-x" | "-y" | "-z" | "auto"), ``scale``
(metres per file unit, e.g. 0.001 for millimetres), ``label``, ``color_name``, ``rgba``,
``material``, ``density`` (kg/m^3) or ``mass`` (kg), ``friction``, ``name``. A ``meta.json`` may
also hold per-mesh dicts keyed by file stem, e.g. ``{"up": "y", "mug_01": {"scale": 0.01}}``.
Precedence: function argument > ``<name>.json`` > ``meta.json[<name>]`` > ``meta.json`` >
the defaults below.

Processing, in order:

1. read with ``trimesh.load(..., force="mesh")`` (scenes are flattened with their transforms);
2. colour: the first of sidecar ``rgba``/``color_name``, the file's material colour or mean
   vertex / texture colour, then a per-category default (``DEFAULT_COLOR``);
3. up axis: the named file axis is rotated onto +Z. Default: "y" for glTF/GLB (the glTF spec is
   Y-up), "z" for everything else. ``"auto"``: bottles and cans stand on their longest axis
   (wider end down), hammers lie on their shortest axis, other categories keep the default;
4. units (when no ``scale`` is given): the first of metres, millimetres, centimetres, inches
   that puts the largest extent inside the category's plausible range (``SIZE_RANGE``); if none
   does (e.g. a unit-normalised mesh) the mesh is scaled so its largest extent is the category's
   typical size (``TYPICAL_SIZE``);
5. watertight: only if the mesh is not already watertight, first ``trimesh.repair.fill_holes``,
   then, if that is not enough, a remesh: the unsigned distance field from ``mesh2sdf`` on a
   ``resolution``^3 grid, marching cubes (scikit-image) at level 2/resolution and the largest
   piece kept. That surface lies about one voxel (largest extent / resolution) outside the
   input, so open sheets become thin shells. The remesh is simplified with manifold3d to at
   most ~``max_faces`` faces. Cost: about 1 s at resolution 64, 3 s at 96 (the default), 8 s
   at 128 on one CPU core;
6. winding and normals fixed (``trimesh.repair.fix_normals``), then the mesh is translated so
   its centre of mass (uniform density) is the origin.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import trimesh

from scgrasp.objects import fam_common as fc
from scgrasp.objects.model import CATEGORIES, ObjectModel

MESH_EXTENSIONS: tuple[str, ...] = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")

# Plausible largest extent (m) per category, used to guess the file's unit.
SIZE_RANGE: dict[str, tuple[float, float]] = {
    "apple": (0.04, 0.12),
    "bottle": (0.10, 0.40),
    "bowl": (0.08, 0.30),
    "box": (0.03, 0.40),
    "can": (0.05, 0.30),
    "hammer": (0.15, 0.50),
}
TYPICAL_SIZE: dict[str, float] = {
    "apple": 0.07,
    "bottle": 0.22,
    "bowl": 0.15,
    "box": 0.12,
    "can": 0.12,
    "hammer": 0.30,
}
# Candidate units, tried in this order: metres per file unit.
UNIT_CANDIDATES: tuple[tuple[str, float], ...] = (
    ("m", 1.0),
    ("mm", 0.001),
    ("cm", 0.01),
    ("inch", 0.0254),
)
DEFAULT_COLOR: dict[str, str] = {
    "apple": "red",
    "bottle": "clear",
    "bowl": "white",
    "box": "brown",
    "can": "silver",
    "hammer": "brown",
}
DEFAULT_MATERIAL: dict[str, str] = {
    "apple": "organic",
    "bottle": "plastic",
    "bowl": "ceramic",
    "box": "cardboard",
    "can": "metal",
    "hammer": "wood",
}
# Default mass (kg) per category when neither density nor mass is given; apples use a density.
DEFAULT_MASS: dict[str, float] = {
    "bottle": 0.3,
    "bowl": 0.3,
    "box": 0.3,
    "can": 0.35,
    "hammer": 0.6,
}
APPLE_DENSITY = 830.0
MASS_RANGE = (0.05, 1.0)

_AXES = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}


def _check_category(category: str) -> None:
    if category not in CATEGORIES:
        raise ValueError(f"unknown category {category!r}; known: {', '.join(CATEGORIES)}")


def read_sidecar(path: Path) -> dict:
    """Merged sidecar settings for mesh file ``path`` (see the module docstring)."""
    path = Path(path)
    out: dict = {}
    meta = path.parent / "meta.json"
    for file, per_name in ((meta, False), (meta, True), (path.with_suffix(".json"), False)):
        if not file.is_file():
            continue
        try:
            data = json.loads(file.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{file}: unreadable sidecar: {exc}") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{file}: sidecar must be a JSON object")
        if file == meta and per_name:
            data = data.get(path.stem, {})
            if not isinstance(data, dict):
                continue
        elif file == meta:
            data = {k: v for k, v in data.items() if not isinstance(v, dict)}
        out.update(data)
    return out


def up_rotation(up: str) -> np.ndarray:
    """(4, 4) rotation taking the file's ``up`` axis ("y", "-z", ...) onto +Z."""
    key = up.strip().lower()
    sign = -1.0 if key.startswith("-") else 1.0
    key = key.lstrip("+-")
    if key not in _AXES:
        raise ValueError(f"up must be one of x, y, z, -x, -y, -z, auto; got {up!r}")
    src = sign * _AXES[key]
    z = _AXES["z"]
    if np.allclose(src, z):
        return np.eye(4)
    if np.allclose(src, -z):
        return trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0])
    axis = np.cross(src, z)
    return trimesh.transformations.rotation_matrix(np.pi / 2, axis)


def _auto_up(mesh: trimesh.Trimesh, category: str, default: str) -> str:
    """Guess the up axis from the shape (see module docstring, step 3)."""
    ext = mesh.extents
    if category in ("bottle", "can"):
        k = int(np.argmax(ext))
        v = mesh.vertices - mesh.bounds.mean(0)
        coord = v[:, k]
        others = np.delete(v, k, axis=1)
        rad = np.linalg.norm(others, axis=1)
        lo = rad[coord < -0.25 * ext[k]]
        hi = rad[coord > 0.25 * ext[k]]
        wide_low = (lo.max() if len(lo) else 0.0) >= (hi.max() if len(hi) else 0.0)
        return ("" if wide_low else "-") + "xyz"[k]
    if category == "hammer":
        return "xyz"[int(np.argmin(ext))]
    return default


def guess_scale(largest_extent: float, category: str) -> tuple[float, str]:
    """(metres per file unit, unit name) for a mesh of this largest extent (file units)."""
    lo, hi = SIZE_RANGE[category]
    for unit, s in UNIT_CANDIDATES:
        if lo <= largest_extent * s <= hi:
            return s, unit
    return TYPICAL_SIZE[category] / largest_extent, "normalised"


def _file_rgba(mesh: trimesh.Trimesh) -> tuple[float, float, float, float] | None:
    """Mean colour from the file's material / vertex / texture colours, or None."""
    vis = mesh.visual
    try:
        if vis.kind == "texture":
            mat = getattr(vis, "material", None)
            img = getattr(mat, "image", None) or getattr(mat, "baseColorTexture", None)
            if img is not None and getattr(vis, "uv", None) is not None:
                cols = vis.to_color().vertex_colors
                return tuple(float(c) for c in np.asarray(cols, float).mean(0) / 255.0)
            main = getattr(mat, "main_color", None)
            if main is not None:
                return tuple(float(c) for c in np.asarray(main, float) / 255.0)
        elif vis.kind in ("vertex", "face"):
            cols = vis.vertex_colors if vis.kind == "vertex" else vis.face_colors
            return tuple(float(c) for c in np.asarray(cols, float).mean(0) / 255.0)
    except Exception:  # colour is best effort, geometry is what matters
        return None
    return None


def _remesh_watertight(mesh: trimesh.Trimesh, resolution: int, max_faces: int) -> trimesh.Trimesh:
    """Watertight surface around ``mesh`` via mesh2sdf + marching cubes (module step 5).

    The mesh is normalised into [-0.9, 0.9]^3, the unsigned distance field is computed on a
    ``resolution``^3 grid (``mesh2sdf.core.compute``; grid point i sits at -1 + 2 i / resolution),
    its 2/resolution level set is extracted with ``skimage.measure.marching_cubes`` and the
    largest piece (the outer shell) kept. This is ``mesh2sdf.compute(fix=True)`` without its
    second SDF pass.
    """
    import mesh2sdf.core
    import skimage.measure

    center = mesh.bounds.mean(0)
    scale = 1.8 / float(np.max(mesh.extents))
    verts = (mesh.vertices - center) * scale
    udf = np.abs(mesh2sdf.core.compute(verts, mesh.faces, resolution))
    mc_v, mc_f, _, _ = skimage.measure.marching_cubes(udf, 2.0 / resolution)
    out = trimesh.Trimesh(mc_v * (2.0 / resolution) - 1.0, mc_f, process=True)
    pieces = out.split(only_watertight=False)
    out = max(pieces, key=lambda p: float(np.max(p.extents)))
    out.apply_scale(1.0 / scale)
    out.apply_translation(center)
    if len(out.faces) > max_faces:
        out = _simplify(out, max_faces)
    return out


def _simplify(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
    """Manifold-preserving simplification (manifold3d) towards ``max_faces`` faces."""
    import manifold3d

    man = manifold3d.Manifold(
        manifold3d.Mesh(
            vert_properties=np.ascontiguousarray(mesh.vertices, dtype=np.float32),
            tri_verts=np.ascontiguousarray(mesh.faces, dtype=np.uint32),
        )
    )
    if man.status() != manifold3d.Error.NoError:
        return mesh
    tol = float(np.max(mesh.extents)) * 1e-3
    best = mesh
    for _ in range(6):
        simp = man.simplify(tol)
        res = simp.to_mesh()
        cand = trimesh.Trimesh(
            np.asarray(res.vert_properties[:, :3], float),
            np.asarray(res.tri_verts, np.int64),
            process=True,
        )
        if cand.is_watertight and cand.volume > 0:
            best = cand
        if len(best.faces) <= max_faces:
            break
        tol *= 2.0
    return best


def load_mesh_file(
    path: str | Path,
    category: str,
    name: str | None = None,
    *,
    up: str | None = None,
    scale: float | None = None,
    resolution: int = 96,
    max_faces: int = 20000,
) -> ObjectModel:
    """Read one mesh file into an ``ObjectModel`` (see the module docstring for every step).

    Args:
        path: mesh file (.obj, .stl, .ply, .glb, .gltf, .off).
        category: one of ``CATEGORIES``.
        name: object name; default: sidecar ``name`` or the file stem.
        up: the file's up axis ("x", "y", "z", "-x", "-y", "-z" or "auto"); default: sidecar,
            then "y" for .glb/.gltf and "z" otherwise.
        scale: metres per file unit; default: sidecar, then the unit heuristic.
        resolution: SDF grid size for the watertight remesh (only used when needed).
        max_faces: face budget for a remeshed surface.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: unknown category, unreadable or empty mesh, bad sidecar (names the file).
    """
    path = Path(path)
    _check_category(category)
    if not path.is_file():
        raise FileNotFoundError(f"mesh file not found: {path}")
    side = read_sidecar(path)
    try:
        loaded = trimesh.load(str(path), force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types
        raise ValueError(f"{path}: cannot read mesh: {exc}") from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"{path}: no triangles in file")
    mesh = loaded
    file_rgba = _file_rgba(mesh)

    up_axis = up or side.get("up") or ("y" if path.suffix.lower() in (".glb", ".gltf") else "z")
    if str(up_axis).lower() == "auto":
        default = "y" if path.suffix.lower() in (".glb", ".gltf") else "z"
        up_axis = _auto_up(mesh, category, default)
    try:
        rot = up_rotation(str(up_axis))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    mesh = trimesh.Trimesh(mesh.vertices.copy(), mesh.faces.copy(), process=True)
    mesh.apply_transform(rot)

    s = scale if scale is not None else side.get("scale")
    largest = float(np.max(mesh.extents))
    if largest <= 0:
        raise ValueError(f"{path}: degenerate mesh (zero extent)")
    s = float(s) if s is not None else guess_scale(largest, category)[0]
    mesh.apply_scale(s)

    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    if not (mesh.is_watertight and mesh.is_winding_consistent):
        mesh = _remesh_watertight(mesh, resolution, max_faces)
        if not mesh.is_watertight:
            raise ValueError(f"{path}: could not make the mesh watertight")
    trimesh.repair.fix_normals(mesh)
    if mesh.volume < 0:
        mesh.invert()
    mesh = fc.finish(mesh)

    color_name = side.get("color_name")
    rgba = side.get("rgba")
    if rgba is not None:
        rgba = tuple(float(c) for c in rgba) + ((1.0,) if len(rgba) == 3 else ())
        color_name = color_name or fc.nearest_color_name(rgba)
    elif color_name is not None:
        if color_name not in fc.PALETTE:
            raise ValueError(
                f"{path}: unknown color_name {color_name!r}; known: {', '.join(fc.PALETTE)}"
            )
        rgba = fc.color_rgba(color_name)
    elif file_rgba is not None and len(file_rgba) >= 3:
        rgba = tuple(file_rgba[:3]) + ((file_rgba[3],) if len(file_rgba) > 3 else (1.0,))
        color_name = fc.nearest_color_name(rgba)
    else:
        color_name = DEFAULT_COLOR[category]
        rgba = fc.color_rgba(color_name)

    material = str(side.get("material", DEFAULT_MATERIAL[category]))
    volume = float(mesh.volume)
    if "density" in side:
        density = float(side["density"])
    elif "mass" in side:
        density = float(side["mass"]) / volume
    elif category == "apple":
        density = APPLE_DENSITY
    else:
        density = DEFAULT_MASS[category] / volume
    if "density" not in side and "mass" not in side:
        density = float(np.clip(density, MASS_RANGE[0] / volume, MASS_RANGE[1] / volume))
    friction = float(side.get("friction", fc.friction_for(material)))
    return ObjectModel(
        category=category,
        name=str(name or side.get("name") or path.stem),
        label=str(side.get("label", category)),
        mesh=mesh,
        color_name=str(color_name),
        rgba=tuple(float(c) for c in rgba),
        material=material,
        density=density,
        friction=friction,
        source=str(path),
    )


def list_folder(directory: str | Path) -> dict[str, list[Path]]:
    """Mesh files per category folder, sorted by name; unknown category folders -> ValueError.

    Only sub-folders are considered; hidden folders and loose files at the top level are ignored.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"object folder not found: {directory}")
    out: dict[str, list[Path]] = {}
    for sub in sorted(p for p in directory.iterdir() if p.is_dir()):
        if sub.name.startswith((".", "_")):
            continue
        if sub.name not in CATEGORIES:
            raise ValueError(
                f"{sub}: unknown category folder {sub.name!r}; known: {', '.join(CATEGORIES)}"
            )
        files = sorted(
            p for p in sub.iterdir() if p.is_file() and p.suffix.lower() in MESH_EXTENSIONS
        )
        if files:
            out[sub.name] = files
    return out


def load_folder(directory: str | Path, **kwargs) -> dict[str, list[ObjectModel]]:
    """Every mesh under ``<directory>/<category>/``, loaded with ``load_mesh_file``.

    Returns:
        category -> objects sorted by file name (only categories with at least one file).
    Raises:
        FileNotFoundError: ``directory`` missing. ValueError: unknown category folder or a bad
        mesh (the message names the file).
    """
    return {
        cat: [load_mesh_file(p, cat, **kwargs) for p in files]
        for cat, files in list_folder(directory).items()
    }


def copy_model(model: ObjectModel) -> ObjectModel:
    """A copy of ``model`` whose meshes the caller may mutate freely."""
    return replace(model, mesh=model.mesh.copy(), parts=tuple(p.copy() for p in model.parts))
