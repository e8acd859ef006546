"""Shape completion of observed partial clouds: the pure core of the complete service (no gRPC).

For a batch of observations of one category (``Observation``: world-frame points of one object,
the camera pose, the table plane) ``Completer.complete`` does, per item:

1. **Canonicalise** exactly as the training data (for the ``rim_categories``, bottle and
   hammer, the observed points first take the item's ``rim``, the silhouette the camera
   dropped, here and in the conditioning points only, by default): the table frame (z along
   the plane's normal, z = 0 on the plane), then
   ``data.canonical_from_observation`` (origin at the visible points' footprint centroid, camera
   on the canonical -x axis, or with the checkpoint's ``canonical_yaw`` "principal" x along the
   visible points' longest horizontal extent).
   Metric, the category's fixed cube.
2. **Hypotheses**: ``num_hypotheses`` latents by few-step DDIM of the latent diffusion stage,
   conditioned on ``cond_points`` observed points (and for a ``cond_shadow`` checkpoint on
   ``data.shadow_points`` from the item's depth: where the camera did not see empty space; the
   "no shadow" token without depth); the hypotheses of *all* items go through the
   denoiser, the VAE decoder and the scoring in one batch. Each item's start noise comes from its
   own seed, so a result does not depend on what else is in the batch.
3. **Ranking** against the observation, from direct SDF queries (no grid): the observed points
   should lie on the surface (``surface_error_m`` = mean |SDF| at up to ``score_points`` observed
   points) and no surface may lie in the free space between the camera and the observed depth
   (``free_space_violation`` = fraction of probes ``p - d u`` along each camera ray ``u`` at the
   ``probe_offsets_m`` in front of observed points ``p`` with SDF < 0); with the rim (``rim_use``
   rays), each rim point's camera ray should meet the surface (``rim_miss_m`` = mean relu(min
   SDF) along the rays, from 1 cm before the point to 4.5 cm beyond it).
   ``score = exp(-(surface_error_m / surface_scale_m + free_space_violation / free_scale +
   rim_miss_m / rim_ray_scale_m))``, in (0, 1], higher is better; with the scene depth times
   ``exp(-seen_empty_fraction / seen_empty_scale)`` (its volume on a ``rank_grid``^3 grid the
   camera saw empty), evaluated best-first and only while a hypothesis can still win
   (``rank_prune``: the same choice, about half the grids); the best is chosen.
4. **Surface**: the chosen hypothesis' SDF on a ``coarse_resolution``^3 grid (33) over the cube,
   refined ``refine``x (65^3) within 1.5 coarse cells of the surface (and within the decoder's
   training clamp, ``band_cap_clamps``); **carved**: inside grid
   points below the table, and, when the item carries the scene's depth image, inside points
   the camera saw to be empty (in front of their pixel's observed depth by more than
   ``carve_margin_m``: space beyond the object's own pixels, which the probes of step 3 do not
   reach) are set outside; scikit-image marching cubes; the largest connected pieces kept; to
   the world frame. A thin-walled shape (a bowl: its deepest inside point, the half-thickness of
   its thickest part, under ``thin_ratio`` grid cells) gets one more level, twice as fine, up to
   ``thin_max_resolution`` (at 65^3 a bowl's 4 mm wall is under one 4.7 mm cell).
5. **Alignment**: Open3D point-to-plane ICP of the observed points onto the camera-facing part of
   the completed surface (correspondences within ``icp_max_distance_m``); the correction is kept
   only if it is small (``icp_max_translation_m``, ``icp_max_rotation_deg``) and improves the
   fit; the mesh moves by its inverse.
6. **Cuboid prior** (``cuboid_categories``, default box): the mesh is replaced by the
   gravity-aligned box fitted to the observed faces and the completion's inside points
   (``cuboid.fit_cuboid``) when the observed points agree with it; ``metadata["cuboid"]``.
7. **Output**: mesh (world), ``surface_points`` area-weighted samples with outward normals
   (world), every hypothesis' scores, ``object_to_world`` (= world <- canonical), timings.

If the checkpoint's diffusion stage is untrained (``"diffusion" not in stages_done``), the
hypotheses come from the stage-1 encoder run on the *partial* cloud instead (one per random
draw of ``cond_points`` observed points), and ``CompletionResult.metadata["mode"]`` says
``"encoder_fallback"`` with the reason.

Frames: world (z up, the table plane given by ``Observation.table``), canonical (the model's).
All lengths metres, all times seconds.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import open3d as o3d
import torch
import torch._dynamo  # at start, not on first use: see below
import torch.nn.functional as F
import trimesh
from scipy.spatial import cKDTree

from scgrasp.geometry import observed_free
from scgrasp.types import CameraIntrinsics, Plane
from services.complete.cuboid import CuboidConfig, CuboidFit, fit_cuboid
from services.complete.data import Cube, canonical_from_observation, sample_surface, shadow_points
from services.complete.model import CompletionModel, extract_surface

log = logging.getLogger(__name__)

# Imported with the module, not on first use: the first torch.optim.Adam (the refinement) imports
# torch._dynamo, 1.8 s here, and ICP imports Open3D, 0.9 s: the first request after a start
# took 2.2 s instead of 0.23 s. Now the process pays them at start, before SERVING.

MODE_DIFFUSION = "diffusion"
MODE_FALLBACK = "encoder_fallback"
RIM_USES = ("all", "condition", "rays", "condition_rays")


@dataclass
class InferenceConfig:
    """Inference settings. Lengths metres."""

    hypotheses: int = 4
    max_hypotheses: int = 16
    # A/B (bench complete, 5 scenes per category and level): 8 steps against 10, normal
    # clutter mean Chamfer 3.54 / 3.66 mm, easy 2.04 / 2.01, hard 6.24 / 6.19; ~9 ms less
    ddim_steps: int = 8
    coarse_resolution: int = 33
    resolution: int = 65  # final marching-cubes grid (33 refined 2x near the surface)
    # a shape whose deepest inside point is under thin_ratio cells of the final grid deep (every
    # part thinner than 2 * thin_ratio cells) is refined once more, up to thin_max_resolution
    # (0: never). Measured at 65^3 (bench complete, easy / normal): bowls 0.25-0.47 cells deep,
    # hammers 0.85-2.4, the other categories >= 2.6. Bowl at 129^3: Chamfer easy 4.30 -> 2.65,
    # normal 6.07 -> 4.84, hard 7.83 -> 6.32 mm on the same 30 scenes, 248 -> 487 ms p50.
    thin_ratio: float = 0.6
    thin_max_resolution: int = 129
    # a finer level re-evaluates grid points whose upsampled |SDF| is under its band (1.75 then
    # 1.5 cells of the coarser level) and under band_cap_clamps times the decoder's training
    # clamp (0: no cap): beyond the clamp the decoder only learnt "far" (sdf_l1), so a 3 cm cell
    # of a hammer's 17^3 level (band 5 cm) no longer sends the whole 33^3 level to the decoder
    band_cap_clamps: float = 1.0
    score_points: int = 1024
    probe_points: int = 256
    probe_offsets_m: tuple[float, ...] = (0.01, 0.02, 0.04)
    surface_scale_m: float = 0.003
    free_scale: float = 0.1
    # with the scene depth: a hypothesis is also ranked by the fraction of its volume (on a
    # rank_grid^3 grid) that the camera saw empty, exp(-fraction / seen_empty_scale)
    seen_empty_scale: float = 0.1
    rank_grid: int = 17
    # the seen-empty grid only for hypotheses whose score without that penalty can still beat
    # the best one's with it (the same choice; ~half the 17^3 ranking grids skipped)
    rank_prune: bool = True
    # the chosen hypothesis' ranking grid is the first level of its final grid (not evaluated
    # again after the refinement: the next level's band covers the refinement's small change)
    reuse_rank_grid: bool = True
    surface_samples: int = 2048
    # the returned surface samples carry the vertex normals interpolated across each face, not
    # the faces' own (the grasp sampler's antipodal test reads them; on the 65^3 mesh of a lying
    # hammer's 26 mm handle the facets' normals fail it where the round handle is gripped)
    smooth_normals: bool = True
    # test-time refinement of the chosen hypothesis (diffusion mode): Adam on the standardised
    # latent ("latent": every step decodes it through the VAE) or directly on the triplane and
    # global code it decodes to ("planes": the VAE runs once; cheaper per step), loss = mean
    # |SDF| at the observed points + free_weight * mean relu(-SDF) at the free-space probes
    # (+ rim_ray_weight * the rim rays' mean miss, ``rim_use`` rays) + prior * mean squared
    # change of what is optimised
    # (benchmarks/results/complete_refine.md: on bottle and hammer at normal clutter, 10 steps in
    # triplane space cut the Chamfer by a fifth to two fifths for ~70 ms CPU)
    refine_steps: int = 10
    refine_space: str = "planes"
    # Adam moves every feature a gradient touches by about lr x its shape's scale per step,
    # however small its gradient, so the lr sets how far the unseen parts drift. On 30
    # normal-clutter bench scenes per category (benchmarks/results/refine_s27/), 0.05 against
    # 0.1: Chamfer bowl 2.62 -> 2.22 mm (better in 28 of 30 scenes), apple 2.34 -> 2.16, can
    # 1.70 -> 1.61, hammer 4.00 -> 3.80, bottle 2.47 -> 2.47; box 2.15 -> 2.25 (worse in 19 of
    # 30). Categories that keep 0.1 (refine_lr_categories): box, whose cuboid fit reads the
    # refined shape; hammer, whose picks went 27 -> 23 of 30 completion trials at 0.05 (5 lost,
    # 1 gained; its completion 4.00 -> 3.78 mm) where box's and hammer's checkpoints were judged
    # on completion and picks together
    refine_lr: float = 0.05
    refine_lr_categories: tuple[tuple[str, float], ...] = (("box", 0.1), ("hammer", 0.1))
    refine_free_weight: float = 1.0
    refine_prior: float = 1e-4
    refine_queries: int = 768  # every k-th of the scoring queries, at most this many
    # with the scene depth: the chosen shape's inside points (on the rank_grid^3 grid) that the
    # camera saw empty join the refinement's free-space probes (at most this many; 0 = off)
    refine_scene_free: int = 256
    keep_component_fraction: float = 0.2  # keep pieces with >= this fraction of the largest area
    # ... or with at least this many observed points within keep_support_m (0: size alone): on
    # 30 normal scenes per category (benchmarks/results/refine_s27/pieces/) bowl 2.22 -> 2.20 mm
    # (better in 11, worse in 5: rim pieces the camera saw), apple 3 / 1, hammer 2 / 0 scenes
    keep_support_points: int = 10
    keep_support_m: float = 0.005
    # carving of the chosen SDF grid before marching cubes: inside points below the table, and
    # (with the scene depth) inside points the camera saw empty, in front of the observed depth by
    # more than ``carve_margin_m`` (depth noise), become outside
    carve: bool = True
    carve_margin_m: float = 0.01
    carve_guard_px: int = 0  # 1 (a 4 x 4 pooled pixel, ~6 mm at 0.9 m): hammer 5.0 -> 6.5 mm
    icp: bool = True
    icp_max_distance_m: float = 0.01
    icp_max_translation_m: float = 0.015  # largest displacement of an observed point
    icp_max_rotation_deg: float = 20.0
    icp_iterations: int = 30
    # categories whose objects are boxes: the completion is replaced by the gravity-aligned box
    # fitted to the observation and the completion where the observation agrees with it
    # (``cuboid.py``; a gable-top carton or a leaning box keeps the model's mesh)
    cuboid_categories: tuple[str, ...] = ("box",)
    cuboid: CuboidConfig = field(default_factory=CuboidConfig)
    # categories whose observation takes the item's rim points (``Observation.rim``: the
    # silhouette's pixels the camera dropped, at a neighbouring depth), and how (``rim_use``):
    # "all": the rim joins the observed points everywhere; "condition": only the canonical
    # frame and the model's conditioning points (the ranking, refinement and ICP fit the surface
    # to the observed points alone); "rays": each rim point stands for its camera ray, which
    # meets the object somewhere from rim_ray_near_m before the point to rim_ray_far_m beyond it
    # (the nearest pixel's depth lies in front of where a round handle's silhouette ray grazes
    # it): the ranking and the refinement penalise relu(min SDF along the ray); "condition_rays":
    # "condition" and "rays". Bench complete, normal clutter, Chamfer mm / F@5, the bench's 10
    # scenes (benchmarks/results/rim_s36/, rim_s37/):
    #   hammer: none 2.43 / 0.891, all 2.14 / 0.926, condition 2.27 / 0.909, rays 2.33 / 0.898,
    #     condition_rays 2.16 / 0.915 (60 scenes: none 2.57 / 0.903, condition_rays 2.43 /
    #     0.914, paired 90% [0.02, 0.26] mm better); completion picks, 30 + 30 trials: none 52,
    #     all 43 (a rim point in front of the handle biases the fingers' surface), condition_rays
    #     50 (7 lost, 5 gained)
    #   bottle: none 2.20 / 0.910, all 1.93 / 0.952, condition_rays 1.87 / 0.954 (60: none
    #     2.59 / 0.864, all 2.37 / 0.899, condition_rays 2.37 / 0.899); picks: none 54, all 53,
    #     condition_rays 56
    #   with condition_rays: box 2.18 -> 2.44 mm, bowl 2.23 -> 2.30, apple 1.75 -> 1.72, can
    #     1.57 -> 1.56 (with all, session 35: box 2.54, the cuboid reads the rim points)
    rim_categories: tuple[str, ...] = ("bottle", "hammer")
    rim_use: str = "condition_rays"
    rim_rays: int = 128  # rays per item for the ranking (the refinement takes every k-th)
    rim_ray_samples: int = 12
    rim_ray_near_m: float = 0.01
    rim_ray_far_m: float = 0.045
    rim_ray_scale_m: float = 0.003  # score *= exp(-mean miss / scale), as surface_scale_m
    rim_ray_weight: float = 1.0  # the refinement's weight of the mean miss
    refine_rim_rays: int = 48
    # precision of the decoder evaluations that rank and mesh (not the refinement's gradients):
    # "float32", "bfloat16", or "auto" = bfloat16 where the CPU multiplies it natively (AMX or
    # AVX512-BF16: the decoder's MLP 2.8x faster here; SDF within 0.02 mm mean near the surface)
    sdf_precision: str = "auto"


def native_bfloat16() -> bool:
    """Whether this CPU multiplies bfloat16 natively (AMX tiles or AVX512-BF16); without it
    bfloat16 is emulated and slower than float32. torch exposes the test only privately."""
    cpu = torch.cpu
    try:
        return bool(cpu._is_amx_tile_supported() or cpu._is_avx512_bf16_supported())
    except AttributeError:
        return False


def sdf_dtype(precision: str) -> torch.dtype:
    """The dtype of ``InferenceConfig.sdf_precision``."""
    if precision == "auto":
        return torch.bfloat16 if native_bfloat16() else torch.float32
    if precision not in ("float32", "bfloat16"):
        raise ValueError(f"sdf_precision must be auto, float32 or bfloat16, got {precision!r}")
    return getattr(torch, precision)


@dataclass
class Observation:
    """One object's observation, world frame.

    Attributes:
        points: (N, 3) float observed points of the object, metres, world frame.
        camera_to_world: (4, 4) pose of the (OpenCV) camera that saw them.
        table: the support plane (its normal is gravity's up); default z = 0, +z up.
        num_hypotheses: 0 = the config's default.
        seed: start noise and subsampling of this item.
        depth: optional (H', W') float32 metric depth of the whole scene from that camera (any
            downsampling of its image, NaN = unknown): the completion is carved where it saw
            empty space (``geometry.observed_free``). Needs ``intrinsics``.
        intrinsics: the camera's ``CameraIntrinsics`` (full-size image).
        rim: optional (M, 3) world points of the object's rim that the camera dropped, filled
            from neighbouring depths (the segment service's ``Instance.rim``): used as
            ``InferenceConfig.rim_use`` says for the ``InferenceConfig.rim_categories``,
            ignored for the others.
    """

    points: np.ndarray
    camera_to_world: np.ndarray
    table: Plane = field(default_factory=Plane)
    num_hypotheses: int = 0
    seed: int = 0
    depth: np.ndarray | None = None
    intrinsics: CameraIntrinsics | None = None
    rim: np.ndarray | None = None


@dataclass
class HypothesisScore:
    """Agreement of one hypothesis with the observation (see the module docstring)."""

    surface_error_m: float
    free_space_violation: float
    score: float
    chosen: bool = False
    seen_empty_fraction: float = 0.0  # of its volume (a 17^3 grid), with the scene depth
    # not evaluated (``InferenceConfig.rank_prune``): ``score`` is the upper bound without the
    # seen-empty penalty, and it is below the chosen one's
    score_is_bound: bool = False
    # mean relu(min SDF) along the rim's camera rays (``rim_use`` rays; 0 without them)
    rim_miss_m: float = 0.0


@dataclass
class CompletionResult:
    """One completed object.

    Attributes:
        vertices: (V, 3) float32 mesh vertices, metres, world frame (after alignment).
        faces: (F, 3) int32 triangles, counter-clockwise seen from outside.
        surface_points: (S, 3) float32 area-weighted surface samples, world frame.
        surface_normals: (S, 3) float32 outward unit normals of those.
        hypotheses: scores of every hypothesis, in sampling order; one has ``chosen``.
        object_to_world: (4, 4) world <- canonical frame the model worked in (before the ICP
            correction, which is ``metadata["icp_correction"]``, applied in the world frame).
        timings: seconds per stage (batched stages divided evenly over the items).
        metadata: ``mode`` (diffusion | encoder_fallback), ``fallback_reason``, ICP details.
        error: "" on success, else why no mesh came out (the other fields are then empty).
    """

    vertices: np.ndarray
    faces: np.ndarray
    surface_points: np.ndarray
    surface_normals: np.ndarray
    hypotheses: list[HypothesisScore]
    object_to_world: np.ndarray
    timings: dict[str, float]
    metadata: dict = field(default_factory=dict)
    error: str = ""


# --------------------------------------------------------------------------- frames


def world_from_table(table: Plane) -> np.ndarray:
    """(4, 4) world <- table frame: z along the plane's normal, z = 0 on the plane.

    For the default plane (normal +z, offset 0) this is the identity.
    """
    n = np.asarray(table.normal, dtype=float)
    n = n / np.linalg.norm(n)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    ex = ref - n * (ref @ n)
    ex /= np.linalg.norm(ex)
    ey = np.cross(n, ex)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = ex, ey, n, n * float(table.offset)
    return m


def transform(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(4, 4) transform applied to (N, 3) points."""
    return p @ m[:3, :3].T + m[:3, 3]


def subsample(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` rows of ``points`` (without replacement when there are enough)."""
    idx = rng.choice(len(points), size=n, replace=len(points) < n)
    return points[idx]


def unit_rays(points: np.ndarray, camera: np.ndarray) -> np.ndarray:
    """(N, 3) unit directions camera -> each point; 0 for a point at the camera (no NaN: a NaN
    query crashes torch's grid_sample backward, the whole process)."""
    u = points - camera
    return u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)


def rim_ray_samples(points: np.ndarray, camera: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(N, T, 3) samples ``p + d u`` along each point's camera ray ``u`` (unit, camera -> p) at
    the T ``offsets`` d (metres; negative: in front of ``p``). Same frame as the inputs."""
    u = unit_rays(points, camera)
    return points[:, None] + offsets[None, :, None] * u[:, None]


def rim_miss(sdf: np.ndarray | torch.Tensor, samples: int) -> np.ndarray | torch.Tensor:
    """Per ray, how far its ``samples`` consecutive SDF values (the last axis, R * T long) stay
    outside the surface: relu(min SDF along the ray), (..., R); 0 where the ray meets it."""
    if isinstance(sdf, torch.Tensor):
        return F.relu(sdf.unflatten(-1, (-1, samples)).amin(-1))
    return np.maximum(sdf.reshape(*sdf.shape[:-1], -1, samples).min(-1), 0.0)


def free_space_probes(
    points: np.ndarray, camera: np.ndarray, offsets: tuple[float, ...]
) -> np.ndarray:
    """(N * len(offsets), 3) probes ``p - d u``: ``d`` metres in front of each point ``p`` on the
    camera ray ``u`` (unit, camera -> p). Same frame as the inputs."""
    u = unit_rays(points, camera)
    return np.concatenate([points - d * u for d in offsets])


def keep_large_pieces(
    mesh: trimesh.Trimesh,
    fraction: float,
    observed: np.ndarray | None = None,
    support_m: float = 0.005,
    support_points: int = 10,
) -> trimesh.Trimesh:
    """Drop connected pieces (faces joined by shared edges, as ``Trimesh.split``) with less
    than ``fraction`` of the largest piece's area, unless at least ``support_points`` of the
    ``observed`` points (same frame) lie within ``support_m`` of the piece's vertices: a part
    the camera saw is kept whatever its size (a hammer's handle end seen beyond an occluder
    that hides the handle's middle). Labels and per-piece areas only: splitting into meshes
    took 60-70 ms of a 129^3 bowl's request."""
    labels = trimesh.graph.connected_component_labels(
        mesh.face_adjacency, node_count=len(mesh.faces)
    )
    areas = np.bincount(labels, weights=mesh.area_faces)
    if len(areas) <= 1:
        return mesh
    keep_piece = areas >= fraction * areas.max()
    if observed is not None and len(observed) and not keep_piece.all():
        tree = cKDTree(np.asarray(observed, dtype=float))
        for p in np.flatnonzero(~keep_piece):
            verts = mesh.vertices[np.unique(mesh.faces[labels == p])]
            near = tree.query_ball_point(verts, support_m)
            keep_piece[p] = len(set().union(*near)) >= support_points
    keep = keep_piece[labels]
    if keep.all():
        return mesh
    out = trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)
    out.remove_unreferenced_vertices()
    return out


def icp_correction(
    observed: np.ndarray,
    surface: np.ndarray,
    normals: np.ndarray,
    camera: np.ndarray,
    cfg: InferenceConfig,
) -> tuple[np.ndarray, dict]:
    """Small rigid correction aligning the completed surface to the observation (world frame).

    Point-to-plane ICP (Open3D) of ``observed`` (N, 3) onto the camera-facing samples of the
    completed surface (``surface`` (S, 3), outward ``normals`` (S, 3)). Returns (T (4, 4) to
    apply to the *completion* (the inverse of the observed -> surface transform), info). T is the
    identity when the fit does not improve or the correction exceeds the configured bounds.
    """
    reg = o3d.pipelines.registration
    facing = np.einsum("nd,nd->n", normals, camera - surface) > 0
    info: dict = {"icp_applied": False}
    if facing.sum() < 16 or len(observed) < 16:
        info["icp_reason"] = "too few points"
        return np.eye(4), info
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(observed.astype(np.float64)))
    tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(surface[facing].astype(np.float64)))
    tgt.normals = o3d.utility.Vector3dVector(normals[facing].astype(np.float64))
    d = cfg.icp_max_distance_m
    before = reg.evaluate_registration(src, tgt, d, np.eye(4))
    res = reg.registration_icp(
        src,
        tgt,
        d,
        np.eye(4),
        reg.TransformationEstimationPointToPlane(),
        reg.ICPConvergenceCriteria(max_iteration=cfg.icp_iterations),
    )
    t = np.asarray(res.transformation)
    # how far the correction moves the observed points (a rotation of a round object about its
    # own axis moves nothing; one about a far pivot does)
    shift = float(np.linalg.norm(observed @ (t[:3, :3] - np.eye(3)).T + t[:3, 3], axis=1).max())
    angle = math.degrees(math.acos(np.clip((np.trace(t[:3, :3]) - 1) / 2, -1.0, 1.0)))
    info.update(
        icp_fitness_before=float(before.fitness),
        icp_rmse_before_m=float(before.inlier_rmse),
        icp_fitness=float(res.fitness),
        icp_rmse_m=float(res.inlier_rmse),
        icp_max_displacement_m=shift,
        icp_rotation_deg=angle,
    )
    better = res.fitness > before.fitness or (
        res.fitness >= before.fitness and res.inlier_rmse < before.inlier_rmse
    )
    if shift > cfg.icp_max_translation_m or angle > cfg.icp_max_rotation_deg:
        info["icp_reason"] = "correction too large"
        return np.eye(4), info
    if not better:
        info["icp_reason"] = "no improvement"
        return np.eye(4), info
    info["icp_applied"] = True
    return np.linalg.inv(t), info


@torch.no_grad()
def batched_sdf(
    model: CompletionModel,
    planes: torch.Tensor,
    g: torch.Tensor,
    q: torch.Tensor,
    max_queries: int = 16384,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """SDF (K, M) metres (float32) of K shapes at (K, M, 3) canonical query points, in decoder
    calls of at most ``max_queries`` points in all (groups of shapes, or slices of one shape's
    queries), so the activations stay cache-sized whatever the batch. ``dtype``: the decoder's
    compute precision (bfloat16 under CPU autocast)."""
    k, m = q.shape[:2]
    out = q.new_empty(k, m)
    if m == 0:
        return out
    low = dtype != torch.float32
    with torch.autocast("cpu", dtype=dtype) if low else contextlib.nullcontext():
        if m >= max_queries:
            for i in range(k):
                for j in range(0, m, max_queries):
                    out[i : i + 1, j : j + max_queries] = model.sdf(
                        planes[i : i + 1], g[i : i + 1], q[i : i + 1, j : j + max_queries]
                    )
            return out
        step = max(1, max_queries // m)
        for i in range(0, k, step):
            out[i : i + step] = model.sdf(planes[i : i + step], g[i : i + step], q[i : i + step])
    return out


@torch.no_grad()
def batched_grid_sdf(
    model: CompletionModel,
    planes: torch.Tensor,
    g: torch.Tensor,
    n: int,
    idx: torch.Tensor,
    max_queries: int = 16384,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """``batched_sdf`` at points of the n^3 grid over the cube: idx (K, M, 3) long grid indices
    -> SDF (K, M) metres (float32), through ``SDFDecoder.grid_parts`` / ``grid_sdf`` (the first
    layer per plane and axis, once per shape), in calls of at most ``max_queries`` points."""
    k, m = idx.shape[:2]
    out = torch.empty(k, m)
    if m == 0:
        return out
    dec = model.decoder
    low = dtype != torch.float32
    with torch.autocast("cpu", dtype=dtype) if low else contextlib.nullcontext():
        step = 1 if m >= max_queries else max(1, max_queries // m)
        for i in range(0, k, step):
            parts = dec.grid_parts(planes[i : i + step], g[i : i + step], n)
            for j in range(0, m, max_queries):
                out[i : i + step, j : j + max_queries] = dec.grid_sdf(
                    parts, idx[i : i + step, j : j + max_queries]
                )
    return out


def grid_levels(resolution: int, coarsest: int = 17) -> list[int]:
    """Grid sizes doubling from ``coarsest`` until >= ``resolution``: 65 -> [17, 33, 65]."""
    levels = [coarsest]
    while levels[-1] < resolution:
        levels.append((levels[-1] - 1) * 2 + 1)
    return levels


@torch.no_grad()
def multilevel_sdf_grids(
    model: CompletionModel,
    planes: torch.Tensor,
    g: torch.Tensor,
    levels: list[int],
    bands: tuple[float, ...] = (1.75, 1.5),
    chunk: int = 16384,
    first: torch.Tensor | None = None,
    dtype: torch.dtype = torch.float32,
    cap: float = math.inf,
) -> tuple[np.ndarray, np.ndarray, float, list[int]]:
    """SDF of K shapes on a ``levels[-1]``^3 grid over the cube, evaluated coarse to fine.

    Level 0 is evaluated everywhere; each next level (twice as fine, grid points aligned) only
    where the trilinear upsampling of the previous level is within ``band`` (of that level's
    spacing) of the surface, the rest keeps the upsampled values. Level 0 of all shapes goes
    through the decoder together; each finer level shape by shape (bands differ in size).
    Like ``model.sdf_grid``, which this generalises to several levels and shapes.

    Args:
        planes, g: (K, 3, C, R, R) triplanes and (K, G) codes.
        levels: grid points per axis, e.g. [17, 33, 65].
        bands: band per refinement step in cells of the coarser level (last value repeats).
        first: (K, n0, n0, n0) level-0 grids already evaluated (e.g. at ranking, before a small
            test-time refinement: the next level's band, 1.75 coarse cells, covers the change);
            its decoder queries count as 0.
        dtype: the decoder's compute precision (``batched_sdf``).
        cap: the band in metres is at most this (e.g. the decoder's training clamp: beyond it
            the network only learnt "far", so a coarse cell that far is not re-evaluated).
    Returns:
        (grids (K, n, n, n) float32 SDF metres indexed [k, ix, iy, iz], origin (3,) metres of
        grid point [0, 0, 0] in the canonical frame, spacing metres, decoder queries per level).
    """
    h = model.cfg.cube_half
    c = model.cube_center
    k = planes.shape[0]

    def run(n: int, idx: torch.Tensor, i: int | None = None) -> torch.Tensor:
        """(K, M, 3) grid indices -> (K, M) of all shapes, or (1, M, 3) -> (1, M) of shape i."""
        shape, code = (planes, g) if i is None else (planes[i : i + 1], g[i : i + 1])
        return batched_grid_sdf(model, shape, code, n, idx, chunk, dtype)

    n0 = levels[0]
    if first is not None:
        grids, counts = first, [0]
    else:
        ar = torch.arange(n0)
        idx = torch.stack(torch.meshgrid(ar, ar, ar, indexing="ij"), -1).reshape(1, -1, 3)
        grids = run(n0, idx.expand(k, -1, -1)).view(k, n0, n0, n0)
        counts = [k * n0**3]
    for li, n in enumerate(levels[1:]):
        prev_spacing = 2 * h / (grids.shape[-1] - 1)
        fine = F.interpolate(grids[:, None], size=(n,) * 3, mode="trilinear", align_corners=True)
        fine = fine[:, 0]
        near = fine.abs() < min(bands[min(li, len(bands) - 1)] * prev_spacing, cap)
        counts.append(int(near.sum()))
        # each shape on its own band: padded to the batch's widest band, a batch of shapes
        # that differ in size paid for the largest one every time
        for i in range(k):
            nz = near[i].nonzero()
            if len(nz):
                fine[i][near[i]] = run(n, nz[None], i)[0]
        grids = fine
    spacing = 2 * h / (levels[-1] - 1)
    return grids.numpy(), c.numpy() - h, spacing, counts


# --------------------------------------------------------------------------- the core


@dataclass
class _Item:
    obs: Observation
    hyps: int
    world_from_canonical: np.ndarray
    partial: np.ndarray  # (N, 3) canonical, all observed points
    cond: np.ndarray  # (cond_points, 3) canonical
    camera: np.ndarray  # (3,) canonical camera position
    rng: np.random.Generator
    queries: np.ndarray | None = None  # (Q, 3) canonical: scoring points, then probes
    n_surface: int = 0  # how many of ``queries`` are observed points
    seen_empty: list[np.ndarray] = field(default_factory=list)  # per hypothesis (M, 3) canonical
    rank_grids: list[torch.Tensor | None] = field(default_factory=list)  # per hypothesis (n,n,n)
    # (cond_shadow, 3) canonical ``data.shadow_points`` for a cond_shadow model; NaN without them
    shadow: np.ndarray | None = None
    # (R, T, 3) canonical samples along the rim's camera rays (``rim_use`` rays), else None
    rim_rays: np.ndarray | None = None


class Completer:
    """Completion of one category's observations with one ``CompletionModel``.

    Thread-safe for concurrent calls (inference only, no state changes after construction).
    """

    def __init__(
        self, model: CompletionModel, metadata: dict, config: InferenceConfig | None = None
    ):
        self.model = model.eval()
        self.metadata = metadata
        self.config = config or InferenceConfig()
        done = list(metadata.get("stages_done", []))
        self.mode = MODE_DIFFUSION if "diffusion" in done else MODE_FALLBACK
        self.fallback_reason = (
            ""
            if self.mode == MODE_DIFFUSION
            else f"diffusion stage not trained (stages_done={done}): stage-1 encoder on the "
            f"partial cloud (trained on {metadata.get('train_config', {}).get('sdf_input', '?')}"
            " clouds)"
        )
        self.category = model.cfg.category
        self.refine_lr = dict(self.config.refine_lr_categories).get(
            self.category, self.config.refine_lr
        )
        self.sdf_dtype = sdf_dtype(self.config.sdf_precision)
        if self.config.rim_use not in RIM_USES:
            raise ValueError(f"rim_use must be one of {RIM_USES}, got {self.config.rim_use!r}")
        c = self.config.band_cap_clamps
        self.band_cap = c * model.cfg.sdf_clamp if c > 0 else math.inf

    # ---------------------------------------------------------------- steps

    def _prepare(self, obs: Observation) -> _Item:
        cfg = self.config
        hyps = obs.num_hypotheses or cfg.hypotheses
        if not 1 <= hyps <= cfg.max_hypotheses:
            raise ValueError(f"num_hypotheses must be in [1, {cfg.max_hypotheses}], got {hyps}")
        seen = np.asarray(obs.points, dtype=float)
        rim = None
        if self.category in cfg.rim_categories and obs.rim is not None and len(obs.rim):
            rim = np.asarray(obs.rim, dtype=float)
            if cfg.rim_use in ("all", "condition", "condition_rays"):
                seen = np.concatenate([seen, rim])
            if cfg.rim_use == "all":
                obs = replace(obs, points=seen, rim=None)
            if cfg.rim_use not in ("rays", "condition_rays"):
                rim = None
        w_t = world_from_table(obs.table)
        t_w = np.linalg.inv(w_t)
        pts_t = transform(t_w, seen)
        cam_t = transform(t_w, np.asarray(obs.camera_to_world, dtype=float)[None, :3, 3])[0]
        t_can = canonical_from_observation(pts_t, cam_t, self.model.cfg.canonical_yaw)
        w_can = w_t @ t_can
        can_w = np.linalg.inv(w_can)
        partial = transform(can_w, np.asarray(obs.points, dtype=float))
        camera = transform(can_w, np.asarray(obs.camera_to_world, dtype=float)[None, :3, 3])[0]
        rng = np.random.default_rng([int(obs.seed) & 0xFFFFFFFF, 7])
        cond = subsample(transform(can_w, seen), self.model.cfg.cond_points, rng)
        item = _Item(obs, hyps, w_can, partial, cond, camera, rng)
        if rim is not None:
            pick = np.random.default_rng([int(obs.seed) & 0xFFFFFFFF, 9])
            if len(rim) > cfg.rim_rays:
                rim = rim[pick.choice(len(rim), cfg.rim_rays, replace=False)]
            item.rim_rays = rim_ray_samples(
                transform(can_w, rim),
                camera,
                np.linspace(-cfg.rim_ray_near_m, cfg.rim_ray_far_m, cfg.rim_ray_samples),
            )
        mc = self.model.cfg
        if mc.cond_shadow > 0:
            sh = None
            if obs.depth is not None and obs.intrinsics is not None:
                sh = shadow_points(
                    np.asarray(obs.depth, dtype=np.float32),
                    obs.intrinsics,
                    can_w @ np.asarray(obs.camera_to_world, dtype=float),
                    Cube(mc.cube_half, tuple(mc.cube_center)),
                    mc.cond_shadow,
                    np.random.default_rng([int(obs.seed) & 0xFFFFFFFF, 8]),
                )
            item.shadow = np.full((mc.cond_shadow, 3), np.nan) if sh is None else sh
        return item

    def _hypotheses(
        self, items: list[_Item]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Planes (M, 3, C, R, R), codes (M, G) and raw latents (M, D) (None in the fallback)
        of all hypotheses of all items, M = sum H."""
        m = self.model
        if self.mode == MODE_DIFFUSION:
            cond_pts = torch.as_tensor(np.stack([it.cond for it in items]), dtype=torch.float32)
            shadow = None
            if m.cfg.cond_shadow > 0:
                shadow = m.normalise(
                    torch.as_tensor(np.stack([it.shadow for it in items]), dtype=torch.float32)
                )
            tokens = m.diffusion.condition(m.normalise(cond_pts), shadow)
            reps = torch.tensor([it.hyps for it in items])
            tokens = tokens.repeat_interleave(reps, 0)
            noise = torch.cat(
                [
                    torch.randn(
                        it.hyps,
                        m.cfg.latent_dim,
                        generator=torch.Generator().manual_seed(int(it.obs.seed) & (2**63 - 1)),
                    )
                    for it in items
                ]
            )
            z = m.diffusion.ddim(tokens, noise, self.config.ddim_steps)
            return (*m.vae.decode(z), z)
        # fallback: the encoder on H random draws of the partial cloud per item
        clouds = []
        for it in items:
            clouds.append(it.cond)
            clouds.extend(
                subsample(it.partial, m.cfg.cond_points, it.rng) for _ in range(it.hyps - 1)
            )
        return (*m.encode(torch.as_tensor(np.stack(clouds), dtype=torch.float32)), None)

    def _score(
        self, items: list[_Item], planes: torch.Tensor, g: torch.Tensor
    ) -> list[list[HypothesisScore]]:
        cfg = self.config
        queries, n_surf = [], []
        for it in items:
            s = subsample(it.partial, min(cfg.score_points, len(it.partial)), it.rng)
            p = subsample(it.partial, min(cfg.probe_points, len(it.partial)), it.rng)
            probes = free_space_probes(p, it.camera, cfg.probe_offsets_m)
            q = np.concatenate([s, probes])
            it.queries, it.n_surface = q, len(s)
            if it.rim_rays is not None:  # after the queries the refinement takes
                q = np.concatenate([q, it.rim_rays.reshape(-1, 3)])
            queries.extend([q] * it.hyps)
            n_surf.append(len(s))
        width = max(len(q) for q in queries)
        pad = np.zeros((len(queries), width, 3))
        for i, q in enumerate(queries):
            pad[i, : len(q)] = q
        sdf = batched_sdf(
            self.model, planes, g, torch.as_tensor(pad, dtype=torch.float32), dtype=self.sdf_dtype
        )
        sdf = sdf.numpy()
        out, row, todo = [], 0, []
        for it, ns in zip(items, n_surf, strict=True):
            nq = len(it.queries)
            nr = 0 if it.rim_rays is None else it.rim_rays.shape[0] * it.rim_rays.shape[1]
            scores = []
            for _ in range(it.hyps):
                s = sdf[row, :nq]
                err = float(np.abs(s[:ns]).mean())
                viol = float((s[ns:] < 0).mean())
                miss = 0.0
                if nr:
                    miss = float(rim_miss(sdf[row, nq : nq + nr], cfg.rim_ray_samples).mean())
                sc = math.exp(
                    -(
                        err / cfg.surface_scale_m
                        + viol / cfg.free_scale
                        + miss / cfg.rim_ray_scale_m
                    )
                )
                scores.append(HypothesisScore(err, viol, sc, rim_miss_m=miss))
                row += 1
            out.append(scores)
            it.seen_empty = [np.zeros((0, 3))] * it.hyps
            it.rank_grids = [None] * it.hyps
            if it.obs.depth is not None and it.obs.intrinsics is not None and cfg.carve:
                todo.append(len(out) - 1)
        self._rank_seen_empty(items, out, todo, planes, g)
        for scores in out:
            best = int(np.argmax([h.score for h in scores]))
            scores[best].chosen = True
        return out

    def _rank_seen_empty(
        self,
        items: list[_Item],
        scores: list[list[HypothesisScore]],
        todo: list[int],
        planes: torch.Tensor,
        g: torch.Tensor,
    ) -> None:
        """The seen-empty penalty of the hypotheses of the items ``todo`` (indices of those
        with the scene depth), in place: ``score *= exp(-seen_empty_fraction /
        seen_empty_scale)``.

        The penalty only lowers a score, so (``rank_prune``) each item's hypotheses are
        evaluated in descending order of their score without it, and one whose unpenalised
        score cannot beat the best penalised score so far is not evaluated at all (its score
        stays that upper bound, ``HypothesisScore.score_is_bound``): the same hypothesis is
        chosen as when every one is evaluated. Each round evaluates the next hypothesis of
        every item still open, in one batch (without ``rank_prune``: all in one round)."""
        cfg = self.config
        start = np.cumsum([0] + [it.hyps for it in items])
        queue = {
            i: sorted(range(items[i].hyps), key=lambda k, i=i: -scores[i][k].score) for i in todo
        }
        best = {i: (-1.0, -1) for i in todo}  # (penalised score, hypothesis) so far
        while True:
            rows = []  # (row of planes, hypothesis, item index)
            for i in todo:
                sc, q, (b, bk) = scores[i], queue[i], best[i]
                # argmax keeps the first of equal scores: an equal bound later in order loses
                if (
                    cfg.rank_prune
                    and q
                    and (sc[q[0]].score < b or (sc[q[0]].score == b and q[0] > bk))
                ):
                    for j in q:  # sorted: none of the rest can beat the best either
                        sc[j].score_is_bound = True
                    q.clear()
                take = q[:1] if cfg.rank_prune else list(q)
                del q[: len(take)]
                rows.extend((int(start[i]) + k, k, i) for k in take)
            if not rows:
                return
            fractions = self._seen_empty([(r, k, items[i]) for r, k, i in rows], planes, g)
            for (_, k, i), se in zip(rows, fractions, strict=True):
                h = scores[i][k]
                h.seen_empty_fraction = se
                if cfg.seen_empty_scale > 0:
                    h.score *= math.exp(-se / cfg.seen_empty_scale)
                if h.score > best[i][0] or (h.score == best[i][0] and k < best[i][1]):
                    best[i] = (h.score, k)

    def _seen_empty(
        self, rows: list[tuple[int, int, _Item]], planes: torch.Tensor, g: torch.Tensor
    ) -> list[float]:
        """Per (row of ``planes``, hypothesis, item) the fraction of the hypothesis' inside
        points on a ``rank_grid``^3 grid that its item's camera saw empty. Those points
        (canonical) go to ``_Item.seen_empty[k]``, the grid to ``_Item.rank_grids[k]``."""
        cfg = self.config
        sel = torch.tensor([r for r, _, _ in rows])
        grids, origin, spacing, _ = multilevel_sdf_grids(
            self.model, planes[sel], g[sel], [cfg.rank_grid], dtype=self.sdf_dtype
        )
        out = []
        for (_, k, it), grid in zip(rows, grids, strict=True):
            it.rank_grids[k] = torch.from_numpy(grid)
            pts = origin + spacing * np.argwhere(grid < 0)
            if len(pts) == 0:
                out.append(0.0)
                continue
            free = observed_free(
                transform(it.world_from_canonical, pts),
                it.obs.depth,
                it.obs.intrinsics,
                np.asarray(it.obs.camera_to_world, dtype=float),
                cfg.carve_margin_m,
                cfg.carve_guard_px,
            )
            out.append(float(free.mean()))
            it.seen_empty[k] = pts[free]
        return out

    def _refine(
        self, items: list[_Item], z: torch.Tensor, extra_free: list[np.ndarray] | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Fit the chosen latents (K, D) to their observations (see ``InferenceConfig``);
        ``extra_free``: more free-space probes per item (canonical (M, 3)).

        Returns the refined (planes, codes). Gradients flow to the latent only.
        """
        cfg, m = self.config, self.model
        d = m.diffusion
        width = max(len(it.queries) for it in items)
        q = torch.zeros(len(items), width, 3)
        on = torch.zeros(len(items), width)
        free = torch.zeros(len(items), width)
        for i, it in enumerate(items):
            q[i, : len(it.queries)] = torch.as_tensor(it.queries, dtype=torch.float32)
            on[i, : it.n_surface] = 1.0
            free[i, it.n_surface : len(it.queries)] = 1.0
        stride = max(1, math.ceil(width / cfg.refine_queries))
        q, on, free = q[:, ::stride], on[:, ::stride], free[:, ::stride]
        extra = max((len(e) for e in extra_free or []), default=0)
        if extra:
            qe = torch.zeros(len(items), extra, 3)
            fe = torch.zeros(len(items), extra)
            for i, e in enumerate(extra_free):
                qe[i, : len(e)] = torch.as_tensor(e, dtype=torch.float32)
                fe[i, : len(e)] = 1.0
            q = torch.cat([q, qe], 1)
            on = torch.cat([on, torch.zeros_like(fe)], 1)
            free = torch.cat([free, fe], 1)
        ray_on = None
        if any(it.rim_rays is not None for it in items):
            # every k-th rim ray, at most refine_rim_rays per item, after the other queries
            t = cfg.rim_ray_samples
            rays = [
                np.zeros((0, t, 3))
                if it.rim_rays is None
                else it.rim_rays[:: max(1, math.ceil(len(it.rim_rays) / cfg.refine_rim_rays))]
                for it in items
            ]
            nr = max(len(r) for r in rays)
            qr = torch.zeros(len(items), nr, t, 3)
            ray_on = torch.zeros(len(items), nr)
            for i, r in enumerate(rays):
                qr[i, : len(r)] = torch.as_tensor(r, dtype=torch.float32)
                ray_on[i, : len(r)] = 1.0
            q = torch.cat([q, qr.flatten(1, 2)], 1)
        if cfg.refine_space == "planes":
            return self._refine_planes(q, on, free, ray_on, *m.vae.decode(z))
        x0 = ((z - d.latent_mean) / d.latent_std).detach()
        x = x0.clone().requires_grad_(True)
        opt = torch.optim.Adam([x], lr=self.refine_lr)
        with torch.enable_grad():
            for _ in range(cfg.refine_steps):
                planes, g = m.vae.decode(x * d.latent_std + d.latent_mean)
                sdf = m.sdf(planes, g, q)
                loss = (
                    self._fit_loss(sdf, on, free, ray_on)
                    + cfg.refine_prior * (x - x0).pow(2).mean(1)
                ).sum()
                x.grad = torch.autograd.grad(loss, [x])[0]
                opt.step()
        return m.vae.decode(x.detach() * d.latent_std + d.latent_mean)

    def _fit_loss(
        self, sdf: torch.Tensor, on: torch.Tensor, free: torch.Tensor, ray_on: torch.Tensor | None
    ) -> torch.Tensor:
        """Per item (K,): mean |SDF| at the observed points (``on``) + ``refine_free_weight`` x
        mean relu(-SDF) at the free-space probes (``free``) + with rim rays (``ray_on`` (K, R):
        the queries after the first ``on.shape[1]``, ``rim_ray_samples`` per ray)
        ``rim_ray_weight`` x their mean miss."""
        cfg = self.config
        w = on.shape[1]
        head = sdf[:, :w]
        loss = (head.abs() * on).sum(1) / on.sum(1) + cfg.refine_free_weight * (
            F.relu(-head) * free
        ).sum(1) / free.sum(1).clamp_min(1.0)
        if ray_on is not None:
            miss = rim_miss(sdf[:, w:], cfg.rim_ray_samples)
            loss = loss + cfg.rim_ray_weight * (miss * ray_on).sum(1) / ray_on.sum(1).clamp_min(1.0)
        return loss

    def _refine_planes(
        self,
        q: torch.Tensor,
        on: torch.Tensor,
        free: torch.Tensor,
        ray_on: torch.Tensor | None,
        planes0: torch.Tensor,
        g0: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``_refine`` in triplane space: the features the decoder reads move, from where the
        diffusion sample put them, only as far as the observation asks."""
        cfg, m = self.config, self.model
        planes0, g0 = planes0.detach(), g0.detach()
        # each shape's own feature scale: planes = planes0 + scale * delta, Adam on delta at
        # refine_lr moves a shape's features by about refine_lr * its scale per step, whatever
        # else is in the batch (one scale over the batch made a result depend on its batch).
        # Each shape's loss is divided by its scale, so delta's gradient is the features' and
        # Adam's eps weighs as it did on the features themselves.
        scale = planes0.abs().flatten(1).mean(1).clamp_min(1e-6)  # (K,)
        s_p, s_g = scale.view(-1, 1, 1, 1, 1), scale.view(-1, 1)
        dp = torch.zeros_like(planes0, requires_grad=True)
        dg = torch.zeros_like(g0, requires_grad=True)
        opt = torch.optim.Adam([dp, dg], lr=self.refine_lr)
        with torch.enable_grad():
            for _ in range(cfg.refine_steps):
                sdf = m.sdf(planes0 + s_p * dp, g0 + s_g * dg, q)
                loss = (
                    self._fit_loss(sdf, on, free, ray_on)
                    + cfg.refine_prior * dp.pow(2).flatten(1).mean(1)
                ) / scale
                loss = loss.sum()
                dp.grad, dg.grad = torch.autograd.grad(loss, [dp, dg])
                opt.step()
        return (planes0 + s_p * dp).detach(), (g0 + s_g * dg).detach()

    def _carve(
        self,
        it: _Item,
        grid: np.ndarray,
        origin: np.ndarray,
        spacing: float,
        world_from_grid: np.ndarray,
    ) -> tuple[np.ndarray, dict]:
        """Carve an (n, n, n) SDF grid (grid point [0, 0, 0] at ``origin`` in the frame that
        ``world_from_grid`` maps to the world): inside points below the table, or where the
        camera saw empty space, are set one cell outside.
        Returns (grid, {"carved_table": count, "carved_free": count})."""
        cfg = self.config
        info = {"carved_table": 0, "carved_free": 0}
        if not cfg.carve:
            return grid, info
        idx = np.argwhere(grid < 0)
        if len(idx) == 0:
            return grid, info
        pts = transform(world_from_grid, origin + spacing * idx)
        obs = it.obs
        n = np.asarray(obs.table.normal, dtype=float)
        out = pts @ (n / np.linalg.norm(n)) < float(obs.table.offset)
        info["carved_table"] = int(out.sum())
        if obs.depth is not None and obs.intrinsics is not None:
            free = observed_free(
                pts,
                obs.depth,
                obs.intrinsics,
                np.asarray(obs.camera_to_world, dtype=float),
                cfg.carve_margin_m,
                cfg.carve_guard_px,
            )
            info["carved_free"] = int((free & ~out).sum())
            out |= free
        if out.any():
            grid = grid.copy()
            grid[tuple(idx[out].T)] = spacing
        return grid, info

    def _thin(self, grids: list[np.ndarray], spacing: float, levels: list[int]) -> list[int]:
        """Items whose grid has no inside point deeper than ``thin_ratio`` cells (and one more
        level fits under ``thin_max_resolution``): they are meshed one level finer."""
        cfg = self.config
        if (levels[-1] - 1) * 2 + 1 > cfg.thin_max_resolution:
            return []
        return [i for i, gr in enumerate(grids) if 0 < -float(gr.min()) < cfg.thin_ratio * spacing]

    def _surface(
        self,
        grid: np.ndarray,
        origin: np.ndarray,
        spacing: float,
        world_from_grid: np.ndarray,
        observed: np.ndarray,
    ) -> trimesh.Trimesh | None:
        """Marching cubes of a grid, to the world, large or ``observed`` (world) pieces only,
        outward (None: empty)."""
        cfg = self.config
        verts, faces = extract_surface(grid, origin, spacing)
        if len(faces) == 0:
            return None
        mesh = trimesh.Trimesh(transform(world_from_grid, verts), faces, process=True)
        mesh = keep_large_pieces(
            mesh,
            cfg.keep_component_fraction,
            observed if cfg.keep_support_points > 0 else None,
            cfg.keep_support_m,
            cfg.keep_support_points,
        )
        if mesh.volume < 0:
            mesh.invert()
        return mesh

    def _fit_cuboid(self, it: _Item, points: np.ndarray, inside: np.ndarray) -> CuboidFit:
        """The cuboid prior (``cuboid.fit_cuboid``) for an item, given its (N, 3) observed and
        (M, 3) completion's inside points, world; with the scene depth, unseen sides stop at
        seen-empty space."""
        obs, cfg = it.obs, self.config
        camera_to_world = np.asarray(obs.camera_to_world, dtype=float)
        is_free = None
        if obs.depth is not None and obs.intrinsics is not None:

            def is_free(p: np.ndarray) -> np.ndarray:
                return observed_free(
                    p, obs.depth, obs.intrinsics, camera_to_world, cfg.carve_margin_m
                )

        return fit_cuboid(
            points,
            inside,
            camera_to_world[:3, 3],
            world_from_table(obs.table),
            cfg.cuboid,
            it.rng,
            is_free,
        )

    def _mesh(self, it: _Item, grid: np.ndarray, origin: np.ndarray, spacing: float, timings: dict):
        """Carving, marching cubes, world frame, ICP alignment (then carving again where the
        correction moved the shape), surface samples -> result (or an error)."""
        cfg = self.config
        t1 = time.perf_counter()
        w = it.world_from_canonical
        obs_w = np.asarray(it.obs.points, dtype=float)
        carved_grid, carved = self._carve(it, grid, origin, spacing, w)
        mesh = self._surface(carved_grid, origin, spacing, w, obs_w)
        if mesh is None:
            return "no surface: the SDF does not change sign in the cube (or all of it carved)"
        t2 = time.perf_counter()
        cam_w = np.asarray(it.obs.camera_to_world, dtype=float)[:3, 3]
        meta: dict = {}
        final_grid, world_from_grid = carved_grid, w  # what the mesh was made of
        if cfg.icp:
            pts, nrm = sample_surface(mesh, cfg.surface_samples, it.rng)
            corr, meta = icp_correction(
                subsample(obs_w, min(len(obs_w), 2048), it.rng), pts, nrm, cam_w, cfg
            )
            if meta["icp_applied"]:
                # the observed free space stays where it is: carve the moved shape afresh
                moved_grid, moved = self._carve(it, grid, origin, spacing, corr @ w)
                again = self._surface(moved_grid, origin, spacing, corr @ w, obs_w)
                if again is not None:
                    mesh, carved, final_grid = again, moved, moved_grid
                else:
                    mesh.apply_transform(corr)
                world_from_grid = corr @ w
            meta["icp_correction"] = corr.tolist()
        meta.update(carved)
        t3 = time.perf_counter()
        smooth = cfg.smooth_normals
        if self.category in cfg.cuboid_categories:
            inside = transform(world_from_grid, origin + spacing * np.argwhere(final_grid < 0))
            fit = self._fit_cuboid(it, obs_w, inside)
            meta["cuboid"] = fit.summary()
            if fit.accepted:
                mesh, smooth = fit.cuboid.mesh(), False  # a box's faces carry its normals
        t4 = time.perf_counter()
        pts, nrm = sample_surface(mesh, cfg.surface_samples, it.rng, smooth=smooth)
        timings.update(
            marching_cubes=t2 - t1,
            align=t3 - t2,
            cuboid=t4 - t3,
            surface=time.perf_counter() - t4,
        )
        return CompletionResult(
            vertices=np.asarray(mesh.vertices, dtype=np.float32),
            faces=np.asarray(mesh.faces, dtype=np.int32),
            surface_points=pts.astype(np.float32),
            surface_normals=nrm.astype(np.float32),
            hypotheses=[],
            object_to_world=w,
            timings=timings,
            metadata=meta,
        )

    # ---------------------------------------------------------------- entry point

    @torch.no_grad()
    def complete(
        self, observations: list[Observation], resolution: int = 0
    ) -> list[CompletionResult]:
        """Complete a batch of observations of this category (one result per item, in order).

        All hypotheses of all items are sampled, decoded and scored in one batch; each chosen
        hypothesis is then meshed on its own. ``resolution``: final marching-cubes grid points
        per axis (0 = ``config.resolution``; 65 = 33^3 refined 2x near the surface).
        Raises ``ValueError`` on an unusable item (callers validate first).
        """
        if not observations:
            return []
        t0 = time.perf_counter()
        items = [self._prepare(o) for o in observations]
        t1 = time.perf_counter()
        with torch.inference_mode():
            planes, g, z = self._hypotheses(items)
        t2 = time.perf_counter()
        scores = self._score(items, planes, g)
        t3 = time.perf_counter()
        n = len(items)
        shared = {
            "canonicalise": (t1 - t0) / n,
            "hypotheses": (t2 - t1) / n,
            "rank": (t3 - t2) / n,
        }
        chosen, starts, row = [], [], 0
        for it, sc in zip(items, scores, strict=True):
            chosen.append(row + next(i for i, h in enumerate(sc) if h.chosen))
            starts.append(row)
            row += it.hyps
        sel = torch.tensor(chosen)
        all_planes, all_g = planes, g
        planes, g = planes[sel], g[sel]
        refined = z is not None and self.config.refine_steps > 0
        if refined:
            extra = []
            for it, sc in zip(items, scores, strict=True):
                pts = it.seen_empty[next(k for k, h in enumerate(sc) if h.chosen)]
                if len(pts) > self.config.refine_scene_free:
                    pts = pts[it.rng.choice(len(pts), self.config.refine_scene_free, replace=False)]
                extra.append(pts)
            planes, g = self._refine(items, z[sel], extra)
        t_ref = time.perf_counter()
        shared["refine"] = (t_ref - t3) / n
        levels = grid_levels(resolution or self.config.resolution)
        # the chosen hypotheses' ranking grids (if all items have one) are the first level
        first = [
            it.rank_grids[c - s] if it.rank_grids else None
            for it, c, s in zip(items, chosen, starts, strict=True)
        ]
        reuse = self.config.reuse_rank_grid and levels[0] == self.config.rank_grid
        first = torch.stack(first) if reuse and all(f is not None for f in first) else None
        grids, origin, spacing, counts = multilevel_sdf_grids(
            self.model, planes, g, levels, first=first, dtype=self.sdf_dtype, cap=self.band_cap
        )
        grids = list(grids)
        spacings = [spacing] * n
        item_levels = [levels] * n
        thin_queries = [0] * n
        thin = self._thin(grids, spacing, levels) if not resolution else []
        if thin:
            # one level finer for the thin-walled shapes, together
            finer = [levels[-1], (levels[-1] - 1) * 2 + 1]
            sel_thin = torch.tensor(thin)
            fine, _, fine_spacing, more = multilevel_sdf_grids(
                self.model,
                planes[sel_thin],
                g[sel_thin],
                finer,
                first=torch.from_numpy(np.stack([grids[i] for i in thin])),
                dtype=self.sdf_dtype,
                cap=self.band_cap,
            )
            for j, i in enumerate(thin):
                grids[i], spacings[i] = fine[j], fine_spacing
                item_levels[i], thin_queries[i] = [*levels, finer[-1]], more[1] // len(thin)
        t4 = time.perf_counter()
        shared["grid"] = (t4 - t_ref) / n
        results = []
        for i, (it, sc) in enumerate(zip(items, scores, strict=True)):
            timings = dict(shared)
            t5 = time.perf_counter()
            out = self._mesh(it, grids[i], origin, spacings[i], timings)
            # no surface from the chosen hypothesis: the next best one that has a surface
            for k in np.argsort([-h.score for h in sc]):
                if not isinstance(out, str) or sc[k].chosen:
                    continue
                j = starts[i] + int(k)
                grid_k, _, _, _ = multilevel_sdf_grids(
                    self.model,
                    all_planes[j : j + 1],
                    all_g[j : j + 1],
                    levels,
                    dtype=self.sdf_dtype,
                    cap=self.band_cap,
                )
                out = self._mesh(it, grid_k[0], origin, spacing, timings)
                item_levels[i], thin_queries[i] = levels, 0
                if not isinstance(out, str):
                    for h in sc:
                        h.chosen = False
                    sc[k].chosen = True
            if isinstance(out, str):
                out = CompletionResult(
                    np.zeros((0, 3), np.float32),
                    np.zeros((0, 3), np.int32),
                    np.zeros((0, 3), np.float32),
                    np.zeros((0, 3), np.float32),
                    [],
                    it.world_from_canonical,
                    timings,
                    error=out,
                )
            out.hypotheses = sc
            out.metadata.update(
                mode=self.mode,
                hypotheses=it.hyps,
                grid_levels=item_levels[i],
                grid_queries=counts,
                thin_level_queries=thin_queries[i],
                refine_steps=self.config.refine_steps if refined else 0,
            )
            if self.fallback_reason:
                out.metadata["fallback_reason"] = self.fallback_reason
            out.timings["mesh_total"] = time.perf_counter() - t5
            out.timings["total"] = sum(shared.values()) + out.timings["mesh_total"]
            results.append(out)
        log.debug("completed %d %s items in %.3fs", n, self.category, time.perf_counter() - t0)
        return results
