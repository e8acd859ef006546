"""Segmentation backends: class-agnostic instance proposals with inferred categories.

The interface (``SegmentBackend``) is one method, ``propose(frame) -> Proposals``: every object
instance the backend sees in the frame, each with a pixel mask, a box, its world-frame partial
cloud, a robust colour and category probabilities. Grounding (``grounding.py``) then scores the
proposals against each prompt, so any backend plugs in the same way.

How a LangSAM / GroundingDINO + SAM2 backend plugs in: implement ``SegmentBackend`` whose
``propose`` calls ``LangSAM().predict([image], [prompt], box_threshold=0.3, text_threshold=0.25)``
once per category name ("apple . bottle . bowl . box . can . hammer") and turns each returned
mask into a ``Proposal`` with ``make_proposal(frame, mask, category_scores)`` (masked depth
back-projected to the world frame and cleaned exactly as here); its ``mask_scores`` become the
category scores. Prompt-specific LangSAM calls (the user's own words) fit too: a backend may set
``Proposal.text_scores`` ({prompt: score}) and the grounder uses them in place of its lexicon.
Weights load in ``warm_up`` (the server reports SERVING only after it).

``GeometricBackend`` (the project's own, CPU, no downloaded weights):

1. back-project every valid pixel to world points; the table is the plane z = ``table_z`` (from
   the extrinsics), refined by the median height of the near-table points;
2. foreground = points more than ``min_height`` above the table (and below ``max_height``);
3. a 4-neighbour pixel graph over the foreground keeps an edge when the two world points are
   within a depth-scaled distance (no depth discontinuity), the surface normals agree (no crease
   between touching objects) and the Lab colours are close; connected components are fragments;
4. fragments merge when adjacent, depth-continuous along their shared boundary and of the same
   robust colour (shading splits), or when a low elongated part (hammer handle) touches a small
   achromatic/dark one (its head);
5. fragments of one object cut by an occluder merge: same colour, and the pixels between their
   closest points belong to surfaces nearer to the camera than both (the occluder), with a world
   gap below ``max_occlusion_gap``;
6. missing-depth pixels and near-table pixels at object rims join the adjacent region whose
   colour they match (dropouts at depth edges would otherwise eat the silhouettes);
7. per region: world cloud with radius outliers removed, geometric features and category
   probabilities from a small MLP (``category_model.pt``, trained on raycast/rendered views of
   the procedural families only; ``train_category_model.py``).
"""

from __future__ import annotations

import abc
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from scgrasp.objects.model import CATEGORIES
from scgrasp.types import Camera, CameraIntrinsics, RGBDFrame
from services.segment.grounding import srgb_to_lab

#: The committed category classifier, next to this file.
CATEGORY_MODEL_PATH = Path(__file__).with_name("category_model.pt")


@dataclass(frozen=True)
class Proposal:
    """One object instance as a backend sees it.

    Attributes:
        mask: (H, W) bool.
        box: (x0, y0, x1, y1) pixel box, half-open.
        points: (N, 3) float32 world points of the mask's valid depth, outliers removed.
        colors: (N, 3) uint8 colours of ``points``.
        lab: (3,) float Lab robust colour (median over the mask).
        lab_parts: (K, 3) Lab medians of the colour parts (a hammer's handle and head), K >= 1.
        category_scores: {category: probability}, sums to 1.
        features: geometric descriptor the category model used (see ``region_features``).
        height: m above the table of the highest robust point (98th percentile).
        extent: (3,) m: footprint major / minor extent and height.
        text_scores: optional {prompt: score in [0, 1]} from a text-aware backend (LangSAM).
    """

    mask: np.ndarray
    box: tuple[int, int, int, int]
    points: np.ndarray
    colors: np.ndarray
    lab: np.ndarray
    lab_parts: np.ndarray
    category_scores: dict[str, float]
    features: np.ndarray
    height: float
    extent: np.ndarray
    text_scores: dict[str, float] = field(default_factory=dict)


class Proposals(list):
    """A list of ``Proposal`` with the stage ``timings`` (seconds) of the backend."""

    def __init__(self, items=(), timings: dict[str, float] | None = None):
        super().__init__(items)
        self.timings = timings or {}


class SegmentBackend(abc.ABC):
    """What the segment core needs from a segmentation model."""

    @abc.abstractmethod
    def propose(self, frame: RGBDFrame) -> Proposals:
        """Every object instance in ``frame`` (class-agnostic), with category probabilities."""

    def warm_up(self) -> None:  # noqa: B027 - optional hook
        """Load weights; the server turns SERVING after this returns."""


@dataclass(frozen=True)
class GeometricParams:
    """Tuning of ``GeometricBackend``. Lengths in metres, colours in Lab units, areas in pixels.

    Attributes:
        table_z: the table plane's world height (the extrinsics put the table top at 0).
        refine_table: refine ``table_z`` by the median height of points within 1.5 cm of it.
        min_height: foreground points are this far above the table.
        max_height: ... and at most this high (the robot arm above the table is ignored).
        edge_dist: neighbour points further apart than ``edge_dist + edge_dist_z * z`` (z the
            depth) are a depth discontinuity.
        edge_color: neighbour pixels further apart than this in Lab (shading-tolerant) are a
            colour edge.
        normal_cos: neighbour normals with a cosine below this are a crease (touching objects).
        merge_color: adjacent fragments merge below this Lab distance of their median colours.
        merge_continuity: ... when at least this fraction of their shared boundary is
            depth-continuous.
        occlusion_color: fragments split by an occluder merge below this colour distance ...
        max_occlusion_gap: ... when their closest world points are at most this far apart.
        min_area: smaller fragments are absorbed by a continuous neighbour or dropped.
        min_object_area: final regions smaller than this are not proposed.
        fill_iterations: pixel rings of missing or near-table pixels that regions may grow into.
        fill_color: a pixel joins a growing region below this Lab distance to its colour.
        outlier_radius: cloud points with fewer than ``outlier_neighbors`` within this radius are
            removed.
        outlier_neighbors: see ``outlier_radius``.
    """

    table_z: float = 0.0
    refine_table: bool = True
    min_height: float = 0.006
    max_height: float = 0.6
    edge_dist: float = 0.006
    edge_dist_z: float = 0.012
    edge_color: float = 14.0
    normal_cos: float = 0.2
    merge_color: float = 16.0
    merge_continuity: float = 0.3
    occlusion_color: float = 14.0
    max_occlusion_gap: float = 0.15
    min_area: int = 25
    min_object_area: int = 40
    fill_iterations: int = 4
    fill_color: float = 22.0
    outlier_radius: float = 0.01
    outlier_neighbors: int = 4


def _world_points(frame: RGBDFrame) -> tuple[np.ndarray, np.ndarray]:
    """((H, W, 3) float32 world points, NaN where depth is missing; (H, W) bool valid)."""
    k = frame.camera.intrinsics
    z = frame.depth.astype(np.float32)
    valid = np.isfinite(z) & (z > 0)
    h, w = z.shape
    u = (np.arange(w, dtype=np.float32) + 0.5 - k.cx) / k.fx
    v = (np.arange(h, dtype=np.float32) + 0.5 - k.cy) / k.fy
    zz = np.where(valid, z, np.nan).astype(np.float32)
    cam = np.empty((h, w, 3), np.float32)
    cam[..., 0] = u[None, :] * zz
    cam[..., 1] = v[:, None] * zz
    cam[..., 2] = zz
    m = np.asarray(frame.camera.camera_to_world, dtype=np.float32)
    return cam @ m[:3, :3].T + m[:3, 3], valid


def _normals(pts: np.ndarray, step: int = 2) -> np.ndarray:
    """(H, W, 3) unit normals from central differences ``step`` pixels apart (NaN where
    undefined), oriented towards +z world (up) on average is not assumed: sign is arbitrary."""
    du = np.full_like(pts, np.nan)
    dv = np.full_like(pts, np.nan)
    du[:, step:-step] = pts[:, 2 * step :] - pts[:, : -2 * step]
    dv[step:-step] = pts[2 * step :] - pts[: -2 * step]
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return n / norm


class _UnionFind:
    def __init__(self, n: int):
        self.p = np.arange(n)

    def find(self, a: int) -> int:
        p = self.p
        while p[a] != a:
            p[a] = p[p[a]]
            a = p[a]
        return int(a)

    def union(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.p[max(ra, rb)] = min(ra, rb)


def _pair_stats(labels: np.ndarray, ok: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Shared-boundary statistics of labelled regions over 4-neighbour pixel pairs.

    Args:
        labels: (H, W) int, -1 = none.
        ok: (H, W, 2) bool: is the right (0) / down (1) neighbour pair depth-continuous.
        n: number of labels.

    Returns:
        (n, n) int counts of boundary pairs and (n, n) int counts of continuous ones (symmetric).
    """
    keys, conts = [], []
    for axis, (a, b) in enumerate(
        [(labels[:, :-1], labels[:, 1:]), (labels[:-1, :], labels[1:, :])]
    ):
        o = ok[:, :-1, 0] if axis == 0 else ok[:-1, :, 1]
        sel = (a >= 0) & (b >= 0) & (a != b)
        keys.append(a[sel].astype(np.int64) * n + b[sel])
        conts.append(o[sel])
    k = np.concatenate(keys)
    c = np.concatenate(conts)
    total = np.bincount(k, minlength=n * n).reshape(n, n)
    cont = np.bincount(k, weights=c.astype(np.float64), minlength=n * n).reshape(n, n)
    cont = cont.astype(np.int64)
    return total + total.T, cont + cont.T


def _relabel(labels: np.ndarray, uf: _UnionFind) -> np.ndarray:
    n = len(uf.p)
    roots = np.array([uf.find(i) for i in range(n)])
    out = np.where(labels >= 0, roots[np.maximum(labels, 0)], -1).astype(np.int32)
    return _compact(out)


class GeometricBackend(SegmentBackend):
    """The project's CPU segmenter (module docstring): geometry + colour region growing with
    occlusion-aware merging and a small category classifier.

    Args:
        params: tuning (``GeometricParams``).
        classifier: a ``CategoryClassifier`` (default: load ``CATEGORY_MODEL_PATH`` if present,
            else the hand-built geometric rules of ``rule_category_scores``).
    """

    def __init__(self, params: GeometricParams | None = None, classifier=None) -> None:
        self.params = params or GeometricParams()
        self._classifier = classifier
        self._loaded = classifier is not None

    def warm_up(self) -> None:
        self._classifier_or_load()

    def _classifier_or_load(self):
        if not self._loaded:
            from services.segment.category_model import load_default

            self._classifier = load_default()
            self._loaded = True
        return self._classifier

    # ------------------------------------------------------------------ stages
    def crop(self, frame: RGBDFrame, pad: int = 48) -> tuple[RGBDFrame, tuple[int, int]]:
        """The frame cut to the box of its above-table pixels plus ``pad`` px (intrinsics
        shifted), and the (row, column) offset of the cut. Only world heights are computed."""
        p = self.params
        k = frame.camera.intrinsics
        z = frame.depth
        h, w = z.shape
        m = np.asarray(frame.camera.camera_to_world, np.float64)
        u = (np.arange(w) + 0.5 - k.cx) / k.fx
        v = (np.arange(h) + 0.5 - k.cy) / k.fy
        zw = (m[2, 0] * u[None, :] + m[2, 1] * v[:, None] + m[2, 2]) * z + m[2, 3]
        fg = np.isfinite(zw) & (zw > p.table_z + p.min_height) & (zw < p.table_z + p.max_height)
        rows = np.flatnonzero(fg.any(axis=1))
        cols = np.flatnonzero(fg.any(axis=0))
        if not len(rows):
            return frame, (0, 0)
        v0, v1 = max(0, rows[0] - pad), min(h, rows[-1] + pad + 1)
        u0, u1 = max(0, cols[0] - pad), min(w, cols[-1] + pad + 1)
        intr = CameraIntrinsics(u1 - u0, v1 - v0, k.fx, k.fy, k.cx - u0, k.cy - v0)
        cam = Camera(intr, frame.camera.camera_to_world, frame.camera.name)
        sub = RGBDFrame(
            frame.rgb[v0:v1, u0:u1], frame.depth[v0:v1, u0:u1], cam, frame.stamp_s, frame.frame_id
        )
        return sub, (int(v0), int(u0))

    def label_regions(self, frame: RGBDFrame) -> tuple[np.ndarray, dict]:
        """(H, W) int32 region labels (-1 = table/background/unknown) and intermediates
        ({"points", "valid", "lab", "height", "timings"}) of ``frame`` (call ``crop`` first
        for speed)."""
        p = self.params
        timings: dict[str, float] = {}
        t = time.perf_counter()
        pts, valid = _world_points(frame)
        z = pts[..., 2]
        table_z = p.table_z
        if p.refine_table:
            near = valid & (np.abs(z - table_z) < 0.015)
            if near.sum() > 500:
                table_z = float(np.median(z[near][:: max(1, int(near.sum()) // 20000)]))
        height = z - table_z
        fg = valid & (height > p.min_height) & (height < p.max_height)
        depth = frame.depth
        lab = srgb_to_lab(frame.rgb)
        timings["points"] = time.perf_counter() - t

        # --- pixel graph -------------------------------------------------------------------
        t = time.perf_counter()
        nrm = _normals(pts)
        h, w = z.shape
        ok = np.zeros((h, w, 2), bool)  # depth-continuous neighbour pairs (any colour)
        keep = np.zeros((h, w, 2), bool)  # graph edges
        zs = np.where(valid, depth, 0.0)
        for axis in (0, 1):
            if axis == 0:
                a, b = np.s_[:, :-1], np.s_[:, 1:]
            else:
                a, b = np.s_[:-1, :], np.s_[1:, :]
            d3 = np.linalg.norm(pts[a] - pts[b], axis=-1)
            thr = p.edge_dist + p.edge_dist_z * np.minimum(zs[a], zs[b])
            cont = d3 < thr
            ok[(*a, axis)] = cont
            cosn = np.abs(np.sum(nrm[a] * nrm[b], axis=-1))
            crease = cosn < p.normal_cos  # NaN compares False: no crease where undefined
            dc = np.sqrt(
                (0.5 * (lab[a][..., 0] - lab[b][..., 0])) ** 2
                + (lab[a][..., 1] - lab[b][..., 1]) ** 2
                + (lab[a][..., 2] - lab[b][..., 2]) ** 2
            )
            keep[(*a, axis)] = cont & ~crease & (dc < p.edge_color) & fg[a] & fg[b]
        idx = np.full((h, w), -1, np.int64)
        fg_idx = np.flatnonzero(fg)
        idx.ravel()[fg_idx] = np.arange(len(fg_idx))
        rows, cols = [], []
        for axis in (0, 1):
            if axis == 0:
                a, b = np.s_[:, :-1], np.s_[:, 1:]
            else:
                a, b = np.s_[:-1, :], np.s_[1:, :]
            k = keep[(*a, axis)]
            rows.append(idx[a][k])
            cols.append(idx[b][k])
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        n = len(fg_idx)
        labels = np.full((h, w), -1, np.int32)
        if n == 0:
            timings["graph"] = time.perf_counter() - t
            return labels, {"points": pts, "valid": valid, "lab": lab, "timings": timings}
        g = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(n, n))
        _, comp = connected_components(g, directed=False)
        labels.ravel()[fg_idx] = comp
        timings["graph"] = time.perf_counter() - t

        # --- region merging ----------------------------------------------------------------
        t = time.perf_counter()
        labels = self._merge(labels, ok, lab, pts, depth, height)
        timings["merge"] = time.perf_counter() - t
        t = time.perf_counter()
        tsel = valid & (np.abs(height) < 0.003)
        table_lab = (
            np.median(lab[tsel][:: max(1, int(tsel.sum()) // 5000)], axis=0)
            if tsel.sum() > 50
            else np.array([70.0, 4.0, 23.0], np.float32)
        )
        labels = self._fill(labels, lab, valid, height, table_lab)
        timings["fill"] = time.perf_counter() - t
        return labels, {
            "points": pts,
            "valid": valid,
            "lab": lab,
            "timings": timings,
            "height": height,
        }

    def _region_stats(self, labels, lab, height):
        """(n, area (n,), median-ish mean Lab (n, 3), max height (n,))."""
        n = int(labels.max()) + 1
        flat = labels.ravel()
        sel = flat >= 0
        lf = flat[sel]
        area = np.bincount(lf, minlength=n)
        labf = lab.reshape(-1, 3)[sel]
        mean_lab = (
            np.stack([np.bincount(lf, weights=labf[:, i], minlength=n) for i in range(3)], 1)
            / np.maximum(area, 1)[:, None]
        )
        hf = np.nan_to_num(height.ravel()[sel])
        max_h = np.asarray(ndimage.maximum(hf, lf, index=np.arange(n)), dtype=float).reshape(n)
        return n, area, mean_lab, max_h

    def _merge(self, labels, ok, lab, pts, depth, height):
        p = self.params
        n, area, mean_lab, _ = self._region_stats(labels, lab, height)
        total, cont = _pair_stats(labels, ok, n)
        uf = _UnionFind(n)
        big = area >= p.min_area
        # 1) colour/continuity merge of adjacent fragments (shading splits)
        ii, jj = np.nonzero(np.triu(total, 1))
        frac = cont[ii, jj] / np.maximum(total[ii, jj], 1)
        dl = mean_lab[ii] - mean_lab[jj]
        dc = np.sqrt((0.5 * dl[:, 0]) ** 2 + dl[:, 1] ** 2 + dl[:, 2] ** 2)
        good = (
            big[ii]
            & big[jj]
            & (frac >= p.merge_continuity)
            & (cont[ii, jj] >= 4)
            & (dc < p.merge_color)
        )
        for i, j in zip(ii[good].tolist(), jj[good].tolist(), strict=True):
            uf.union(i, j)
        # 2) tiny fragments join the neighbour with the most continuous boundary
        small = np.flatnonzero(~big)
        if len(small):
            rows = cont[small].copy()
            rows[np.arange(len(small)), small] = 0
            rows[:, ~big] //= 4  # prefer big neighbours
            j = np.argmax(rows, axis=1)
            has = rows[np.arange(len(small)), j] > 0
            for i, jj_ in zip(small[has].tolist(), j[has].tolist(), strict=True):
                uf.union(i, jj_)
        labels = _relabel(labels, uf)
        # drop fragments still tiny (noise specks)
        n, area, _, _ = self._region_stats(labels, lab, height)
        labels = np.where((labels >= 0) & (area[np.maximum(labels, 0)] < p.min_area), -1, labels)
        labels = _compact(labels)
        labels = self._merge_parts(labels, ok, lab, pts, height)
        labels = self._merge_occluded(labels, lab, pts, depth, height)
        return labels

    def _merge_parts(self, labels, ok, lab, pts, height):
        """Hammer heads: a low elongated region touching another low region, continuous."""
        if labels.max() < 1:
            return labels
        n, _, _, max_h = self._region_stats(labels, lab, height)
        total, cont = _pair_stats(labels, ok, n)
        ii, jj = np.nonzero(np.triu(cont, 1))
        sel = (cont[ii, jj] >= 4) & (cont[ii, jj] / np.maximum(total[ii, jj], 1) >= 0.3)
        sel &= np.maximum(max_h[ii], max_h[jj]) <= 0.075
        ii, jj = ii[sel], jj[sel]
        if not len(ii):
            return labels
        slices = ndimage.find_objects(labels + 1)
        shape: dict[int, tuple[float, float]] = {}

        def fp(i):
            if i not in shape:
                sl = slices[i]
                shape[i] = _footprint(pts[sl], labels[sl] == i)
            return shape[i]

        uf = _UnionFind(n)
        for i, j in zip(ii.tolist(), jj.tolist(), strict=True):
            el = [fp(k)[0] > 2.5 * max(fp(k)[1], 1e-3) and fp(k)[0] > 0.08 for k in (i, j)]
            if any(el):
                uf.union(i, j)
        return _relabel(labels, uf)

    def _merge_occluded(self, labels, lab, pts, depth, height):
        """Fragments of one object cut by a nearer occluder."""
        p = self.params
        n, area, mean_lab, max_h = self._region_stats(labels, lab, height)
        if n < 2:
            return labels
        zimg = np.where(np.isfinite(depth), depth, np.inf)
        cand = [i for i in range(n) if area[i] >= p.min_area]
        slices = ndimage.find_objects(labels + 1)
        coords = {}
        for i in cand:
            sl = slices[i]
            m = labels[sl] == i
            edge = m & ~ndimage.binary_erosion(m)
            vv, uu = np.nonzero(edge)
            step = max(1, len(vv) // 200)
            coords[i] = (vv[::step] + sl[0].start, uu[::step] + sl[1].start)
        uf = _UnionFind(n)
        for a_i, i in enumerate(cand):
            for j in cand[a_i + 1 :]:
                dl = mean_lab[i] - mean_lab[j]
                dc = float(np.sqrt((0.5 * dl[0]) ** 2 + dl[1] ** 2 + dl[2] ** 2))
                if dc > p.occlusion_color:
                    continue
                si, sj = slices[i], slices[j]
                gap_v = max(si[0].start - sj[0].stop, sj[0].start - si[0].stop, 0)
                gap_u = max(si[1].start - sj[1].stop, sj[1].start - si[1].stop, 0)
                if max(gap_v, gap_u) > 150:
                    continue
                vi, ui = coords[i]
                vj, uj = coords[j]
                d2 = (vi[:, None] - vj[None, :]) ** 2 + (ui[:, None] - uj[None, :]) ** 2
                k = int(np.argmin(d2))
                a, b = divmod(k, d2.shape[1])
                gap_px = float(np.sqrt(d2[a, b]))
                if gap_px < 2 or gap_px > 150:
                    continue
                pa, pb = pts[vi[a], ui[a]], pts[vj[b], uj[b]]
                if not (np.all(np.isfinite(pa)) and np.all(np.isfinite(pb))):
                    continue
                if float(np.linalg.norm(pa - pb)) > p.max_occlusion_gap:
                    continue
                hi_, hj_ = max_h[i], max_h[j]
                if abs(hi_ - hj_) > 0.25 * max(hi_, hj_) + 0.015:
                    continue  # one object cut in two keeps its height on both sides
                # pixels strictly between: must be a nearer surface (an occluder)
                t = np.linspace(0, 1, max(int(gap_px), 2) + 1)[1:-1]
                vv = np.round(vi[a] + (vj[b] - vi[a]) * t).astype(int)
                uu = np.round(ui[a] + (uj[b] - ui[a]) * t).astype(int)
                za = zimg[vi[a], ui[a]]
                zb = zimg[vj[b], uj[b]]
                zl = za + (zb - za) * t
                between = labels[vv, uu]
                if np.any(between == i) or np.any(between == j):
                    continue
                inner = zimg[vv, uu]
                known = np.isfinite(inner)
                nearer = inner[known] < zl[known] - 0.01
                if known.sum() >= max(1, 0.5 * len(t)) and np.mean(nearer) > 0.8:
                    uf.union(i, j)
        return _relabel(labels, uf)

    def _fill(self, labels, lab, valid, height, table_lab):
        """Grow regions into missing-depth pixels (up to ``fill_iterations`` px) and into
        near-table pixels whose colour is the region's and not the table's (bowl floors, rims),
        keeping only grown pixels connected to their region."""
        p = self.params
        n = int(labels.max()) + 1
        if n <= 0:
            return labels
        _, _, mean_lab, _ = self._region_stats(labels, lab, height)
        hh = np.nan_to_num(height, nan=0.0)
        unl = labels < 0
        dist, (iv, iu) = ndimage.distance_transform_edt(unl, return_indices=True)
        near_lbl = labels[iv, iu]
        d = lab - mean_lab[np.maximum(near_lbl, 0)]
        dc = np.sqrt((0.5 * d[..., 0]) ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2)
        dt = lab - table_lab
        dtab = np.sqrt((0.5 * dt[..., 0]) ** 2 + dt[..., 1] ** 2 + dt[..., 2] ** 2)
        colour_ok = (dc < p.fill_color) & (dc < dtab)
        missing = unl & ~valid & (dist <= p.fill_iterations)
        low = unl & valid & (hh > -0.004) & (hh <= p.min_height) & (dist <= 40) & (dtab > 18)
        grow = (missing | low) & colour_ok & (near_lbl >= 0)
        if not grow.any():
            return labels
        cand = np.where(grow, near_lbl, -1)
        out = labels.copy()
        # keep grown pixels 4-connected to their region (same label)
        both = np.where(labels >= 0, labels, cand)
        comp, _ = ndimage.label(both >= 0)
        ok_comp = np.zeros(comp.max() + 1, bool)
        ok_comp[np.unique(comp[labels >= 0])] = True
        keep = grow & ok_comp[comp]
        out[keep] = cand[keep]
        return out

    # ------------------------------------------------------------------ proposals
    def propose(self, frame: RGBDFrame) -> Proposals:
        t0 = time.perf_counter()
        sub, (v0, u0) = self.crop(frame)
        timings = {"crop": time.perf_counter() - t0}
        labels, aux = self.label_regions(sub)
        timings.update(aux["timings"])
        t = time.perf_counter()
        clf = self._classifier_or_load()
        out = []
        n = int(labels.max()) + 1
        for i in range(n):
            m = labels == i
            if m.sum() < self.params.min_object_area:
                continue
            prop = make_proposal(sub, m, aux["points"], aux["lab"], self.params, clf)
            if prop is not None:
                out.append(_uncrop(prop, frame.depth.shape, v0, u0))
        timings["describe"] = time.perf_counter() - t
        timings["total"] = time.perf_counter() - t0
        return Proposals(out, timings)


def _uncrop(prop: Proposal, shape: tuple[int, int], v0: int, u0: int) -> Proposal:
    """``prop`` of a cut frame moved back to the full (H, W) image."""
    if (v0, u0) == (0, 0) and prop.mask.shape == shape:
        return prop
    full = np.zeros(shape, bool)
    hh, ww = prop.mask.shape
    full[v0 : v0 + hh, u0 : u0 + ww] = prop.mask
    x0, y0, x1, y1 = prop.box
    return replace(prop, mask=full, box=(x0 + u0, y0 + v0, x1 + u0, y1 + v0))


def _compact(labels: np.ndarray) -> np.ndarray:
    """Relabel to 0..K-1 keeping -1."""
    sel = labels >= 0
    if not sel.any():
        return labels
    _, inv = np.unique(labels[sel], return_inverse=True)
    out = np.full_like(labels, -1)
    out[sel] = inv.astype(labels.dtype)
    return out


def _footprint(pts: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """(major, minor) extent in m of the world xy footprint of a mask's points (5-95%)."""
    xy = pts[mask][:, :2]
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    if len(xy) < 5:
        return 0.0, 0.0
    c = xy - xy.mean(0)
    _, vecs = np.linalg.eigh(c.T @ c)
    proj = c @ vecs
    lo, hi = np.percentile(proj, [3, 97], axis=0)
    e = hi - lo
    return float(max(e)), float(min(e))


def _radius_outliers(points: np.ndarray, radius: float, k: int) -> np.ndarray:
    """(N,) bool inliers: points whose ``radius``-sized voxel (m) and its 26 neighbours hold
    more than ``k`` points (a grid approximation of a radius-outlier filter, O(N log N))."""
    if len(points) <= k:
        return np.ones(len(points), bool)
    q = np.floor(points / radius).astype(np.int64)
    q -= q.min(axis=0)
    dims = q.max(axis=0) + 3
    key = ((q[:, 0] + 1) * dims[1] + (q[:, 1] + 1)) * dims[2] + (q[:, 2] + 1)
    uniq, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    total = counts[inv].copy()
    if np.all(total > k):
        return np.ones(len(points), bool)
    few = np.flatnonzero(total <= k)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                if dx == dy == dz == 0:
                    continue
                nk = key[few] + (dx * dims[1] + dy) * dims[2] + dz
                pos = np.searchsorted(uniq, nk)
                pos = np.minimum(pos, len(uniq) - 1)
                hit = uniq[pos] == nk
                total[few[hit]] += counts[pos[hit]]
    return total > k


def make_proposal(
    frame: RGBDFrame,
    mask: np.ndarray,
    points: np.ndarray | None = None,
    lab: np.ndarray | None = None,
    params: GeometricParams | None = None,
    classifier=None,
) -> Proposal | None:
    """A ``Proposal`` from a pixel mask of ``frame`` (for any backend).

    Args:
        frame: the frame.
        mask: (H, W) bool.
        points: (H, W, 3) world points of the frame (computed when None).
        lab: (H, W, 3) Lab image (computed when None).
        params: outlier-removal settings.
        classifier: ``CategoryClassifier`` or None (rule-based scores).

    Returns:
        the proposal, or None when the mask has no valid depth.
    """
    from services.segment.category_model import region_features, rule_category_scores

    p = params or GeometricParams()
    if points is None:
        points, _ = _world_points(frame)
    if lab is None:
        lab = srgb_to_lab(frame.rgb)
    vv, uu = np.nonzero(mask)
    if len(vv) == 0:
        return None
    box = (int(uu.min()), int(vv.min()), int(uu.max()) + 1, int(vv.max()) + 1)
    pw = points[vv, uu]
    good = np.all(np.isfinite(pw), axis=1)
    pw, cols = pw[good], frame.rgb[vv[good], uu[good]]
    if len(pw) < 5:
        return None
    inl = _radius_outliers(pw, p.outlier_radius, p.outlier_neighbors)
    if inl.sum() >= 5:
        pw, cols = pw[inl], cols[inl]
    mlab = lab[vv, uu]
    med = np.median(mlab, axis=0)
    parts = _lab_parts(mlab)
    feats = region_features(pw.astype(np.float64), mlab, frame.camera.camera_to_world)
    scores = classifier.predict(feats) if classifier is not None else rule_category_scores(feats)
    zs = pw[:, 2]
    hgt = float(np.percentile(zs, 98)) if len(zs) else 0.0
    major, minor = _footprint(pw[None], np.ones((1, len(pw)), bool))
    return Proposal(
        mask=mask,
        box=box,
        points=pw.astype(np.float32),
        colors=cols.astype(np.uint8),
        lab=med,
        lab_parts=parts,
        category_scores=scores,
        features=feats,
        height=hgt,
        extent=np.array([major, minor, hgt]),
    )


def _lab_parts(mlab: np.ndarray, max_parts: int = 3) -> np.ndarray:
    """(K, 3) Lab medians of up to ``max_parts`` colour clusters covering >= 8% of the mask
    (chroma/hue coarse bins), the dominant first."""
    if len(mlab) < 30:
        return np.median(mlab, axis=0)[None]
    a = np.clip(((mlab[:, 1] + 110) // 22).astype(int), 0, 9)
    b = np.clip(((mlab[:, 2] + 110) // 22).astype(int), 0, 9)
    lv = np.clip((mlab[:, 0] // 34).astype(int), 0, 2)
    key = (a * 10 + b) * 3 + lv
    vals, counts = np.unique(key, return_counts=True)
    order = np.argsort(-counts)
    out = []
    for o in order[:max_parts]:
        if counts[o] < 0.08 * len(mlab) and out:
            break
        out.append(np.median(mlab[key == vals[o]], axis=0))
    return np.array(out)


__all__ = [
    "CATEGORIES",
    "CATEGORY_MODEL_PATH",
    "GeometricBackend",
    "GeometricParams",
    "Proposal",
    "Proposals",
    "SegmentBackend",
    "make_proposal",
]
