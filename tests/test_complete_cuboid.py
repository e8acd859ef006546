"""The cuboid prior of box-like categories (``services.complete.cuboid``) on real Open3D views."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
import trimesh

from services.complete.cuboid import Cuboid, CuboidConfig, fit_cuboid

EYE = np.array([0.75, 0.15, 0.45])


def _yawed(mesh: trimesh.Trimesh, yaw_deg: float, xy=(0.1, -0.05)) -> trimesh.Trimesh:
    """``mesh`` turned about z, moved to ``xy`` and put on the table (lowest point z = 0)."""
    m = mesh.copy()
    m.apply_transform(trimesh.transformations.rotation_matrix(np.radians(yaw_deg), [0, 0, 1]))
    m.apply_translation([xy[0], xy[1], -m.bounds[0, 2]])
    return m


def _view(mesh: trimesh.Trimesh, eye=EYE, noise_m=0.001, seed=0) -> np.ndarray:
    """(N, 3) points of ``mesh`` that a pinhole camera at ``eye`` sees (Open3D raycasting),
    with Gaussian depth noise along the rays."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)),
    )
    rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
        fov_deg=25.0,
        center=mesh.centroid.tolist(),
        eye=eye.tolist(),
        up=[0.0, 0.0, 1.0],
        width_px=200,
        height_px=160,
    )
    t = scene.cast_rays(rays)["t_hit"].numpy()
    r = rays.numpy()[np.isfinite(t)]
    t = t[np.isfinite(t)] + np.random.default_rng(seed).normal(0.0, noise_m, len(r))
    d = r[:, 3:] / np.linalg.norm(r[:, 3:], axis=1, keepdims=True)
    return r[:, :3] + d * (t * np.linalg.norm(r[:, 3:], axis=1))[:, None]


def _inside(mesh: trimesh.Trimesh, spacing=0.004) -> np.ndarray:
    """Grid points inside ``mesh`` (as a completion's negative SDF grid points)."""
    lo, hi = mesh.bounds
    g = np.stack(
        np.meshgrid(*(np.arange(a, b, spacing) for a, b in zip(lo, hi, strict=True))), -1
    ).reshape(-1, 3)
    return g[mesh.contains(g)]


def _yaw_error_deg(cuboid: Cuboid, yaw_deg: float) -> float:
    got = np.degrees(np.arctan2(cuboid.axes[1, 0], cuboid.axes[0, 0]))
    return abs((got - yaw_deg + 45.0) % 90.0 - 45.0)


def test_box_recovered_from_its_visible_faces_despite_a_wrong_completion():
    truth = _yawed(trimesh.creation.box(extents=[0.06, 0.09, 0.05]), -20.0)
    observed = _view(truth)
    # the model's guess: right place, but unturned and 2 cm too long and too wide
    guess = _yawed(trimesh.creation.box(extents=[0.08, 0.11, 0.05]), 0.0)
    fit = fit_cuboid(observed, _inside(guess), EYE, np.eye(4))
    assert fit.accepted, fit.reason
    assert fit.yaw_source == "side_normals"
    assert _yaw_error_deg(fit.cuboid, -20.0) < 2.0
    assert set(fit.seen_faces) == {"+u", "+v", "+z"} or set(fit.seen_faces) == {"+u", "-v", "+z"}
    assert fit.median_m < 0.0015
    # every seen face is where the observation put it
    truth_pts = trimesh.sample.sample_surface(truth, 4000, seed=1)[0]
    d_truth = np.abs(fit.cuboid.sdf(truth_pts))
    assert np.median(d_truth) < 0.004
    assert fit.cuboid.center[2] == pytest.approx(fit.cuboid.half[2], abs=1e-9)  # on the table
    m = fit.cuboid.mesh()
    assert m.is_watertight and m.volume > 0
    assert np.allclose(np.abs(fit.cuboid.sdf(m.vertices)), 0.0, atol=1e-9)


def test_unseen_side_stops_where_the_camera_saw_empty_space():
    truth = _yawed(trimesh.creation.box(extents=[0.06, 0.09, 0.05]), 10.0)
    observed = _view(truth)
    far = trimesh.creation.box(extents=[0.06, 0.09, 0.05])
    far.apply_translation([-0.04, 0.0, 0.0])  # a completion 4 cm too deep, away from the camera
    guess = trimesh.util.concatenate([trimesh.creation.box(extents=[0.06, 0.09, 0.05]), far])
    guess = _yawed(trimesh.convex.convex_hull(guess), 10.0)

    def is_free(points: np.ndarray) -> np.ndarray:  # the truth: empty wherever it is not
        return (~truth.contains(points)) & (points[:, 2] > 0.04)  # seen only near the top

    without = fit_cuboid(observed, _inside(guess), EYE, np.eye(4))
    with_free = fit_cuboid(observed, _inside(guess), EYE, np.eye(4), is_free=is_free)
    depth = [
        2.0 * f.cuboid.half[int(np.argmax(np.abs(f.cuboid.axes[0, :2])))]
        for f in (without, with_free)
    ]
    assert depth[0] > 0.075  # the completion's extra depth
    assert depth[1] == pytest.approx(0.06, abs=0.005)


@pytest.mark.parametrize(
    "shape",
    [
        trimesh.creation.cylinder(radius=0.035, height=0.11, sections=48),
        trimesh.creation.icosphere(subdivisions=3, radius=0.04),
    ],
    ids=["standing can", "ball"],
)
def test_not_a_box_is_rejected(shape):
    obj = _yawed(shape, 0.0)
    fit = fit_cuboid(_view(obj), _inside(obj), EYE, np.eye(4))
    assert not fit.accepted
    assert "aligned normals" in fit.reason or "distance" in fit.reason


def test_tilted_box_is_rejected():
    box = trimesh.creation.box(extents=[0.06, 0.09, 0.05])
    box.apply_transform(trimesh.transformations.rotation_matrix(np.radians(35), [1, 0, 0]))
    obj = _yawed(box, 20.0)
    fit = fit_cuboid(_view(obj), _inside(obj), EYE, np.eye(4))
    assert not fit.accepted


def test_table_frame_is_respected():
    """On a table tilted and raised, the same box fits as on the level table (up = its normal)."""
    truth = _yawed(trimesh.creation.box(extents=[0.06, 0.09, 0.05]), 25.0)
    w_t = trimesh.transformations.rotation_matrix(np.radians(12), [0, 1, 0])
    w_t[:3, 3] = [0.0, 0.0, 0.3]
    observed = _view(truth.copy().apply_transform(w_t), eye=w_t[:3, :3] @ EYE + w_t[:3, 3])
    inside = _inside(truth) @ w_t[:3, :3].T + w_t[:3, 3]
    fit = fit_cuboid(observed, inside, w_t[:3, :3] @ EYE + w_t[:3, 3], w_t)
    assert fit.accepted, fit.reason
    assert np.allclose(fit.cuboid.axes[:, 2], w_t[:3, 2], atol=1e-9)
    assert np.allclose(np.sort(2 * fit.cuboid.half), [0.05, 0.06, 0.09], atol=0.004)


def test_too_few_points_gives_no_fit():
    fit = fit_cuboid(np.zeros((5, 3)), np.zeros((3, 3)), EYE, np.eye(4), CuboidConfig())
    assert fit.cuboid is None and not fit.accepted and fit.reason


def test_a_face_seen_at_grazing_incidence_does_not_collapse_the_box():
    """A dense view of a side face at ~80 degrees incidence: its noisy normals point every way,
    some along the opposite (unseen) face; that face must not be placed on them."""
    truth = _yawed(trimesh.creation.box(extents=[0.06, 0.09, 0.05]), 25.0)
    observed = np.concatenate([_view(truth, seed=s) for s in range(3)])
    fit = fit_cuboid(
        observed, _inside(truth), EYE, np.eye(4), CuboidConfig(max_points=len(observed))
    )
    assert fit.accepted, fit.reason
    assert not {"+v", "-v"} <= set(fit.seen_faces)
    assert np.allclose(np.sort(2 * fit.cuboid.half), [0.05, 0.06, 0.09], atol=0.004)


@pytest.fixture(scope="module")
def box_completers():
    """(with the prior, without it) over the committed box checkpoint."""
    import dataclasses

    from services.complete.inference import Completer
    from services.complete.registry import ModelRegistry

    comp = ModelRegistry().get("box")
    plain = dataclasses.replace(comp.config, cuboid_categories=())
    return comp, Completer(comp.model, comp.metadata, plain)


@pytest.mark.parametrize("seed", [1_000_001, 1_000_002, 1_000_003])
def test_box_checkpoint_with_the_prior_beats_the_model_alone(box_completers, seed):
    """Held-out views of the data pipeline (resting or upright boxes): the prior is taken and
    the box is closer to the truth than the model's own mesh (measured: 1.74 -> 1.11,
    1.74 -> 1.27, 1.97 -> 1.63 mm)."""
    from services.complete import data
    from services.complete.inference import Observation

    pts, cam, gt = data.held_out_view("box", 0, seed)
    truth = data.sample_surface(gt, 16384, np.random.default_rng(0))[0]
    cd = {}
    for name, completer in zip(("prior", "model"), box_completers, strict=True):
        r = completer.complete([Observation(pts, cam, seed=0)])[0]
        pred = data.sample_surface(
            trimesh.Trimesh(r.vertices, r.faces), 16384, np.random.default_rng(1)
        )[0]
        cd[name] = _chamfer_mm(pred, truth)
        if name == "prior":
            assert r.metadata["cuboid"]["accepted"], r.metadata["cuboid"]
            assert len(r.faces) == 12
            # the surface samples carry the faces' normals: axis-aligned with the box
            axes = trimesh.Trimesh(r.vertices, r.faces).face_normals
            assert np.abs(r.surface_normals @ axes.T).max(axis=1).min() > 0.9999
        else:
            assert "cuboid" not in r.metadata
    assert cd["prior"] < cd["model"], cd


def test_tilted_box_keeps_the_model_mesh(box_completers):
    """The held-out view of seed 1,000,000 is a box in a random rotation: not accepted."""
    from services.complete import data
    from services.complete.inference import Observation

    pts, cam, _ = data.held_out_view("box", 0, 1_000_000)
    r = box_completers[0].complete([Observation(pts, cam, seed=0)])[0]
    assert not r.metadata["cuboid"]["accepted"]
    assert r.metadata["cuboid"]["reason"]
    assert len(r.faces) > 12


def _chamfer_mm(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    return float(500.0 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean()))


def test_service_config_names_the_cuboid_categories():
    from services.complete.server import parse_config

    assert parse_config([]).cuboid_categories == ["box"]
    assert parse_config(["--cuboid-categories", ""]).cuboid_categories == []
    got = parse_config(["--cuboid-categories", "box, cereal_box"]).cuboid_categories
    assert got == ["box", "cereal_box"]
