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
6. a region whose top-down footprint is two wide blobs joined at a narrow neck is split there
   (two touching objects of one colour that meet without a depth edge: two cans of one height
   whose tops touch; ``_split_necks``);
7. missing-depth pixels and near-table pixels at object rims join the adjacent region whose
   colour they match (dropouts at depth edges would otherwise eat the silhouettes);
8. per region: world cloud with radius outliers removed, geometric features and category
   probabilities from a small MLP (``category_model.pt``, trained on rendered views of the
   procedural families only: ``python -m benchmarks.segment --train-classifier 1200``); the
   same features give the kind of object (``label_model.pt``, ``--train-labels 800``) when a
   prompt names one ("claw hammer"; ``grounding.py``).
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
from skimage.feature import peak_local_max
from skimage.morphology import convex_hull_image
from skimage.segmentation import watershed

from scgrasp.geometry import pixels_of
from scgrasp.objects.model import CATEGORIES
from scgrasp.types import Camera, CameraIntrinsics, RGBDFrame
from services.segment.grounding import linear_to_lab, srgb_to_lab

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
        split_cell: cell of the top-down footprint grid in which a region is split at a neck
            (module docstring, step 6; 0 turns the split off).
        split_min_peak: ... into parts whose footprints are each at least twice this wide ...
        split_saddle: ... and whose neck is narrower than this fraction of the narrower part.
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
    split_cell: float = 0.002
    split_min_peak: float = 0.02
    split_saddle: float = 0.45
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


def _lab(rgb: np.ndarray) -> np.ndarray:
    """``srgb_to_lab`` of uint8 colours, the sRGB linearisation read from a 256-entry table
    (the same float32 values, without the per-pixel power)."""
    if rgb.dtype != np.uint8:
        return srgb_to_lab(rgb)
    return linear_to_lab(_SRGB_LINEAR[rgb])


def _srgb_linear_table() -> np.ndarray:
    c = np.arange(256, dtype=np.float32) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


_SRGB_LINEAR = _srgb_linear_table()


def _normals(pts: np.ndarray, idx: np.ndarray, step: int = 2) -> np.ndarray:
    """(3, len(idx)) unit normals at the flat pixel indices ``idx`` of the (H, W, 3) points,
    from central differences ``step`` pixels apart (NaN where undefined; the sign is arbitrary).
    Only the foreground pixels need normals: computing them there alone is ~7x cheaper, and
    component rows keep the arithmetic contiguous (the same float32 operations as ``np.cross``
    and ``np.linalg.norm``)."""
    h, w = pts.shape[:2]
    flat = pts.reshape(-1, 3).T
    v, u = np.divmod(idx, w)
    inside = (u >= step) & (u < w - step) & (v >= step) & (v < h - step)
    i = idx[inside]
    du = flat[:, i + step] - flat[:, i - step]
    dv = flat[:, i + step * w] - flat[:, i - step * w]
    n = np.stack(
        [
            du[1] * dv[2] - du[2] * dv[1],
            du[2] * dv[0] - du[0] * dv[2],
            du[0] * dv[1] - du[1] * dv[0],
        ]
    )
    out = np.full((3, len(idx)), np.nan, np.float32)
    with np.errstate(invalid="ignore", divide="ignore"):
        out[:, inside] = n / np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    return out


def _neighbour_pairs(idx: np.ndarray, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions (a, b) into the sorted flat pixel indices ``idx`` of every right and down
    4-neighbour pair with both pixels in ``idx`` (a the left / upper pixel)."""
    right = np.flatnonzero((np.diff(idx) == 1) & (idx[:-1] % w != w - 1))
    below = np.minimum(np.searchsorted(idx, idx + w), len(idx) - 1)
    down = np.flatnonzero(idx[below] == idx + w)
    return np.concatenate([right, down]), np.concatenate([right + 1, below[down]])


def _split_necks(
    labels: np.ndarray,
    pts: np.ndarray,
    img: np.ndarray,
    depth: np.ndarray,
    camera: Camera,
    p: GeometricParams,
) -> np.ndarray:
    """(N,) foreground labels with each region split where its top-down footprint has a neck
    (module docstring, step 6). ``_neck_parts`` finds the parts; the largest keeps the region's
    label.

    Args:
        labels: (N,) labels of the foreground pixels; pts: their (N, 3) world points.
        img: (H, W) the same labels as an image (-1 elsewhere); depth: the (H, W) depth.
        camera: the (cropped) frame's camera, to look at the free space at a neck.
        p: ``split_cell``, ``split_min_peak``, ``split_saddle``.
    """
    n = int(labels.max()) + 1
    out = labels.copy()
    next_label = n
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(n + 1))
    for r in range(n):
        sel = order[bounds[r] : bounds[r + 1]]

        def seen_empty(xyz: np.ndarray, r: int = r) -> bool:
            return _seen_empty(xyz, r, img, depth, camera)

        part = _neck_parts(pts[sel], p.split_cell, p.split_min_peak, p.split_saddle, seen_empty)
        kept, sizes = np.unique(part[part > 0], return_counts=True)
        for q in kept[np.argsort(sizes)[::-1][1:]]:
            out[sel[part == q]] = next_label
            next_label += 1
    return _compact(out) if next_label > n else out


def _seen_empty(
    xyz: np.ndarray, region: int, img: np.ndarray, depth: np.ndarray, camera: Camera
) -> bool:
    """Whether the camera sees through more of the (K, 3) world points (the observed depth
    is beyond them: they are empty space) than it sees another region in front of them (an
    occluder hides them). Points hidden by ``region`` itself count for neither."""
    row, col, z, ok = pixels_of(xyz, camera.intrinsics, camera.camera_to_world, depth.shape)
    d, lab, zc = depth[row[ok], col[ok]], img[row[ok], col[ok]], z[ok]
    beyond = ~np.isfinite(d) | (d > zc + 0.01)
    hidden = np.isfinite(d) & (d < zc - 0.01) & (lab != region)
    return int(beyond.sum()) > 0 and int(beyond.sum()) >= int(hidden.sum())


def _neck_parts(
    pts: np.ndarray, cell: float, min_peak: float, saddle: float, seen_empty
) -> np.ndarray:
    """(N,) part of each of a region's (N, 3) world points (finite: pixels with depth; 0:
    none, or one part only).

    Two touching objects of one colour whose surfaces meet without a depth edge (two cans of one
    height, their tops touching at the rim) are one region after the pixel graph: depth noise is
    as large as the gap at the point of contact. Seen from above they are two blobs joined at a
    point. The points are binned on a ``cell`` grid in xy (closed, holes filled); the
    footprint's distance transform has one basin per blob (watershed from its local maxima).
    Two adjacent basins stay apart only when both are wide (peak distance >= ``min_peak``), the
    widest point of their shared border (the saddle) is below ``saddle`` times the lower peak,
    and the camera sees empty space in the notches beside the neck (``seen_empty`` of the empty
    cells within the lower peak's distance of the saddle, inside the footprint's convex hull, at
    the lower blob's top height): an occluder that hides a strip of one object makes a neck too,
    but its notch is hidden, not seen empty. Other basins merge, highest saddle first. So a
    hammer (its handle rises into its head) and a bottle lying down (its neck into its body)
    stay whole; a region of several footprint blobs (an object cut by an occluder, step 5) is
    not split at all, and specks of stray points stay with the region. scikit-image's watershed,
    peak finder and convex hull do the image work; the merge order is the only part written
    here."""
    none = np.zeros(len(pts), np.int64)
    if len(pts) < 50:
        return none
    # two blobs 2 * min_peak wide side by side need a footprint 4 * min_peak long, 2 wide
    xy = pts[::8, :2] - pts[::8, :2].mean(0)
    ext = np.ptp(xy @ np.linalg.eigh(xy.T @ xy)[1], axis=0)
    if ext.min() < 2 * min_peak or ext.max() < 4 * min_peak:
        return none
    # a coarse grid of every 4th point first: most regions have one wide blob, cheap to see
    for c, step in ((2 * cell, 4), (cell, 1)):
        grid = _footprint_grid(pts[::step, :2], c, min_peak)
        if grid is None:
            return none
        occ, dt, lo = grid
        peaks = peak_local_max(
            dt, min_distance=2, threshold_abs=min_peak - (c - cell), exclude_border=False
        )
        if len(peaks) < 2:
            return none
    ij = np.floor((pts[:, :2] - lo) / cell).astype(int)
    shape = occ.shape
    markers = np.zeros(shape, np.int32)
    markers[tuple(peaks.T)] = np.arange(1, len(peaks) + 1)
    basin = watershed(-dt, markers, mask=occ)
    k = len(peaks) + 1
    peak = np.zeros(k)
    np.maximum.at(peak, basin.ravel(), dt.ravel())
    of_point = basin[ij[:, 0], ij[:, 1]]
    z_order = np.argsort(of_point, kind="stable")
    z_bounds = np.searchsorted(of_point[z_order], np.arange(k + 1))
    root = np.arange(k)  # flat: root[i] is basin i's part

    def top(q: int) -> float:  # 90th percentile height of the points of part q
        zs = [pts[z_order[z_bounds[i] : z_bounds[i + 1]], 2] for i in range(k) if root[i] == q]
        return float(np.percentile(np.concatenate(zs), 90))

    # saddles: the widest point of each shared border (4-neighbour cells of two basins)
    keys, widths, cells = [], [], []
    for off, b1, b2, d1, d2 in (
        ((0.5, 0.0), basin[:-1], basin[1:], dt[:-1], dt[1:]),
        ((0.0, 0.5), basin[:, :-1], basin[:, 1:], dt[:, :-1], dt[:, 1:]),
    ):
        m = (b1 != b2) & (b1 > 0) & (b2 > 0)
        keys.append(np.minimum(b1[m], b2[m]) * k + np.maximum(b1[m], b2[m]))
        widths.append(np.minimum(d1[m], d2[m]))
        cells.append(np.argwhere(m) + off)
    key, width, cell_at = np.concatenate(keys), np.concatenate(widths), np.concatenate(cells)
    o = np.lexsort((width, key))
    o = o[np.r_[key[o][1:] != key[o][:-1], True]]  # per basin pair, its widest border cell
    hull = convex_hull_image(occ)
    gi, gj = np.nonzero(hull & ~occ)
    for t in o[np.argsort(-width[o], kind="stable")]:
        ri, rj = root[key[t] // k], root[key[t] % k]
        if ri == rj:
            continue
        low = min(peak[ri], peak[rj])
        apart = low >= min_peak and width[t] < saddle * low
        if apart:
            c = cell_at[t]
            near = (gi - c[0]) ** 2 + (gj - c[1]) ** 2 <= (low / cell) ** 2
            notch = np.c_[(np.c_[gi[near], gj[near]] + 0.5) * cell + lo, np.zeros(near.sum())]
            notch[:, 2] = min(top(ri), top(rj))
            apart = bool(near.any()) and seen_empty(notch)
        if not apart:
            root[root == rj] = ri
            peak[ri] = max(peak[ri], peak[rj])
    part = root[of_point]
    return part if len(np.unique(part[part > 0])) > 1 else none


def _footprint_grid(xy: np.ndarray, cell: float, min_peak: float):
    """(occupancy, distance transform in m, grid origin) of the (N, 2) world xy points on a
    ``cell`` grid (closed, holes filled; of several blobs only a main one holding 95%), or None
    when no part of it can be ``2 * min_peak`` wide or the region is several blobs."""
    lo = xy.min(0) - 2 * cell
    ij = np.floor((xy - lo) / cell).astype(int)
    shape = tuple(ij.max(0) + 3)
    if min(shape) * cell < 2 * min_peak or shape[0] * shape[1] > 500_000:
        return None
    occ = np.zeros(shape, bool)
    occ[ij[:, 0], ij[:, 1]] = True
    occ = ndimage.binary_fill_holes(ndimage.binary_closing(occ, iterations=1))
    blob, nblob = ndimage.label(occ)
    if nblob > 1:  # pieces of one occluded object (step 5): only the main blob, if any
        area = np.bincount(blob.ravel())[1:]
        if np.sort(area)[-2] >= 0.05 * area.sum():
            return None
        occ = blob == 1 + int(np.argmax(area))
    return occ, ndimage.distance_transform_edt(occ) * cell, lo


def _colour_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shading-tolerant Lab distance (L weighted by 0.5) of (..., 3) colours."""
    return np.sqrt(
        (0.5 * (a[..., 0] - b[..., 0])) ** 2
        + (a[..., 1] - b[..., 1]) ** 2
        + (a[..., 2] - b[..., 2]) ** 2
    )


def _pair_stats(
    labels: np.ndarray, pairs: tuple[np.ndarray, np.ndarray, np.ndarray], n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Shared-boundary statistics of labelled regions over 4-neighbour pixel pairs, as a sparse
    list of the touching region pairs (a dense (n, n) matrix costs more than the ~500 graph
    fragments need).

    Args:
        labels: (N,) int labels of the foreground pixels, -1 = none.
        pairs: (a, b, cont): positions into ``labels`` of the neighbour pairs and whether each
            pair is depth-continuous.
        n: number of labels.

    Returns:
        (i, j, total, cont): the touching region pairs i < j (sorted), the number of their
        boundary pixel pairs and of the depth-continuous ones.
    """
    a, b, c = pairs
    la, lb = labels[a], labels[b]
    sel = (la >= 0) & (lb >= 0) & (la != lb)
    la, lb = la[sel].astype(np.int64), lb[sel].astype(np.int64)
    key, inv = np.unique(np.minimum(la, lb) * n + np.maximum(la, lb), return_inverse=True)
    total = np.bincount(inv, minlength=len(key))
    cont = np.bincount(inv[c[sel]], minlength=len(key))
    return key // n, key % n, total, cont


def _join(labels: np.ndarray, n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """``labels`` (-1 kept) with the label pairs (i, j) merged transitively, renumbered 0..K-1
    in the order of each group's smallest label (one sparse connected-components call instead of
    a Python union-find)."""
    g = coo_matrix((np.ones(len(i), np.int8), (i, j)), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    out = np.where(labels >= 0, comp[np.maximum(labels, 0)], -1).astype(np.int32)
    return _compact(out)


def _region_stats(labels, lab, height):
    """(n, area (n,), mean Lab (n, 3), max height (n,)) of (N,) labels (-1 = none) over (N, 3)
    Lab and (N,) heights. Bin 0 collects the unlabelled pixels (no masked copies)."""
    n = int(labels.max()) + 1
    l1 = labels + 1
    area = np.bincount(l1, minlength=n + 1)[1:]
    mean_lab = (
        np.stack([np.bincount(l1, weights=lab[:, i], minlength=n + 1)[1:] for i in range(3)], 1)
        / np.maximum(area, 1)[:, None]
    )
    max_h = np.full(n + 1, -np.inf)
    np.maximum.at(max_h, l1, np.nan_to_num(height).astype(np.float64))
    return n, area, mean_lab, max_h[1:]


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
        return _cut(frame, (slice(v0, v1), slice(u0, u1))), (int(v0), int(u0))

    def label_regions(self, frame: RGBDFrame) -> tuple[np.ndarray, dict]:
        """(H, W) int32 region labels (-1 = table/background/unknown) and intermediates
        ({"points", "valid", "lab", "height", "timings"}) of ``frame`` (call ``crop`` first
        for speed).

        The graph and the merging work on the foreground pixels only (flat index ``idx``, about
        a seventh of the crop): per-pixel arrays are (N,) / (N, 3) vectors over ``idx`` and
        neighbour relations are the explicit pair lists of ``_neighbour_pairs``."""
        p = self.params
        timings: dict[str, float] = {}
        t = time.perf_counter()
        pts, valid = _world_points(frame)
        z = pts[..., 2]
        table_z = p.table_z
        if p.refine_table:
            near = np.flatnonzero(valid & (np.abs(z - table_z) < 0.015))
            if len(near) > 500:
                table_z = float(np.median(z.ravel()[near[:: max(1, len(near) // 20000)]]))
        height = z - table_z
        fg = valid & (height > p.min_height) & (height < p.max_height)
        lab = _lab(frame.rgb)
        timings["points"] = time.perf_counter() - t

        # --- pixel graph -------------------------------------------------------------------
        t = time.perf_counter()
        h, w = z.shape
        aux = {"points": pts, "valid": valid, "lab": lab, "timings": timings, "height": height}
        labels = np.full((h, w), -1, np.int32)
        idx = np.flatnonzero(fg)
        n = len(idx)
        if n == 0:
            timings["graph"] = time.perf_counter() - t
            return labels, aux
        # component-first (3, N) copies: the per-pair arithmetic runs on contiguous rows
        fpts = pts.reshape(-1, 3).T[:, idx]
        flab = lab.reshape(-1, 3).T[:, idx]
        fheight = height.ravel()[idx]
        fz = frame.depth[fg]
        nrm = _normals(pts, idx)
        a, b = _neighbour_pairs(idx, w)
        d = fpts[:, a] - fpts[:, b]
        d3 = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        cont = d3 < p.edge_dist + p.edge_dist_z * np.minimum(fz[a], fz[b])  # no discontinuity
        cosn = np.abs(nrm[0, a] * nrm[0, b] + nrm[1, a] * nrm[1, b] + nrm[2, a] * nrm[2, b])
        crease = cosn < p.normal_cos  # NaN compares False: no crease where undefined
        keep = cont & ~crease & (_colour_dist(flab[:, a].T, flab[:, b].T) < p.edge_color)
        g = coo_matrix((np.ones(int(keep.sum()), np.int8), (a[keep], b[keep])), shape=(n, n))
        _, comp = connected_components(g, directed=False)
        timings["graph"] = time.perf_counter() - t

        # --- region merging ----------------------------------------------------------------
        t = time.perf_counter()
        flab, fpts = flab.T, fpts.T  # (N, 3) views
        fl = self._merge(comp.astype(np.int32), (a, b, cont), flab, fpts, fheight)
        fl = self._merge_occluded(fl, flab, fheight, idx, pts, frame.depth)
        if p.split_cell > 0:
            img = labels.copy()
            img.ravel()[idx] = fl
            fl = _split_necks(fl, fpts, img, frame.depth, frame.camera, p)
        labels.ravel()[idx] = fl
        timings["merge"] = time.perf_counter() - t
        t = time.perf_counter()
        tsel = np.flatnonzero(valid & (np.abs(height) < 0.003))
        table_lab = (
            np.median(lab.reshape(-1, 3)[tsel[:: max(1, len(tsel) // 5000)]], axis=0)
            if len(tsel) > 50
            else np.array([70.0, 4.0, 23.0], np.float32)
        )
        if fl.max() >= 0:
            mean_lab = _region_stats(fl, flab, fheight)[2]
            labels = self._fill(labels, lab, valid, height, table_lab, mean_lab)
        timings["fill"] = time.perf_counter() - t
        return labels, aux

    def _merge(self, labels, pairs, lab, pts, height):
        """Fragment merging (module docstring, step 4) on the (N,) foreground labels."""
        p = self.params
        n, area, mean_lab, _ = _region_stats(labels, lab, height)
        ii, jj, total, cont = _pair_stats(labels, pairs, n)
        big = area >= p.min_area
        # 1) colour/continuity merge of adjacent fragments (shading splits)
        frac = cont / np.maximum(total, 1)
        dc = _colour_dist(mean_lab[ii], mean_lab[jj])
        good = big[ii] & big[jj] & (frac >= p.merge_continuity) & (cont >= 4) & (dc < p.merge_color)
        # 2) tiny fragments join the neighbour with the most continuous boundary (big neighbours
        # preferred; ties to the lowest label): per small src, the first of (-val, dst) order
        src, dst, val = np.r_[ii, jj], np.r_[jj, ii], np.r_[cont, cont]
        val = np.where(big[dst], val, val // 4)
        from_small = ~big[src]
        src, dst, val = src[from_small], dst[from_small], val[from_small]
        order = np.lexsort((dst, -val, src))
        best = order[np.diff(src[order], prepend=-1) != 0]
        best = best[val[best] > 0]
        join_i, join_j = np.r_[ii[good], src[best]], np.r_[jj[good], dst[best]]
        labels = _join(labels, n, join_i, join_j)
        # drop fragments still tiny (noise specks)
        area = np.bincount(labels[labels >= 0], minlength=1)
        labels = np.where((labels >= 0) & (area[np.maximum(labels, 0)] < p.min_area), -1, labels)
        labels = _compact(labels)
        return self._merge_parts(labels, pairs, lab, pts, height)

    def _merge_parts(self, labels, pairs, lab, pts, height):
        """Hammer heads: a low elongated region touching another low region, continuous."""
        if labels.max() < 1:
            return labels
        n, _, _, max_h = _region_stats(labels, lab, height)
        ii, jj, total, cont = _pair_stats(labels, pairs, n)
        sel = (cont >= 4) & (cont / np.maximum(total, 1) >= 0.3)
        sel &= np.maximum(max_h[ii], max_h[jj]) <= 0.075
        ii, jj = ii[sel], jj[sel]
        if not len(ii):
            return labels
        shape: dict[int, tuple[float, float]] = {}

        def elongated(i):
            if i not in shape:
                shape[i] = _footprint(pts, labels == i)
            major, minor = shape[i]
            return major > 2.5 * max(minor, 1e-3) and major > 0.08

        pairs_ij = zip(ii.tolist(), jj.tolist(), strict=True)
        sel = np.array([elongated(i) or elongated(j) for i, j in pairs_ij], bool)
        return _join(labels, n, ii[sel], jj[sel])

    def _merge_occluded(self, labels, lab, height, idx, pts, depth):
        """Fragments of one object cut by a nearer occluder (module docstring, step 5), on the
        (N,) foreground labels at flat pixel indices ``idx`` of the (H, W) ``pts`` / ``depth``.
        Colour, box-gap and height tests are vectorised over all region pairs first; only the
        pairs passing them get the boundary-distance and occluder checks."""
        p = self.params
        n, area, mean_lab, max_h = _region_stats(labels, lab, height)
        if n < 2:
            return labels
        img = np.full(depth.size, -1, np.int32)
        img[idx] = labels
        img = img.reshape(depth.shape)
        slices = ndimage.find_objects(img + 1)
        box = np.array([[s[0].start, s[0].stop, s[1].start, s[1].stop] for s in slices])
        gap_v = np.maximum(box[:, None, 0] - box[None, :, 1], box[None, :, 0] - box[:, None, 1])
        gap_u = np.maximum(box[:, None, 2] - box[None, :, 3], box[None, :, 2] - box[:, None, 3])
        hmax = np.maximum(max_h[:, None], max_h[None, :])
        big = area >= p.min_area
        test = (
            np.triu(big[:, None] & big[None, :], 1)
            & (_colour_dist(mean_lab[:, None], mean_lab[None, :]) <= p.occlusion_color)
            & (np.maximum(np.maximum(gap_v, gap_u), 0) <= 150)
            # one object cut in two keeps its height on both sides
            & (np.abs(max_h[:, None] - max_h[None, :]) <= 0.25 * hmax + 0.015)
        )
        coords = {}

        def boundary(i):
            if i not in coords:
                sl = slices[i]
                m = img[sl] == i
                vv, uu = np.nonzero(m & ~ndimage.binary_erosion(m))
                step = max(1, len(vv) // 200)
                coords[i] = (vv[::step] + sl[0].start, uu[::step] + sl[1].start)
            return coords[i]

        def zimg(v, u):
            d = depth[v, u]
            return np.where(np.isfinite(d), d, np.inf)

        join_i, join_j = [], []
        for i, j in zip(*np.nonzero(test), strict=True):
            vi, ui = boundary(i)
            vj, uj = boundary(j)
            d2 = (vi[:, None] - vj[None, :]) ** 2 + (ui[:, None] - uj[None, :]) ** 2
            a, b = divmod(int(np.argmin(d2)), d2.shape[1])
            gap_px = float(np.sqrt(d2[a, b]))
            if gap_px < 2 or gap_px > 150:
                continue
            pa, pb = pts[vi[a], ui[a]], pts[vj[b], uj[b]]
            if not (np.all(np.isfinite(pa)) and np.all(np.isfinite(pb))):
                continue
            if float(np.linalg.norm(pa - pb)) > p.max_occlusion_gap:
                continue
            # pixels strictly between: must be a nearer surface (an occluder)
            t = np.linspace(0, 1, max(int(gap_px), 2) + 1)[1:-1]
            vv = np.round(vi[a] + (vj[b] - vi[a]) * t).astype(int)
            uu = np.round(ui[a] + (uj[b] - ui[a]) * t).astype(int)
            za = zimg(vi[a], ui[a])
            zb = zimg(vj[b], uj[b])
            zl = za + (zb - za) * t
            between = img[vv, uu]
            if np.any(between == i) or np.any(between == j):
                continue
            inner = zimg(vv, uu)
            known = np.isfinite(inner)
            nearer = inner[known] < zl[known] - 0.01
            if known.sum() >= max(1, 0.5 * len(t)) and np.mean(nearer) > 0.8:
                join_i.append(i)
                join_j.append(j)
        return _join(labels, n, np.array(join_i, int), np.array(join_j, int))

    def _fill(self, labels, lab, valid, height, table_lab, mean_lab):
        """Grow regions into missing-depth pixels (up to ``fill_iterations`` px) and into
        near-table pixels whose colour is the region's and not the table's (bowl floors, rims),
        keeping only grown pixels connected to their region.

        Only the few candidate pixels (unlabelled; missing depth, or near-table depth not of
        the table's colour) get distances and region colours; the nearest region of each comes
        from one feature transform of the crop."""
        p = self.params
        unl = labels < 0
        iv, iu = ndimage.distance_transform_edt(unl, return_distances=False, return_indices=True)
        dtab = _colour_dist(lab, table_lab)
        low = valid & (height > -0.004) & (height <= p.min_height) & (dtab > 18)
        vv, uu = np.nonzero(unl & (~valid | low))
        d2 = (iv[vv, uu] - vv) ** 2 + (iu[vv, uu] - uu) ** 2
        missing = ~valid[vv, uu]
        near = np.where(missing, d2 <= p.fill_iterations**2, d2 <= 40**2)
        vv, uu = vv[near], uu[near]
        near_lbl = labels[iv[vv, uu], iu[vv, uu]]
        dc = _colour_dist(lab[vv, uu], mean_lab[near_lbl])
        grow = (dc < p.fill_color) & (dc < dtab[vv, uu])
        if not grow.any():
            return labels
        vv, uu, near_lbl = vv[grow], uu[grow], near_lbl[grow]
        # keep grown pixels 4-connected to a region
        both = labels >= 0
        both[vv, uu] = True
        comp, _ = ndimage.label(both)
        ok_comp = np.zeros(comp.max() + 1, bool)
        ok_comp[comp[labels >= 0]] = True
        keep = ok_comp[comp[vv, uu]]
        out = labels.copy()
        out[vv[keep], uu[keep]] = near_lbl[keep]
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
        # each region is described on the cut of its box (no full-crop mask scans per region)
        for i, sl in enumerate(ndimage.find_objects(labels + 1)):
            m = labels[sl] == i if sl is not None else None
            if m is None or m.sum() < self.params.min_object_area:
                continue
            pts, lab = aux["points"][sl], aux["lab"][sl]
            prop = make_proposal(_cut(sub, sl), m, pts, lab, self.params, clf)
            if prop is not None:
                out.append(_uncrop(prop, frame.depth.shape, v0 + sl[0].start, u0 + sl[1].start))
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


def _cut(frame: RGBDFrame, sl: tuple[slice, slice]) -> RGBDFrame:
    """The (row, column) slice ``sl`` of ``frame`` (views), intrinsics shifted."""
    v0, v1, u0, u1 = sl[0].start, sl[0].stop, sl[1].start, sl[1].stop
    k = frame.camera.intrinsics
    intr = CameraIntrinsics(u1 - u0, v1 - v0, k.fx, k.fy, k.cx - u0, k.cy - v0)
    cam = Camera(intr, frame.camera.camera_to_world, frame.camera.name)
    return RGBDFrame(frame.rgb[sl], frame.depth[sl], cam, frame.stamp_s, frame.frame_id)


def _compact(labels: np.ndarray) -> np.ndarray:
    """Relabel to 0..K-1 in label order, keeping -1 (a bincount, not a sort)."""
    if labels.max() < 0:
        return labels
    present = np.bincount(labels.ravel() + 1)[1:] > 0
    new = np.append(-1, np.cumsum(present) - 1).astype(labels.dtype)
    return new[labels + 1]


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


def _radius_outliers(
    points: np.ndarray, radius: float, k: int, max_cells: int = 1 << 22
) -> np.ndarray:
    """(N,) bool inliers: points whose ``radius``-sized voxel (m) and its 26 neighbours hold
    more than ``k`` points (a grid approximation of a radius-outlier filter). The voxel counts
    come from a dense grid when it has at most ``max_cells`` cells (a region spans a few dozen
    voxels a side: one bincount), else from a sort of the voxel keys (O(N log N))."""
    if len(points) <= k:
        return np.ones(len(points), bool)
    q = np.floor(points / radius).astype(np.int64)
    q -= q.min(axis=0)
    dims = q.max(axis=0) + 3
    key = ((q[:, 0] + 1) * dims[1] + (q[:, 1] + 1)) * dims[2] + (q[:, 2] + 1)
    if np.prod(dims) <= max_cells:
        grid = np.bincount(key, minlength=int(np.prod(dims)))

        def count(kk):
            return grid[kk]

    else:
        uniq, counts = np.unique(key, return_counts=True)

        def count(kk):
            pos = np.minimum(np.searchsorted(uniq, kk), len(uniq) - 1)
            return np.where(uniq[pos] == kk, counts[pos], 0)

    total = count(key)
    few = np.flatnonzero(total <= k)
    if len(few):
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    if not dx == dy == dz == 0:
                        total[few] += count(key[few] + (dx * dims[1] + dy) * dims[2] + dz)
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
    from services.segment.category_model import (
        FEATURE_NAMES,
        region_features,
        rule_category_scores,
    )

    p = params or GeometricParams()
    if points is None:
        points, _ = _world_points(frame)
    if lab is None:
        lab = srgb_to_lab(frame.rgb)
    rr, cc = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rr) == 0:
        return None
    box = (int(cc[0]), int(rr[0]), int(cc[-1]) + 1, int(rr[-1]) + 1)
    # boolean-mask gathers (row-major, the order of np.nonzero(mask)), cheaper than fancy ones
    pw = points[mask]
    good = np.all(np.isfinite(pw), axis=1)
    pw, cols = pw[good], frame.rgb[mask][good]
    if len(pw) < 5:
        return None
    inl = _radius_outliers(pw, p.outlier_radius, p.outlier_neighbors)
    if inl.sum() >= 5:
        pw, cols = pw[inl], cols[inl]
    mlab = lab[mask]
    med = np.median(mlab, axis=0)
    parts = _lab_parts(mlab)
    feats = region_features(pw.astype(np.float64), mlab, frame.camera.camera_to_world)
    scores = classifier.predict(feats) if classifier is not None else rule_category_scores(feats)
    zs = pw[:, 2]
    hgt = float(np.percentile(zs, 98)) if len(zs) else 0.0
    # the footprint extent the features already measured (``_footprint`` of the cloud, float64)
    major = float(feats[FEATURE_NAMES.index("major")])
    minor = float(feats[FEATURE_NAMES.index("minor")])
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
    counts = np.bincount(key, minlength=300)  # == np.unique(key, return_counts=True), no sort
    vals = np.flatnonzero(counts)
    counts = counts[vals]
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
