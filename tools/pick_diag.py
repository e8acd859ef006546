"""Why a bench-pick trial failed: each attempted grasp against the ground-truth object.

    python tools/pick_diag.py can:1304000 box:1303001      # <category>:<bench pick seed>

Builds the trial's scene as ``benchmarks.pick`` does (its seed -> layout and clutter, the same
redraws), reads the target's true mesh before anything moves, sends ``Pick`` (completion on) to
an embedded stack, and prints per attempted grasp: the planned width; the true width along the
closing axis at the TCP and 1-2 cm either way along the approach, with the true surface's centre
offset from the TCP along the closing axis (Open3D rays; compare with the clearance per side,
(opening - width) / 2, opening = min(width + 20 mm, 78 mm)); the top of the true, completed and
observed object at the TCP; the distance from the TCP to each object (a grasp on a neighbour);
the completion's Chamfer halves; and how many of the observed (masked) points lie on the
target's true surface. No files are written.
"""

from __future__ import annotations

import argparse
import logging

import numpy as np
import open3d as o3d
import trimesh
from scipy.spatial import cKDTree

from benchmarks.pick import BASE_SEED, reset_scene, settings_for
from orchestrator.clients import make_channel
from orchestrator.stack import start_stack
from scgrasp import convert
from scgrasp.api.v1 import executor_pb2 as epb
from scgrasp.api.v1 import executor_pb2_grpc, orchestrator_pb2_grpc
from scgrasp.api.v1 import orchestrator_pb2 as opb


def _scene(mesh: trimesh.Trimesh) -> o3d.t.geometry.RaycastingScene:
    sc = o3d.t.geometry.RaycastingScene()
    sc.add_triangles(
        o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)),
    )
    return sc


def widths_along_x(sc, pose: np.ndarray, reach: float = 0.06) -> list[tuple[float, float]]:
    """(true width mm, centre offset from the TCP along +x mm) at the TCP shifted -2, -1, 0,
    +1 cm along the approach (NaN: the rays miss the object there)."""
    p, x, z = pose[:3, 3], pose[:3, 0], pose[:3, 2]
    out = []
    for dz in (-0.02, -0.01, 0.0, 0.01):
        c = p + z * dz
        rays = np.array([[*(c + x * reach), *(-x)], [*(c - x * reach), *x]], np.float32)
        t = sc.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        if np.isfinite(t).all():
            out.append(
                (round(float(2 * reach - t[0] - t[1]) * 1e3, 1), round(float(t[1] - t[0]) * 5e2, 1))
            )
        else:
            out.append((float("nan"), float("nan")))
    return out


def top_z(sc, xy: np.ndarray) -> float | None:
    """Height (mm) of the object's top above the table at world xy (None: nothing there)."""
    t = sc.cast_rays(o3d.core.Tensor(np.array([[xy[0], xy[1], 0.5, 0, 0, -1]], np.float32)))
    th = float(t["t_hit"].numpy()[0])
    return round((0.5 - th) * 1e3) if np.isfinite(th) else None


def diagnose(ex, orch, category: str, seed: int) -> None:
    k = (seed - BASE_SEED) % 1000  # the trial's place in its category (any seed base)
    layout, clutter = settings_for(category, k)
    scene, target, _, why = reset_scene(ex, category, seed, layout, clutter)
    if scene is None or target is None:
        print(f"== {category} {seed}: no scene ({why})")
        return
    gt = ex.GetGroundTruth(epb.GroundTruthRequest(with_meshes=True), timeout=60)
    meshes = {}
    for m in gt.meshes:
        t = convert.from_mesh(m.mesh, "mesh")
        meshes[m.id] = trimesh.Trimesh(t.vertices, t.faces, process=False)
    truth = meshes[target.id]
    prompt = f"{target.color_name} {target.label}"
    r = orch.Pick(
        opb.PickRequest(
            prompt=prompt,
            category=category,
            options=opb.PlanOptions(completion=opb.COMPLETION_ON, seed=seed),
        ),
        timeout=300,
    )
    print(
        f"== {category} {seed} {layout}/{clutter} {prompt!r} ({target.id}): true extents mm "
        f"{np.round(truth.extents * 1e3).tolist()}, success {r.success}"
    )
    completed = None
    if r.plan.completed.HasField("vertices") and not convert.is_empty(r.plan.completed.vertices):
        cm = convert.from_mesh(r.plan.completed, "completed")
        completed = trimesh.Trimesh(cm.vertices, cm.faces, process=False)
        a = trimesh.sample.sample_surface(completed, 8000, seed=0)[0]
        b = trimesh.sample.sample_surface(truth, 8000, seed=0)[0]
        print(
            f"   completion -> truth {cKDTree(b).query(a)[0].mean() * 1e3:.1f} mm, truth -> "
            f"completion {cKDTree(a).query(b)[0].mean() * 1e3:.1f} mm; completed extents mm "
            f"{np.round(completed.extents * 1e3).tolist()}"
        )
    observed = convert.from_cloud(r.plan.partial, "partial").points
    sc_true = _scene(truth)
    sc_done = _scene(completed) if completed is not None else None
    if len(observed):
        d = sc_true.compute_distance(o3d.core.Tensor(observed.astype(np.float32))).numpy()
        print(
            f"   observed points {len(observed)}: {np.mean(d < 0.005):.0%} within 5 mm of the "
            f"target's true surface (a mask that holds another object shows here)"
        )
    com = truth.center_mass
    for name, grasps, attempts in (
        ("top", r.plan.grasps, r.attempts),
        ("more", r.more_grasps, r.more_attempts),
        ("fallback", r.fallback_grasps, r.fallback_attempts),
    ):
        for a in attempts:
            if a.outcome == epb.OUTCOME_SKIPPED:
                continue
            g = convert.from_grasp(grasps[a.index], "grasp")
            pose = g.pose
            near = observed[np.linalg.norm(observed[:, :2] - pose[:2, 3], axis=1) < 0.01]
            dist = sorted(
                (
                    round(
                        float(
                            np.linalg.norm(
                                m.nearest.on_surface(pose[None, :3, 3])[0][0] - pose[:3, 3]
                            )
                        )
                        * 1e3
                    ),
                    i,
                )
                for i, m in meshes.items()
            )
            lever = abs(np.cross(com - pose[:3, 3], [0, 0, -1]) @ pose[:3, 0])
            print(
                f"   {name}[{a.index}] score {g.score:.2f} width {g.width * 1e3:.1f} mm, TCP "
                f"{pose[2, 3] * 1e3:.0f} mm above the table, approach.down {-pose[2, 2]:.2f}, "
                f"lever {lever * 1e3:.0f} mm -> {epb.AttemptOutcome.Name(a.outcome)}: {a.detail}"
            )
            w = widths_along_x(sc_true, pose)
            print(f"      true (width, centre offset) mm at dz -2/-1/0/+1 cm: {w}")
            print(
                f"      top mm at the TCP: true {top_z(sc_true, pose[:2, 3])}, completed "
                f"{top_z(sc_done, pose[:2, 3]) if sc_done else None}, observed "
                f"{round(float(near[:, 2].max()) * 1e3) if len(near) else None}; TCP to objects mm "
                f"{dist[:3]}, held {a.held_object_id or '-'}"
            )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trials", nargs="+", help="<category>:<seed> of bench pick")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    stack = start_stack()
    ex = executor_pb2_grpc.ExecutorServiceStub(make_channel(stack.handles["executor"].address))
    orch = orchestrator_pb2_grpc.OrchestratorServiceStub(make_channel(stack.address))
    try:
        for t in a.trials:
            cat, seed = t.split(":")
            diagnose(ex, orch, cat, int(seed))
    finally:
        stack.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
