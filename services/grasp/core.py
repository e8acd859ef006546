"""The grasp generator core: object points in, scored 6-DoF grasps out (no gRPC here).

World frame throughout (metres, z up). Grasps follow ``scgrasp.grippers``: pose = TCP frame,
+Z approach, +X closing; ``width`` = distance between the first contacts of the pads (never
above the gripper's ``max_width``); ``score`` = predicted probability that the executor lifts
and holds the object with it, in [0, 1].

Pipeline of ``GraspGenerator.generate``:
1. the object's points and normals (``sampler.prepare_object``);
2. antipodal proposals (``sampler.propose``); those whose gripper, at the guessed widths, would
   dip into the table move back along their approach until it clears (``lift_off_table``; a
   low object gets its deepest feasible grasp; depths lifted to one pose are kept once), the
   rest that still do are dropped; then at most ``max_candidates``, paired ones first;
3. the pads closed on the object's points (``sampler.close_pads``): recentred TCP, width;
4. hard filters: width, the table (swept boxes' corners), the object itself (its points inside
   the swept, inflated gripper boxes), the friction cone at the contacts; with a completed
   shape, the object's observed points (``GraspRequest.observed``: 3 or more inside the swept
   boxes at the commanded opening, uninflated: a finger would come down on what the camera saw);
5. features and the scorer (``scorer``);
6. in score order: pose NMS, then the rest of the scene (other objects' points inside the
   gripper boxes; the boxes inside the obstacles extruded down to the table), until
   ``max_grasps`` are kept, best first. Grasps with a gravity lever arm above ``max_lever`` come
   only when no nearer grasp survives (a long object held far from its centre swings out).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from scgrasp.errors import InvalidArgument, NotFound
from scgrasp.grippers import GRIPPERS, GripperSpec
from scgrasp.types import Grasp, Plane, PointCloud, TriMesh
from services.grasp.collision import (
    CollisionParams,
    HeightMap,
    frame_coords,
    hits_gripper,
    hits_heightmap,
    lift_off_table,
    table_ok,
)
from services.grasp.sampler import (
    Closed,
    Proposals,
    SamplerParams,
    close_pads,
    prepare_object,
    propose,
)
from services.grasp.scorer import FEATURES, HeuristicScorer, LogisticScorer, grasp_features

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GeneratorParams:
    """Generator settings (metres, degrees where named).

    Attributes:
        sampler: candidate sampling and pad closing.
        collision: gripper collision margins.
        min_object_points: fewer object points are an invalid request.
        default_max_grasps: used when a request asks for 0.
        max_grasps_limit: most grasps one request may ask for.
        max_lever: grasps whose gravity lever arm exceeds this are dropped (kept only when no
            grasp is nearer), m.
        nms_distance / nms_angle_deg: two grasps closer than both are duplicates.
        scene_radius: scene points farther than this from the object's centroid are ignored.
        scene_voxel: scene voxel size, m.
        scene_object_gap: scene points this close to the object's points are the object.
        table_band: scene points this close to the table plane are the table.
        scene_batch: candidates per scene-collision batch.
        max_scene_checks: at most this many candidates are checked against the scene (latency).
        extrude_obstacles: with a table, the scene's points are also extruded down to it (a
            height map): a single view misses the far and under sides of the other objects.
        heightmap_cell: the height map's cell size, m.
        observed_min_points: a grasp whose fingers or palm hold this many of the request's
            ``observed`` points is dropped; at most ``observed_max_points`` of them are checked.
        table_lift_max / table_lift_margin: a proposal whose gripper would dip into the table
            moves back along its approach until it clears by the margin (at most
            ``table_lift_max``; 0: such proposals are dropped, as before), m; only approaches
            within ``table_lift_cone_deg`` of straight down are moved.
    """

    sampler: SamplerParams = field(default_factory=SamplerParams)
    collision: CollisionParams = field(default_factory=CollisionParams)
    min_object_points: int = 10
    default_max_grasps: int = 20
    max_grasps_limit: int = 200
    max_lever: float = 0.035
    nms_distance: float = 0.015
    nms_angle_deg: float = 20.0
    scene_radius: float = 0.30
    scene_voxel: float = 0.005
    scene_object_gap: float = 0.006
    table_band: float = 0.004
    scene_batch: int = 64
    max_scene_checks: int = 512
    extrude_obstacles: bool = True
    heightmap_cell: float = 0.004
    observed_min_points: int = 3
    observed_max_points: int = 4096
    table_lift_max: float = 0.02
    table_lift_margin: float = 0.002
    table_lift_cone_deg: float = 40.0


@dataclass(frozen=True)
class GraspRequest:
    """One object to grasp (world frame).

    Attributes:
        cloud: the object's points (normals optional), or None when ``mesh`` is given.
        mesh: the object as a mesh (preferred over ``cloud`` when both are given).
        scene: everything else, for collision checks (may include the table and the object).
        observed: the object's own observed points when ``cloud`` / ``mesh`` is a completed
            shape: grasps whose opened, swept fingers or palm hold ``observed_min_points`` of
            them are dropped (a completion too narrow on its hidden side puts the TCP off
            centre: a finger comes down on the rim the camera saw).
        table: the support plane.
        gripper: a name of ``scgrasp.grippers.GRIPPERS``.
        max_grasps: at most this many grasps (0: the default).
        seed: random seed (sampling is deterministic per seed).
    """

    cloud: PointCloud | None = None
    mesh: TriMesh | None = None
    scene: PointCloud | None = None
    observed: PointCloud | None = None
    table: Plane | None = None
    gripper: str = "franka"
    max_grasps: int = 0
    seed: int = 0


@dataclass(frozen=True)
class GraspResult:
    """grasps: best first; features: (K, F) scorer features of those grasps (for training and
    diagnostics); timings: seconds per stage."""

    grasps: list[Grasp]
    features: np.ndarray
    timings: dict[str, float]


class GraspGenerator:
    """Antipodal sampling + pad closing + collision filtering + a learned scorer."""

    def __init__(
        self,
        params: GeneratorParams | None = None,
        scorer: LogisticScorer | HeuristicScorer | None = None,
    ):
        self.params = params or GeneratorParams()
        self.scorer = scorer or HeuristicScorer()

    def warm_up(self) -> None:
        """Run one request so that lazy imports and allocations happen before serving."""
        rng = np.random.default_rng(0)
        pts = rng.normal(size=(512, 3))
        pts = 0.03 * pts / np.linalg.norm(pts, axis=1, keepdims=True) + [0.5, 0.0, 0.03]
        self.generate(GraspRequest(cloud=PointCloud(pts.astype(np.float32)), table=Plane()))

    # ------------------------------------------------------------------ validation

    def validate(self, req: GraspRequest, field_prefix: str = "") -> GripperSpec:
        """The request's gripper; raises InvalidArgument / NotFound naming the field."""
        pre = field_prefix
        if req.gripper not in GRIPPERS:
            raise NotFound(
                f"{pre}gripper: unknown gripper {req.gripper!r}; known: {sorted(GRIPPERS)}"
            )
        if req.cloud is None and req.mesh is None:
            raise InvalidArgument(f"{pre}object", "no object points and no object mesh")
        if req.mesh is None and len(req.cloud.points) < self.params.min_object_points:
            raise InvalidArgument(
                f"{pre}object.points",
                f"{len(req.cloud.points)} points, at least {self.params.min_object_points} needed",
            )
        if not 0 <= req.max_grasps <= self.params.max_grasps_limit:
            raise InvalidArgument(
                f"{pre}max_grasps",
                f"must be in [0, {self.params.max_grasps_limit}], got {req.max_grasps}",
            )
        return GRIPPERS[req.gripper]

    # ------------------------------------------------------------------ generation

    def generate(self, req: GraspRequest) -> GraspResult:
        """Scored grasps for one object, best first (see the module doc)."""
        gripper = self.validate(req)
        p, sp, cp = self.params, self.params.sampler, self.params.collision
        max_grasps = req.max_grasps or p.default_max_grasps
        rng = np.random.default_rng(req.seed)
        timings: dict[str, float] = {}
        t0 = t = time.perf_counter()

        def lap(name: str) -> None:
            nonlocal t
            now = time.perf_counter()
            timings[name] = now - t
            t = now

        obj = prepare_object(req.cloud, req.mesh, sp, rng)
        lap("prepare")
        props = propose(obj, gripper, sp, rng)
        # the table first (cheap, vectorised), so that the caps below sample feasible proposals
        guess_open = np.minimum(props.widths + sp.open_margin, gripper.max_width)
        # (table_lift_max 0: nothing moves, the plain table check)
        lifted, keep = lift_off_table(
            props.poses,
            guess_open,
            gripper,
            req.table,
            cp,
            p.table_lift_margin,
            p.table_lift_max,
            np.cos(np.radians(p.table_lift_cone_deg)),
        )
        props = Proposals(lifted[keep], props.widths[keep], props.paired[keep])
        if p.table_lift_max > 0:
            # the depths of one ray and approach that were lifted end at one pose: keep one
            key = np.round(props.poses[:, :3, :].reshape(len(props.poses), -1), 4)
            first = np.sort(np.unique(key, axis=0, return_index=True)[1])
            props = Proposals(props.poses[first], props.widths[first], props.paired[first])
        if len(props.poses) > sp.max_candidates:
            # paired proposals first, in random order
            key = rng.random(len(props.poses)) + (~props.paired)
            sel = np.sort(np.argsort(key)[: sp.max_candidates])
            props = Proposals(props.poses[sel], props.widths[sel], props.paired[sel])
        lap("propose")
        empty = GraspResult([], np.zeros((0, len(FEATURES))), timings)
        if len(props.poses) == 0:
            timings["total"] = time.perf_counter() - t0
            return empty
        closed = close_pads(obj, props.poses, gripper, sp)
        paired = props.paired[closed.index]
        lap("close")
        openings = np.minimum(closed.widths + sp.open_margin, gripper.max_width)
        ok = table_ok(closed.poses, openings, gripper, req.table, cp)
        strong, weak = (
            (sp.estimated_cone_deg, sp.estimated_weak_cone_deg)
            if obj.estimated
            else (sp.friction_cone_deg, sp.weak_cone_deg)
        )
        ok &= closed.align.max(axis=1) >= np.cos(np.radians(strong))
        ok &= closed.align.min(axis=1) >= np.cos(np.radians(weak))
        idx = np.flatnonzero(ok)
        coll = obj.points[: sp.n_collide]  # the working points are in random order
        hit = hits_gripper(frame_coords(closed.poses[idx], coll), openings[idx], gripper, cp)
        idx = idx[~hit]
        lap("self_collision")
        if req.observed is not None and len(req.observed.points) and len(idx):
            seen = np.asarray(req.observed.points, dtype=float)
            if len(seen) > p.observed_max_points:
                seen = seen[rng.choice(len(seen), p.observed_max_points, replace=False)]
            # real points: no inflation (the pads' inner faces are exact anyway); a few stray
            # ones (a mask's edge pixels) do not veto a grasp
            hit = hits_gripper(
                frame_coords(closed.poses[idx], seen),
                openings[idx],
                gripper,
                replace(cp, inflation=0.0),
                min_points=p.observed_min_points,
            )
            log.debug("grasp: %d candidates put a finger on the observed points", hit.sum())
            idx = idx[~hit]
            lap("observed_collision")
        if len(idx) == 0:
            timings["total"] = time.perf_counter() - t0
            return empty
        poses, widths, openings = closed.poses[idx], closed.widths[idx], openings[idx]
        feats = grasp_features(obj, _subset(closed, idx), paired[idx], gripper)
        scores = np.clip(self.scorer(feats), 0.0, 1.0)
        far = feats[:, FEATURES.index("lever")] > p.max_lever
        lap("score")
        own = obj.points if req.cloud is None else np.asarray(req.cloud.points, dtype=float)
        scene = self._scene_points(req, own, obj.centroid)
        hmap = (
            HeightMap.build(scene, req.table, p.heightmap_cell)
            if p.extrude_obstacles and req.table is not None
            else None
        )
        lap("scene_prepare")
        chosen = self._select(poses, openings, scores, far, scene, hmap, gripper, max_grasps)
        lap("scene_collision")
        grasps = [
            Grasp(poses[i].copy(), float(widths[i]), float(scores[i]), gripper.name, "world")
            for i in chosen
        ]
        timings["total"] = time.perf_counter() - t0
        log.debug(
            "grasp: %d proposals, %d closed, %d feasible, %d returned in %.1f ms",
            len(props.poses),
            len(closed.index),
            len(poses),
            len(grasps),
            timings["total"] * 1e3,
        )
        return GraspResult(grasps, feats[np.asarray(chosen, dtype=int)], timings)

    def _scene_points(
        self, req: GraspRequest, obj_points: np.ndarray, centroid: np.ndarray
    ) -> np.ndarray:
        """(S, 3) scene points that can collide: near the object, off the table, not the object
        itself, voxel-downsampled."""
        p = self.params
        if req.scene is None or len(req.scene.points) == 0:
            return np.zeros((0, 3))
        pts = np.asarray(req.scene.points, dtype=float)
        pts = pts[np.linalg.norm(pts - centroid, axis=1) < p.scene_radius]
        if req.table is not None and len(pts):
            h = pts @ np.asarray(req.table.normal) - req.table.offset
            pts = pts[h > p.table_band]
        if len(pts):
            pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
            pts = np.asarray(pcd.voxel_down_sample(p.scene_voxel).points)
        if len(pts):
            d, _ = cKDTree(obj_points).query(pts, k=1, distance_upper_bound=p.scene_object_gap)
            pts = pts[~np.isfinite(d)]
        return pts

    def _select(
        self,
        poses: np.ndarray,
        openings: np.ndarray,
        scores: np.ndarray,
        far: np.ndarray,
        scene: np.ndarray,
        hmap: HeightMap | None,
        gripper: GripperSpec,
        max_grasps: int,
    ) -> list[int]:
        """Indices of up to ``max_grasps`` grasps in score order, duplicates and scene
        collisions (points inside the boxes, boxes inside the extruded obstacles) removed.
        Grasps with a long lever arm (``far``) are considered only when no other survives."""
        p = self.params
        order = np.lexsort((-scores, far))
        cos_nms = np.cos(np.radians(p.nms_angle_deg))
        chosen: list[int] = []
        for start in range(0, min(len(order), p.max_scene_checks), p.scene_batch):
            if len(chosen) >= max_grasps:
                break
            batch = order[start : start + p.scene_batch]
            batch = [i for i in batch if not _duplicate(poses, i, chosen, p.nms_distance, cos_nms)]
            if not batch:
                continue
            batch = np.asarray(batch)
            if len(scene):
                hit = hits_gripper(
                    frame_coords(poses[batch], scene), openings[batch], gripper, p.collision
                )
                batch = batch[~hit]
                hit = hits_heightmap(poses[batch], openings[batch], gripper, p.collision, hmap)
                batch = batch[~hit]
            for i in batch:
                if len(chosen) >= max_grasps:
                    break
                if far[i] and chosen and not far[chosen[0]]:
                    return chosen  # the near grasps are exhausted: keep them only
                if not _duplicate(poses, int(i), chosen, p.nms_distance, cos_nms):
                    chosen.append(int(i))
        return chosen


def _subset(closed: Closed, idx: np.ndarray) -> Closed:
    """The Closed candidates ``idx``."""
    return Closed(
        closed.index[idx],
        closed.poses[idx],
        closed.widths[idx],
        closed.align[idx],
        closed.coverage[idx],
        closed.depth[idx],
        closed.between[idx],
        closed.band_count[idx],
    )


def _duplicate(poses: np.ndarray, i: int, chosen: list[int], dist: float, cos_ang: float) -> bool:
    """Grasp ``i`` is within ``dist`` and the NMS angle of a chosen one (a parallel jaw is
    symmetric under a half turn about Z: compare approaches and |closing axes|)."""
    if not chosen:
        return False
    c = poses[chosen]
    close = np.linalg.norm(c[:, :3, 3] - poses[i, :3, 3], axis=1) <= dist
    same = (c[:, :3, 2] @ poses[i, :3, 2] > cos_ang) & (
        np.abs(c[:, :3, 0] @ poses[i, :3, 0]) > cos_ang
    )
    return bool(np.any(close & same))
