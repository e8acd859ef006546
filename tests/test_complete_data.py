"""Shape-completion data pipeline and model plumbing: arrays, SDF signs, poses, tiny training."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh

from services.complete import data as D
from services.complete.model import (
    CompletionModel,
    LatentDiffusion,
    ModelConfig,
    TriplaneVAE,
    load_checkpoint,
    save_checkpoint,
    sdf_grid,
)
from services.complete.train import TrainConfig, Trainer

VIEWS, SDF, PARTIAL, SURF = 2, 2048, 512, 2048
# the fixture dataset's settings (a rerun with other settings rebuilds every shape)
SMALL = dict(sdf_samples=SDF, partial_points=PARTIAL, drops=12, shadow_points=512)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("complete") / "box"
    cfg = D.DataConfig(**SMALL)
    manifest = D.build_dataset("box", 2, VIEWS, out, cfg=cfg, seed=7)
    return out, manifest


def test_dataset_grows_keeping_built_shapes(dataset, tmp_path):
    """Rerun with more shapes: the built ones are kept byte for byte, only the new one is built;
    other settings do not reuse them."""
    import shutil

    src, manifest = dataset
    out = tmp_path / "box"
    shutil.copytree(src, out)
    before = {f.name: (f.read_bytes(), f.stat().st_mtime_ns) for f in out.glob("*.npz")}
    cfg = D.DataConfig(**SMALL)
    grown = D.build_dataset("box", 3, VIEWS, out, cfg=cfg, seed=7)
    assert grown["count"] == 3 and [s["file"] for s in grown["shapes"]][-1] == "00002.npz"
    assert grown["shapes"][:2] == manifest["shapes"]
    assert grown["grown_from"]["kept_shapes"] == 2 and grown["timing"]["built_shapes"] == 1
    for name, (data, mtime) in before.items():
        f = out / name
        assert f.read_bytes() == data and f.stat().st_mtime_ns == mtime
    assert len(D.load_views(out)) == 3 * VIEWS
    cube = D.Cube.for_category("box")
    assert D._reusable_manifest(out, "box", "train", None, 7, VIEWS, cfg, cube) is not None
    assert D._reusable_manifest(out, "box", "train", None, 8, VIEWS, cfg, cube) is None
    assert D._reusable_manifest(out, "box", "train", None, 7, VIEWS + 1, cfg, cube) is None
    other = D.DataConfig(**{**SMALL, "drops": 13})
    assert D._reusable_manifest(out, "box", "train", None, 7, VIEWS, other, cube) is None


def test_views_cut_by_the_cube_are_counted_and_warned(dataset, tmp_path, caplog):
    """Each view records the fraction of its surface outside the cube; a cube too small for the
    category cuts every view, and data generation says so."""
    out, manifest = dataset
    cube = D.Cube.for_category("box")
    for s in manifest["shapes"]:
        with np.load(out / s["file"]) as z:
            surf = z["surface_points"]
        outside = np.any((surf < cube.lo) | (surf > cube.hi), axis=-1).mean(-1)
        np.testing.assert_allclose(s["outside_cube_fractions"], outside, atol=1e-4)
    assert manifest["stats"]["views_cut_by_cube"] == 0.0
    cfg = D.DataConfig(**SMALL)
    with caplog.at_level("WARNING", logger=D.log.name):
        small = D.build_dataset(
            "box", 1, VIEWS, tmp_path / "small", cfg=cfg, seed=7, cube_half=0.03
        )
    assert small["stats"]["views_cut_by_cube"] == 1.0
    assert "outside the box cube" in caplog.text and "--cube-half" in caplog.text


def _canonical_mesh(z, v: int) -> trimesh.Trimesh:
    can_obj = np.linalg.inv(z["world_from_canonical"][v]) @ z["world_from_object"][v]
    verts = z["mesh_vertices"] @ can_obj[:3, :3].T + can_obj[:3, 3]
    return trimesh.Trimesh(verts, z["mesh_faces"], process=False)


def test_arrays_as_documented(dataset):
    out, manifest = dataset
    assert manifest["count"] == 2 and manifest["category"] == "box"
    assert json.loads((out / "manifest.json").read_text())["cube"]["half"] == D.CUBE_HALF["box"]
    with np.load(out / manifest["shapes"][0]["file"]) as z:
        expect = {
            "partial_points": ((VIEWS, PARTIAL, 3), np.float32),
            "partial_count": ((VIEWS,), np.int32),
            "sdf_points": ((VIEWS, SDF, 3), np.float32),
            "sdf_values": ((VIEWS, SDF), np.float32),
            "surface_points": ((VIEWS, SURF, 3), np.float32),
            "surface_normals": ((VIEWS, SURF, 3), np.float32),
            "world_from_canonical": ((VIEWS, 4, 4), np.float64),
            "world_from_object": ((VIEWS, 4, 4), np.float64),
            "world_from_camera": ((VIEWS, 4, 4), np.float64),
            "visible_fraction": ((VIEWS,), np.float32),
            "occlusion_kind": ((VIEWS,), np.int8),
            "pose_kind": ((VIEWS,), np.int8),
            "pose_cluster": ((VIEWS,), np.int16),
            "shadow_points": ((VIEWS, 512, 3), np.float32),
            "intrinsics": ((3, 3), np.float32),
            "cube": ((4,), np.float32),
        }
        for k, (shape, dtype) in expect.items():
            assert z[k].shape == shape, k
            assert z[k].dtype == dtype, k
        assert z["resting_up"].shape[1] == 3 and z["mesh_faces"].shape[1] == 3
        assert np.all((z["visible_fraction"] > 0) & (z["visible_fraction"] <= 1))
        np.testing.assert_allclose(np.linalg.norm(z["surface_normals"], axis=-1), 1, atol=1e-4)
        # canonical frame: camera on -x, y = 0; table at z = 0 (no surface below it)
        for v in range(VIEWS):
            cam = np.linalg.inv(z["world_from_canonical"][v]) @ z["world_from_camera"][v]
            assert cam[0, 3] < -0.2 and abs(cam[1, 3]) < 1e-9
            assert z["surface_points"][v][:, 2].min() > -1e-4
            assert abs(z["partial_points"][v][:, :2].mean(0)).max() < 0.02


def test_sdf_signs_and_partial_on_surface(dataset):
    out, manifest = dataset
    with np.load(out / manifest["shapes"][1]["file"]) as z:
        for v in range(VIEWS):
            mesh = _canonical_mesh(z, v)
            q, s = z["sdf_points"][v], z["sdf_values"][v]
            sel = np.flatnonzero(np.abs(s) > 0.002)[:300]
            inside = mesh.contains(q[sel])
            assert np.mean(inside == (s[sel] < 0)) > 0.99
            assert (s < 0).mean() > 0.05  # near-surface sampling puts points inside
            dist = np.abs(trimesh.proximity.signed_distance(mesh, z["partial_points"][v][:300]))
            assert np.median(dist) < 0.002 and np.quantile(dist, 0.95) < 0.008


def test_box_rests_face_down():
    box = trimesh.creation.box(extents=[0.05, 0.08, 0.12])
    poses = D.resting_poses(box, 16, np.random.default_rng(3))
    for r in poses.rotations:
        up = r[2, :]  # world up in the object frame
        assert np.max(np.abs(up)) > np.cos(np.radians(3)), up
    assert len(poses.cluster_up) <= 6


def _tiny_model_cfg() -> dict:
    return {
        "point_hidden": 32,
        "plane_res": 16,
        "plane_channels": 16,
        "unet_channels": 8,
        "global_dim": 32,
        "decoder_hidden": 64,
        "latent_dim": 64,
        "vae_channels": 16,
        "latent_tokens": 8,
        "diff_width": 32,
        "diff_depth": 1,
        "cond_dim": 32,
        "cond_tokens": 16,
    }


def _tiny_train_config(data, tmp_path, **kw) -> TrainConfig:
    """A few-step run of the tiny model on the fixture's box views into tmp_path/box.pt."""
    base = dict(
        category="box",
        data=str(data),
        out=str(tmp_path / "box.pt"),
        threads=1,
        batch=4,
        input_points=256,
        queries=512,
        warmup_steps=5,
        eval_every_s=1e9,
        chamfer_views=0,
    )
    return TrainConfig(**{**base, **kw})


def test_tiny_training_lowers_sdf_loss(dataset, tmp_path):
    out, _ = dataset
    cfg = _tiny_train_config(
        out, tmp_path, minutes=5, stage="sdf", lr=3e-3, max_steps=40, model=_tiny_model_cfg()
    )
    summary = Trainer(cfg).run()
    s = summary["sdf"]
    assert s["steps"] == 40
    assert s["val_sdf_l1_mm"] < 0.8 * s["val_sdf_l1_mm_first"], s
    assert (tmp_path / "box.loss.csv").exists() and (tmp_path / "box.loss.png").exists()
    ck = torch.load(tmp_path / "box.pt", weights_only=True)
    assert ck["metadata"]["stages_done"] == ["sdf"]


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    model = CompletionModel(ModelConfig(category="mug", cube_half=0.1)).eval()
    size = save_checkpoint(tmp_path / "m.pt", model, {"note": "test", "steps": [1, 2]})
    assert size < 20e6
    ck = torch.load(tmp_path / "m.pt", weights_only=True)
    assert ck["config"]["category"] == "mug" and ck["metadata"]["steps"] == [1, 2]
    loaded, _ = load_checkpoint(tmp_path / "m.pt")
    pts = torch.rand(1, 256, 3) * 0.05
    with torch.no_grad():
        a = model.sdf(*model.encode(pts), pts)
        b = loaded.sdf(*loaded.encode(pts), pts)
        torch.testing.assert_close(a, b)
        grid, _, spacing = sdf_grid(loaded, *loaded.encode(pts), resolution=9)
    assert grid.shape == (9, 9, 9) and spacing == pytest.approx(0.2 / 8)
    planes, _, score = loaded.complete(pts, hypotheses=3, steps=3)
    assert planes.shape[:2] == (1, 3) and torch.all(score[:, :-1] <= score[:, 1:])


def test_vae_bottleneck_is_the_same_size_at_finer_planes():
    """At 64 x 64 planes the VAE halves once more, to the same 4 x 12 cells as at 32 x 32, so its
    linear layers (most of the checkpoint) do not grow; a plane size that is not vae_grid times a
    power of 2 is refused."""
    coarse = TriplaneVAE(ModelConfig(plane_res=32))
    fine = TriplaneVAE(ModelConfig(plane_res=64))
    assert fine.to_stats.weight.shape == coarse.to_stats.weight.shape
    assert len(fine.enc) == len(coarse.enc) + 1 and len(fine.dec) == len(coarse.dec) + 1
    planes, g = torch.randn(2, 3, 32, 64, 64), torch.randn(2, 64)
    with torch.no_grad():
        mu, _ = fine.encode(planes, g)
        p2, g2 = fine.decode(mu)
    assert mu.shape == (2, 256) and p2.shape == planes.shape and g2.shape == g.shape
    with pytest.raises(ValueError, match="plane_res 48"):
        TriplaneVAE(ModelConfig(plane_res=48))


def test_v_prediction_gives_back_x0():
    """With the true v as the network's output, ``predict_x0`` is x0 at every noise level."""
    diff = LatentDiffusion(ModelConfig(latent_dim=32, latent_tokens=4, diff_prediction="v"))
    g = torch.Generator().manual_seed(0)
    x0, eps = torch.randn(5, 32, generator=g), torch.randn(5, 32, generator=g)
    t = torch.tensor([0, 10, 500, 900, 999])
    ab = diff.alpha_bar[t][:, None]
    x_t = ab.sqrt() * x0 + (1 - ab).sqrt() * eps
    diff.forward = lambda x, tt, cond, kv=None: ab.sqrt() * eps - (1 - ab).sqrt() * x0
    torch.testing.assert_close(diff.predict_x0(x_t, t, None), x0, atol=1e-4, rtol=1e-4)
    with pytest.raises(ValueError, match="diff_prediction"):
        LatentDiffusion(ModelConfig(diff_prediction="eps"))


def test_reset_diffusion_keeps_the_sdf_and_vae_stages(dataset, tmp_path):
    out, _ = dataset

    def config(**kw) -> TrainConfig:
        return _tiny_train_config(out, tmp_path, max_steps=4, **kw)

    Trainer(config(stage="all", model=_tiny_model_cfg())).run()
    before, meta = load_checkpoint(tmp_path / "box.pt")
    assert before.cfg.diff_prediction == "x0" and meta["stages_done"] == ["sdf", "vae", "diffusion"]
    with pytest.raises(ValueError, match="plane_res"):
        Trainer(config(stage="diffusion", reset_diffusion=True, model={"plane_res": 8}))
    cfg = config(stage="diffusion", reset_diffusion=True, model={"diff_prediction": "v"})
    summary = Trainer(cfg).run()
    assert summary["diffusion"]["steps"] == 4
    after, meta = load_checkpoint(tmp_path / "box.pt")
    assert after.cfg.diff_prediction == "v" and meta["diffusion_reset"] == {"diff_prediction": "v"}
    assert meta["steps"]["diffusion"] == 4
    b, a = before.state_dict(), after.state_dict()
    for k in b:
        if not k.startswith("diffusion."):
            torch.testing.assert_close(a[k], b[k], msg=k)
    assert not torch.equal(a["diffusion.out.weight"], b["diffusion.out.weight"])


@pytest.mark.parametrize(
    "flags", [{}, {"reset_vae": True}, {"reset_vae": True, "reset_diffusion": True}]
)
def test_warm_start_without_a_new_diffusion_stage_on_the_old_vae_is_refused(tmp_path, flags):
    """--warm-start only means something with --reset-diffusion and the old VAE: anything else
    is refused before any data is read, not silently ignored."""
    cfg = TrainConfig(category="box", data=str(tmp_path / "none"), out=str(tmp_path / "b.pt"))
    cfg.warm_start = True
    for k, v in flags.items():
        setattr(cfg, k, v)
    with pytest.raises(ValueError, match="--warm-start needs --reset-diffusion"):
        Trainer(cfg)


def test_reset_vae_keeps_the_sdf_stage_and_builds_the_new_vae(dataset, tmp_path):
    """--reset-vae: new VAE (here with decoder blocks) and diffusion on the checkpoint's SDF
    stage; the encoder is untouched, a non-VAE field is refused."""
    out, _ = dataset

    def config(**kw) -> TrainConfig:
        return _tiny_train_config(out, tmp_path, max_steps=4, **kw)

    Trainer(config(stage="all", model=_tiny_model_cfg())).run()
    before, _ = load_checkpoint(tmp_path / "box.pt")
    with pytest.raises(ValueError, match="plane_res"):
        Trainer(config(stage="vae", reset_vae=True, model={"plane_res": 8}))
    Trainer(config(stage="all", reset_vae=True, model={"vae_blocks": 1})).run()
    after, meta = load_checkpoint(tmp_path / "box.pt")
    assert after.cfg.vae_blocks == 1 and meta["vae_reset"] == {"vae_blocks": 1}
    assert meta["stages_done"] == ["sdf", "vae", "diffusion"] and meta["steps"]["vae"] == 4
    b, a = before.state_dict(), after.state_dict()
    for k in b:
        if k.startswith("encoder."):
            torch.testing.assert_close(a[k], b[k], msg=k)
    assert set(a) - set(b) and all(k.startswith("vae.dec.") for k in set(a) - set(b))
    assert not torch.equal(a["diffusion.out.weight"], b["diffusion.out.weight"])


def test_vae_cache_holds_the_frozen_encoders_planes(dataset, tmp_path):
    """--vae-cache 2: two encodings per training view, each the encoder's planes of one input
    subset (float16); the VAE stage trains on them, and its preparation counts in its time."""
    from services.complete.train import Stage

    out, _ = dataset
    cfg = _tiny_train_config(out, tmp_path, max_steps=4, stage="sdf", model=_tiny_model_cfg())
    trainer = Trainer(cfg)
    trainer.run()
    cfg.vae_cache, cfg.input_noise = 2, 0.0
    stage = Stage("vae", trainer.model, cfg)
    stage.prepare(trainer.train_views)
    planes, g = stage.planes
    n = len(trainer.train_views)
    assert planes.dtype == torch.float16 and planes.shape[:2] == (n, 2) and g.shape[:2] == (n, 2)
    # each cached encoding is its own view's: nearer its encoding from all the view's points
    # than the next view's
    pts = torch.from_numpy(trainer.train_views.arrays["surface_points"][:2])
    full, _ = trainer.model.encode(pts)
    assert not torch.equal(planes[0, 0], planes[0, 1])  # two different input subsets
    for j in range(2):
        own = (planes[0, j].float() - full[0]).abs().mean()
        assert own < (planes[0, j].float() - full[1]).abs().mean()
    # the loss on cached planes: finite, with a gradient for the VAE
    loss, extra = stage.loss(
        {"query": torch.zeros(2, 8, 3), "sdf": torch.zeros(2, 8)}, np.array([0, n - 1])
    )
    loss.backward()
    assert np.isfinite(extra["sdf_l1_mm"]) and trainer.model.vae.to_stats.weight.grad is not None
    cfg = _tiny_train_config(out, tmp_path, max_steps=4, stage="vae", vae_cache=1)
    summary = Trainer(cfg).run()
    assert summary["vae"]["steps"] == 4 and summary["vae"]["seconds"] > 0


def test_split_views_holds_out_the_last_shapes():
    """The trainer's (and tools/complete_gap.py's) split: the last 10 % of the shapes, rounded
    up, are val; under 3 shapes, val is the training set."""
    from services.complete.train import split_views

    idx = np.repeat(np.arange(12), 3)
    views = D.ViewSet({"visible_fraction": idx.astype(np.float32)}, idx, {})
    train, val, n_val = split_views(views, 0.1)
    assert n_val == 2 and set(val.shape_index) == {10, 11} and len(val) == 6
    assert set(train.shape_index) == set(range(10)) and len(train) == 30
    two = D.ViewSet({"visible_fraction": np.zeros(4, np.float32)}, np.array([0, 0, 1, 1]), {})
    train, val, n_val = split_views(two, 0.1)
    assert n_val == 0 and len(train) == len(val) == 4


def test_loss_curve_minutes_add_up_over_runs_of_a_stage():
    """A stage trained further restarts ``elapsed_s`` at 0: the curve draws it after the run
    before (cumulative minutes per stage), a resumed run (elapsed goes on) is left as it is."""
    from services.complete.train import cumulative_minutes

    rows = [
        {"stage": "sdf", "elapsed_s": e}
        for e in ("0.0", "60", "120")  # first run
    ] + [{"stage": "vae", "elapsed_s": e} for e in ("0.0", "30", "90", "150")]  # resumed at 90
    rows += [{"stage": "vae", "elapsed_s": e} for e in ("0.0", "60")]  # trained further
    rows += [{"stage": "sdf", "elapsed_s": e} for e in ("0.0", "30")]  # sdf again
    got = [round(m * 60, 6) for m in cumulative_minutes(rows)]
    assert got == [0, 60, 120, 0, 30, 90, 150, 150, 210, 120, 150]


def test_smooth_surface_normals_follow_a_coarse_round_handle():
    """A 26 mm handle meshed on 5.5 mm cells (a hammer's 65^3 grid): the interpolated vertex
    normals lie closer to the true radial ones than the facets' own, at the same points."""
    from services.complete.model import extract_surface

    spacing, radius = 0.0055, 0.013
    ax = np.arange(-8, 9) * spacing
    x, y, _ = np.meshgrid(ax, ax, ax, indexing="ij")
    grid = np.sqrt(x**2 + y**2) - radius  # a cylinder along z, cut by the cube
    verts, faces = extract_surface(grid, np.full(3, ax[0]), spacing)
    mesh = trimesh.Trimesh(verts, faces)
    errs = {}
    for smooth in (False, True):
        pts, nrm = D.sample_surface(mesh, 4000, np.random.default_rng(0), smooth=smooth)
        side = np.abs(pts[:, 2]) < 0.03  # away from the cut ends
        radial = pts[side] * [1, 1, 0]
        radial /= np.linalg.norm(radial, axis=1, keepdims=True)
        assert np.allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-6)
        errs[smooth] = np.degrees(np.arccos(np.clip(np.sum(nrm[side] * radial, 1), -1, 1)))
    same_points = D.sample_surface(mesh, 50, np.random.default_rng(1))[0]
    assert np.array_equal(
        same_points, D.sample_surface(mesh, 50, np.random.default_rng(1), True)[0]
    )
    # measured: median 6.0 -> 1.7 degrees, 90th percentile 11.5 -> 5.7
    assert np.median(errs[True]) < 0.5 * np.median(errs[False])
    assert np.percentile(errs[True], 90) < 0.7 * np.percentile(errs[False], 90)


def _rod(yaw: float, rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """(n, 3) points of a 30 x 4 cm rod lying on the table at ``yaw``, centred at (0.5, 0.1)."""
    p = np.stack(
        [rng.uniform(-0.15, 0.15, n), rng.uniform(-0.02, 0.02, n), rng.uniform(0, 0.03, n)]
    )
    c, s = np.cos(yaw), np.sin(yaw)
    xy = np.array([[c, -s], [s, c]]) @ p[:2]
    return np.stack([xy[0] + 0.5, xy[1] + 0.1, p[2]], 1)


@pytest.mark.parametrize("yaw", [0.0, 0.7, 2.0, -2.6])
def test_principal_frame_lays_the_long_axis_along_x_with_the_camera_on_minus_y(yaw):
    rng = np.random.default_rng(3)
    pts, cam = _rod(yaw, rng), np.array([-0.2, -0.4, 0.8])
    w_can = D.canonical_from_observation(pts, cam, yaw="principal")
    can_w = np.linalg.inv(w_can)
    p = pts @ can_w[:3, :3].T + can_w[:3, 3]
    c = can_w[:3, :3] @ cam + can_w[:3, 3]
    assert np.ptp(p[:, 0]) > 0.25 and np.ptp(p[:, 1]) < 0.05  # the rod along x
    assert c[1] < 0  # the camera on the -y side
    np.testing.assert_allclose(p[:, :2].mean(0), 0.0, atol=1e-9)  # same origin as "camera"
    np.testing.assert_allclose(w_can[:3, 2], [0, 0, 1])  # gravity kept
    # the camera frame is the same rod turned: only the turn about z differs
    w_cam = D.canonical_from_observation(pts, cam)
    np.testing.assert_allclose(w_can[:3, 3], w_cam[:3, 3])
    with pytest.raises(ValueError, match="yaw"):
        D.canonical_from_observation(pts, cam, yaw="object")


def test_reframed_views_are_the_same_world_points_in_the_principal_frame(dataset):
    out, _ = dataset
    views = D.load_views(out)
    before = {k: v.copy() for k, v in views.arrays.items()}
    D.reframe_views(views, "principal")
    a = views.arrays
    for i in range(len(views)):
        for k in ("partial_points", "surface_points", "sdf_points"):
            w0 = before[k][i] @ before["world_from_canonical"][i][:3, :3].T
            w1 = a[k][i] @ a["world_from_canonical"][i][:3, :3].T
            np.testing.assert_allclose(w1, w0, atol=1e-5)
    np.testing.assert_array_equal(a["sdf_values"], before["sdf_values"])


def test_principal_yaw_checkpoint_trains_and_completes_in_its_frame(dataset, tmp_path):
    """A diffusion stage reset with canonical_yaw "principal" trains on turned views, and
    inference canonicalises its observations into the same frame."""
    from services.complete.inference import Completer, Observation

    out, _ = dataset
    tiny = _tiny_model_cfg()
    Trainer(_tiny_train_config(out, tmp_path, max_steps=4, stage="all", model=tiny)).run()
    cfg = _tiny_train_config(
        out,
        tmp_path,
        max_steps=4,
        stage="diffusion",
        reset_diffusion=True,
        model={"canonical_yaw": "principal"},
    )
    trainer = Trainer(cfg)
    raw = D.load_views(out)
    for views in (trainer.train_views, trainer.val_views):
        for i in range(len(views)):
            a = views.arrays
            w_can, part = a["world_from_canonical"][i], a["partial_points"][i]
            pts_w = part @ w_can[:3, :3].T + w_can[:3, 3]
            want = D.canonical_from_observation(
                pts_w, a["world_from_camera"][i][:3, 3], "principal"
            )
            # the stored partial is a subsample: its centroid is the frame's to within mm
            np.testing.assert_allclose(w_can[:3, :3], want[:3, :3], atol=1e-6)
    assert not np.allclose(
        trainer.train_views.arrays["world_from_canonical"],
        raw.arrays["world_from_canonical"][: len(trainer.train_views)],
    )
    trainer.run()
    model, meta = load_checkpoint(tmp_path / "box.pt")
    assert model.cfg.canonical_yaw == "principal"
    assert meta["diffusion_reset"] == {"canonical_yaw": "principal"}
    a = raw.arrays
    w_can = a["world_from_canonical"][0]
    pts_w = a["partial_points"][0] @ w_can[:3, :3].T + w_can[:3, 3]
    item = Completer(model, meta)._prepare(Observation(pts_w, a["world_from_camera"][0]))
    want = D.canonical_from_observation(pts_w, a["world_from_camera"][0][:3, 3], "principal")
    np.testing.assert_allclose(item.world_from_canonical, want, atol=1e-9)


def _shadow_camera(cfg: D.DataConfig) -> tuple[np.ndarray, np.ndarray]:
    """A camera 0.7 m from the origin at 40 degrees elevation, on the -x side, looking at it."""
    el = np.radians(40.0)
    eye = 0.7 * np.array([-np.cos(el), 0.0, np.sin(el)])
    return eye, D._look_at(eye, np.zeros(3))


def test_shadow_points_lie_in_what_the_camera_did_not_see():
    """An empty table casts no shadow; a box on it casts one behind it (away from the camera),
    and its points are neither in front of the box nor below the table."""
    from scgrasp.geometry import observed_free, pool_depth
    from scgrasp.types import CameraIntrinsics

    cfg = D.DataConfig()
    cube = D.Cube.for_category("hammer")
    eye, w_c = _shadow_camera(cfg)
    k = CameraIntrinsics()
    rng = np.random.default_rng(0)
    table = pool_depth(D.scene_depth(cfg, eye, w_c, [], rng), D.SHADOW_POOL)
    assert D.shadow_points(table, k, w_c, cube, 256, rng) is None
    box = trimesh.creation.box(extents=[0.06, 0.06, 0.12])
    box.apply_translation([0.0, 0.0, 0.06])
    depth = pool_depth(D.scene_depth(cfg, eye, w_c, [box], rng), D.SHADOW_POOL)
    pts = D.shadow_points(depth, k, w_c, cube, 256, rng)
    assert pts.shape == (256, 3) and pts.dtype == np.float32
    cell = 2 * cube.half / D.SHADOW_GRID  # the points are jittered within their cells
    assert pts[:, 2].min() > -cell / 2 and pts[:, 0].min() > -0.03 - cell
    assert np.median(pts[:, 0]) > 0.03  # most of the boundary is the shadow behind the box
    assert observed_free(pts, depth, k, w_c, D.SHADOW_MARGIN_M).mean() < 0.2  # cells jittered


def test_shadow_points_leave_every_other_array_as_it_was():
    """``shadow_rng`` draws only the shadow: the view's other arrays are those without it."""
    cfg = D.DataConfig(**SMALL)
    cube = D.Cube.for_category("hammer")
    shape = D.shape_source("hammer", None, "train")(3, np.random.default_rng([0, 3, 0]))
    a, _ = D.build_shape(shape, 2, cfg, cube, np.random.default_rng(1))
    b, _ = D.build_shape(shape, 2, cfg, cube, np.random.default_rng(1), np.random.default_rng(2))
    assert "shadow_points" not in a and b["shadow_points"].shape == (2, cfg.shadow_points, 3)
    for key, value in a.items():
        np.testing.assert_array_equal(b[key], value, err_msg=key)


def test_shadow_tokens_train_warm_and_complete_with_and_without_depth(dataset, tmp_path):
    """--reset-diffusion --warm-start with cond_shadow keeps every old diffusion tensor, adds
    the shadow encoder, trains on the stored shadow points; the completer reads the shadow from
    the scene depth, and an observation without depth gets the "no shadow" token (= NaN rows)."""
    from scgrasp.types import CameraIntrinsics
    from services.complete.inference import Completer, Observation

    out, _ = dataset
    assert D.load_views(out).arrays["shadow_points"].shape[1:] == (512, 3)
    Trainer(_tiny_train_config(out, tmp_path, max_steps=4, model=_tiny_model_cfg())).run()
    before, _ = load_checkpoint(tmp_path / "box.pt")
    cfg = _tiny_train_config(
        out,
        tmp_path,
        max_steps=4,
        stage="diffusion",
        reset_diffusion=True,
        warm_start=True,
        model={"cond_shadow": 128},
        lr=0.0,
    )
    Trainer(cfg).run()
    model, meta = load_checkpoint(tmp_path / "box.pt")
    assert model.cfg.cond_shadow == 128
    assert meta["diffusion_warm_start"] and all(
        k.startswith(("shadow.", "shadow_")) for k in meta["diffusion_warm_start"]
    )
    b, a = before.diffusion.state_dict(), model.diffusion.state_dict()
    for key in b:
        if not key.startswith("latent_"):  # the standardisation is recomputed on the latents
            torch.testing.assert_close(a[key], b[key], msg=key)  # lr 0: as warm-started
    d = model.diffusion
    part = torch.rand(2, 64, 3) * 2 - 1
    sh = torch.rand(2, 128, 3) * 2 - 1
    nan = sh.clone()
    nan[1] = torch.nan
    with torch.no_grad():
        none, some, mixed = d.condition(part), d.condition(part, sh), d.condition(part, nan)
    assert none.shape == some.shape and not torch.allclose(none, some)
    torch.testing.assert_close(mixed[0], some[0])
    torch.testing.assert_close(mixed[1], none[1])

    ecfg = D.DataConfig()
    eye, w_c = _shadow_camera(ecfg)
    box = trimesh.creation.box(extents=[0.1, 0.08, 0.06])
    box.apply_translation([0.0, 0.0, 0.03])
    depth = D.scene_depth(ecfg, eye, w_c, [box], np.random.default_rng(0))
    from scgrasp.geometry import pool_depth

    pts = box.sample(400, seed=1)
    pts = pts[pts @ (eye / np.linalg.norm(eye)) > 0.02]  # roughly the faces the camera sees
    completer = Completer(model, meta)
    with_depth = completer._prepare(
        Observation(pts, w_c, depth=pool_depth(depth, 4), intrinsics=CameraIntrinsics())
    )
    without = completer._prepare(Observation(pts, w_c))
    assert np.isfinite(with_depth.shadow).all() and np.isnan(without.shadow).all()
    res = completer.complete(
        [Observation(pts, w_c, depth=pool_depth(depth, 4), intrinsics=CameraIntrinsics())]
    )
    assert len(res) == 1


@pytest.mark.parametrize("kind", ["box", "cylinder"])
def test_footprint_occluder_stands_just_clear_of_a_long_flat_object(kind):
    """A 35 x 3 x 3 cm bar lying on the table, aimed at near its middle: the "circle" occluder
    stands beyond the bar's 17.5 cm bounding circle, where a short occluder hides little; the
    "footprint" one stands 0.5-8 cm clear of the bar itself, on the line of sight, and at least
    0.3 x the reference height tall."""
    from scipy.spatial import cKDTree

    bar = trimesh.creation.box(extents=[0.35, 0.03, 0.03])
    bar.apply_translation([0.0, 0.0, 0.015])
    aim = np.array([0.02, 0.015, 0.03])  # on its top face
    eye = np.array([0.02, -0.6, 0.5])  # the camera faces the bar's long side
    radius = float(np.linalg.norm([0.175, 0.015]))
    verts = np.asarray(bar.vertices)
    dense = trimesh.sample.sample_surface_even(bar, 4000, seed=0)[0][:, :2]
    fp = cKDTree(np.concatenate([verts, verts[np.asarray(bar.faces)].mean(1)])[:, :2])
    for seed in range(20):
        circle = D._occluder(kind, np.random.default_rng(seed), eye, aim, np.zeros(3), radius, 0.03)
        occ = D._occluder(
            kind, np.random.default_rng(seed), eye, aim, np.zeros(3), radius, 0.03, fp, 0.15
        )
        c_xy = np.asarray(circle.vertices)[:, :2].mean(0)
        o_xy = np.asarray(occ.vertices)[:, :2].mean(0)
        assert np.linalg.norm(c_xy) > radius
        assert abs(o_xy[0] - aim[0]) < 1e-6 and o_xy[1] < 0  # on the sight line, camera side
        gap = cKDTree(dense).query(np.asarray(occ.vertices)[:, :2])[0].min()
        assert 0.0 < gap < 0.09, gap  # clear of the bar (the box's corners may reach past 8 cm)
        assert np.ptp(np.asarray(occ.vertices)[:, 2]) >= 0.3 * 0.15 + 0.01 - 1e-9
        assert np.linalg.norm(o_xy) < np.linalg.norm(c_xy)


def test_footprint_occluders_hide_what_the_clutter_level_asks_of_a_hammer():
    """Hammer views occluded by a box or cylinder: with the circle clearance and the hammer's own
    height most hide nothing at all; standing clear of the footprint at clutter heights, most
    hide something and their median is within the executor's normal band (visible 0.4-0.7)."""
    shape = D.shape_source("hammer", None, "train")(5, np.random.default_rng([0, 5, 0]))
    cube = D.Cube.for_category("hammer", 0.28)
    old = D.DataConfig(
        **{**SMALL, "shadow_points": 0},
        occlusion_prob=1.0,
        max_removed=0.8,
        occluder_weights=(0.5, 0.5, 0.0),
    )
    new = D.DataConfig(
        **{**old.to_dict(), "occluder_clearance": "footprint", "occluder_ref_height": 0.15}
    )
    vis = {}
    for name, cfg in (("old", old), ("new", new)):
        z, _ = D.build_shape(
            shape, 24, D.DataConfig.from_dict(cfg.to_dict()), cube, np.random.default_rng(7)
        )
        vis[name] = z["visible_fraction"]
    with pytest.raises(ValueError, match="occluder_clearance 'ring'"):
        D.DataConfig(occluder_clearance="ring")
    assert np.median(vis["old"]) > 0.95
    assert np.mean(vis["new"] < 0.95) > 0.6 and 0.4 < np.median(vis["new"]) < 0.8


def test_executor_sensor_drops_the_executor_cameras_edge_band():
    """``DataConfig.sensor`` "executor": a view's depth goes through the executor camera's own
    noise model (``scgrasp.sensor.DepthNoise``) with the table and the occluder in the image. A
    35 x 3 x 3 cm bar seen from 0.7 m: its interior keeps its depth, pixels 2 px inside its rim
    lose a share as the executor's do (the simple model keeps them: it drops half of the 1-px rim
    only), and the depths carry the executor's axial noise. On hammer views with the same draws
    up to the sensor the two sensors see the same visible pixels, and both put them on the
    hammer."""
    from scipy import ndimage
    from scipy.spatial import cKDTree

    bar = trimesh.creation.box(extents=[0.35, 0.03, 0.03])
    bar.apply_translation([0.0, 0.0, 0.015])
    eye = np.array([0.0, -0.55, 0.45])
    w_c = D._look_at(eye, np.zeros(3))
    cfg = D.DataConfig()
    gu, gv = np.meshgrid(np.arange(cfg.width), np.arange(cfg.height))
    dirs_c = np.stack(
        [(gu + 0.5 - cfg.cx) / cfg.fx, (gv + 0.5 - cfg.cy) / cfg.fy, np.ones(gu.shape)], -1
    ).reshape(-1, 3)
    dirs_w = dirs_c @ w_c[:3, :3].T
    t_hit, _ = D._cast(D._o3d_scene([bar]), eye, dirs_w)
    mask = np.isfinite(t_hit)
    final, z = D._executor_sensor(
        t_hit, dirs_w, eye, None, None, mask, gu.shape, np.random.default_rng(0)
    )
    assert not (final & ~mask).any()
    inside = ndimage.distance_transform_edt(mask.reshape(gu.shape)).reshape(-1)
    ring2, deep = mask & (np.rint(inside) == 2), mask & (inside >= 6)
    assert final[deep].mean() > 0.99
    assert 0.3 < final[ring2].mean() < 0.9, final[ring2].mean()
    err = z - t_hit[final]
    assert 0.5e-3 < err.std() < 3e-3 and abs(err.mean()) < 3e-4  # 0.003 z^2 at ~0.7 m
    with pytest.raises(ValueError, match="sensor 'perfect'"):
        D.DataConfig(sensor="perfect")

    shape = D.shape_source("hammer", None, "train")(3, np.random.default_rng([0, 3, 0]))
    cube = D.Cube.for_category("hammer", 0.28)
    kept = {}
    for sensor in D.SENSORS:
        c = D.DataConfig(**{**SMALL, "shadow_points": 0}, sensor=sensor)
        poses = D.resting_poses(shape.mesh, c.drops, np.random.default_rng(11), 10.0)
        views = [
            D.simulate_view(shape, poses, c, cube, np.random.default_rng([11, i])) for i in range(4)
        ]
        kept[sensor] = [v.visible_fraction for v in views]
        for v in views:  # the points lie on the hammer
            d = cKDTree(v.surface_points).query(v.partial_points)[0]
            assert np.percentile(d, 95) < 0.01  # (2,048 samples of the true surface)
    assert kept["simple"] == kept["executor"]
