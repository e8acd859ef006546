"""Render a contact sheet of objects: rows = categories, columns = samples.

    python -m scgrasp.objects.gallery --out docs/gallery.png [--objects DIR] [--per-category 6]

Without ``--objects`` the procedural families are shown, cycling through each category's
variants (``--split`` picks the seed range, ``--seed`` the sampling). With ``--objects`` the
folder's objects are shown. Each cell is a flat-shaded matplotlib ``Poly3DCollection`` of the
mesh in its colours (per-face colours when the mesh has them, else ``rgba``), titled with the
label, colour word, size (cm, x * y * z) and mass. Objects of one row share one scale.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from scgrasp.objects.model import CATEGORIES, ObjectModel


def face_colors(obj: ObjectModel) -> np.ndarray:
    """(F, 4) float rgba per face: the mesh's own face colours if set, else ``obj.rgba``."""
    mesh = obj.mesh
    n = len(mesh.faces)
    vis = mesh.visual
    if getattr(vis, "kind", None) == "face":
        cols = np.asarray(vis.face_colors, dtype=float) / 255.0
        if len(cols) == n:
            cols[:, 3] = obj.rgba[3]
            return cols
    return np.tile(np.asarray(obj.rgba, dtype=float), (n, 1))


def draw(
    ax, obj: ObjectModel, elev: float = 28.0, azim: float = -58.0, half_size: float | None = None
) -> None:
    """Draw one object into a 3D axes with simple Lambert shading.

    ``half_size`` (m): half the side of the cube shown (default: fit the object); pass the same
    value for every object of a row to keep their sizes comparable.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    mesh = obj.mesh
    tris = mesh.triangles
    normals = mesh.face_normals
    el, az = np.radians(elev), np.radians(azim)
    view = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    light = view + np.array([0.3, -0.2, 0.6])
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(normals @ light, 0.0, 1.0)
    cols = face_colors(obj)
    cols[:, :3] = np.clip(cols[:, :3] * shade[:, None], 0.0, 1.0)
    cols[:, 3] = np.maximum(cols[:, 3], 0.55)
    ax.add_collection3d(Poly3DCollection(tris, facecolors=cols, edgecolors=cols, linewidths=0.25))
    lo, hi = mesh.bounds
    c = (lo + hi) / 2
    r = half_size if half_size is not None else float(np.max(hi - lo)) / 2 * 0.9
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()


def title(obj: ObjectModel) -> str:
    """Two-line caption: label and colour, then size in cm and mass in g."""
    x, y, z = obj.extents * 100
    return (
        f"{obj.color_name} {obj.label}\n{x:.1f}x{y:.1f}x{z:.1f} cm, {obj.mass * 1000:.0f} g"
        f"\n{obj.name}"
    )


def collect(
    objects_dir: str | None, per_category: int, split: str, seed: int
) -> dict[str, list[ObjectModel]]:
    """Objects to show per category (procedural: cycling variants; folder: the first few)."""
    from scgrasp.objects.catalog import open_catalog
    from scgrasp.objects.families import VARIANTS

    catalog = open_catalog(objects_dir, split)
    rng = np.random.default_rng(seed)
    rows: dict[str, list[ObjectModel]] = {}
    for cat in catalog.categories():
        if objects_dir is None:
            variants = VARIANTS[cat]
            rows[cat] = [
                catalog.sample(cat, rng, variants[j % len(variants)]) for j in range(per_category)
            ]
        else:
            keys = catalog.keys(cat)[:per_category]
            rows[cat] = [catalog.get(cat, k) for k in keys]
        print(f"[gallery] {cat}: {len(rows[cat])} objects", flush=True)
    return rows


def render(rows: dict[str, list[ObjectModel]], out: Path, cell: float = 2.3) -> None:
    """Write the grid as a PNG to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cats = [c for c in CATEGORIES if rows.get(c)] + [c for c in rows if c not in CATEGORIES]
    ncol = max(len(v) for v in rows.values())
    fig = plt.figure(figsize=(cell * ncol, cell * 1.12 * len(cats)), dpi=90)
    for i, cat in enumerate(cats):
        half = max(float(np.max(o.extents)) for o in rows[cat]) / 2 * 0.85
        for j, obj in enumerate(rows[cat]):
            ax = fig.add_subplot(len(cats), ncol, i * ncol + j + 1, projection="3d")
            draw(ax, obj, half_size=half)
            ax.set_title(title(obj), fontsize=7, pad=0)
        print(f"[gallery] drew {cat}", flush=True)
    fig.subplots_adjust(left=0.01, right=0.99, top=0.97, bottom=0.01, wspace=0.02, hspace=0.25)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/gallery.png")
    ap.add_argument("--objects", default=None, help="object folder (<category>/<name>.<ext>)")
    ap.add_argument("--per-category", type=int, default=6)
    ap.add_argument("--split", default="train", choices=("train", "test"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rows = collect(args.objects, args.per_category, args.split, args.seed)
    render(rows, Path(args.out))
    print(f"[gallery] wrote {args.out}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
