"""Tests for scgrasp.objects: procedural families, the mesh-folder loader and the catalogs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from scgrasp.objects import (
    CATEGORIES,
    VARIANTS,
    FolderCatalog,
    ObjectModel,
    ProceduralCatalog,
    generate,
    load_folder,
    load_mesh_file,
    open_catalog,
)
from scgrasp.objects.catalog import TEST_SEEDS, TRAIN_SEEDS, parse_key
from scgrasp.objects.fam_common import PALETTE

SEEDS = [*range(8), TEST_SEEDS.start + 3, 123_456]
MATERIALS = {"plastic", "glass", "metal", "wood", "cardboard", "organic", "ceramic"}


def _footprint(obj: ObjectModel) -> float:
    return float(max(obj.extents[0], obj.extents[1]))


def check_ranges(obj: ObjectModel) -> None:
    """Per-category size / mass ranges (metres, kg) the families promise."""
    x, y, z = obj.extents
    c = obj.category
    if c == "apple":
        assert 0.055 <= _footprint(obj) <= 0.075
        assert 0.04 <= z <= 0.09
    elif c == "bottle":
        assert 0.15 <= z <= 0.28
        assert 0.05 <= _footprint(obj) <= 0.075
    elif c == "bowl":
        assert 0.11 <= _footprint(obj) <= 0.18
        assert 0.04 <= z <= 0.09
        # hollow: the wall is a small fraction of the convex hull
        assert obj.mesh.volume < 0.45 * obj.mesh.convex_hull.volume
    elif c == "box":
        assert min(x, y, z) <= 0.07 + 1e-9
        assert min(x, y, z) >= 0.035
        assert max(x, y, z) <= 0.31
    elif c == "can":
        assert 0.05 <= _footprint(obj) <= 0.0745
        assert 0.07 <= z <= 0.235
    elif c == "hammer":
        assert 0.22 <= x <= 0.355
        assert 0.09 <= y <= 0.13
        assert z <= 0.07
        assert 0.3 - 1e-6 <= obj.mass <= 0.9 + 1e-6
    assert 0.05 - 1e-6 <= obj.mass <= 1.0 + 1e-6


@pytest.mark.parametrize("category", CATEGORIES)
def test_generate_valid(category):
    for seed in SEEDS:
        obj = generate(category, seed)
        m = obj.mesh
        assert obj.category == category
        assert m.is_watertight and m.is_winding_consistent, (category, seed)
        assert m.volume > 0
        assert np.linalg.norm(m.center_mass) < 1e-3
        assert 40 <= len(m.faces) <= 10_000
        check_ranges(obj)
        assert obj.name == f"{category}-{seed:05d}"
        assert obj.source == f"procedural:{category}:{seed}"
        assert obj.color_name in PALETTE
        assert len(obj.rgba) == 4 and all(0.0 <= v <= 1.0 for v in obj.rgba)
        assert obj.material in MATERIALS
        assert 0.4 <= obj.friction <= 0.8
        assert obj.label


@pytest.mark.parametrize("category", CATEGORIES)
def test_every_variant(category):
    for variant in VARIANTS[category]:
        for seed in (11, 12):
            obj = generate(category, seed, variant)
            assert obj.mesh.is_watertight and obj.mesh.is_winding_consistent
            assert obj.name == f"{category}-{seed:05d}-{variant}"
            assert obj.source == f"procedural:{category}:{seed}:{variant}"
            check_ranges(obj)


def test_named_variants():
    assert {"pringles", "soda"} <= set(VARIANTS["can"])
    assert {"wooden_block", "cereal"} <= set(VARIANTS["box"])
    p = generate("can", 5, "pringles")
    assert p.label == "pringles can" and p.color_name == "red"
    assert abs(_footprint(p) - 0.073) < 0.002 and abs(p.extents[2] - 0.23) < 0.004
    s = generate("can", 5, "soda")
    assert s.label == "soda can"
    assert abs(_footprint(s) - 0.066) < 0.002 and abs(s.extents[2] - 0.122) < 0.004
    w = generate("box", 5, "wooden_block")
    assert w.label == "wooden block" and w.material == "wood"
    assert np.all((w.extents >= 0.04 - 1e-9) & (w.extents <= 0.08 + 1e-9))
    cb = generate("box", 5, "cereal")
    assert cb.label == "cereal box" and cb.material == "cardboard"
    assert 0.05 <= cb.extents.min() <= 0.07 and cb.extents.max() >= 0.24
    assert "hammer" in generate("hammer", 5, "claw").label


@pytest.mark.parametrize("category", CATEGORIES)
def test_deterministic_and_varied(category):
    a, b = generate(category, 7), generate(category, 7)
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert np.array_equal(a.mesh.faces, b.mesh.faces)
    assert (a.rgba, a.density, a.friction, a.label) == (b.rgba, b.density, b.friction, b.label)
    c = generate(category, 8)
    assert a.mesh.vertices.shape != c.mesh.vertices.shape or not np.allclose(
        a.mesh.vertices, c.mesh.vertices
    )
    # naming the variant the seed would have drawn gives the identical shape
    same = [generate(category, 7, v) for v in VARIANTS[category]]
    matches = [
        o for o in same if np.array_equal(o.mesh.vertices, a.mesh.vertices) and o.rgba == a.rgba
    ]
    assert len(matches) == 1


def test_collision_parts_cover_concave_objects():
    from scipy.spatial import ConvexHull

    for category in ("bowl", "hammer", "bottle"):
        for seed in (0, 1):
            obj = generate(category, seed)
            assert obj.parts, category
            v = obj.mesh.vertices
            best = np.full(len(v), np.inf)
            for part in obj.parts:
                assert part.is_watertight and part.volume > 0
                h = ConvexHull(part.vertices)
                best = np.minimum(best, (v @ h.equations[:, :3].T + h.equations[:, 3]).max(1))
            assert best.max() < 1e-3, category  # every vertex inside some piece (1 mm)
            assert sum(p.volume for p in obj.parts) < 1.5 * obj.mesh.volume
    assert generate("box", 0).parts == ()


def test_variety_within_category():
    for category in CATEGORIES:
        objs = [generate(category, s) for s in range(12)]
        sizes = np.array([o.extents for o in objs])
        assert np.ptp(sizes, axis=0).max() > 0.01, category
        assert len({o.color_name for o in objs}) >= 2, category


def test_generate_errors():
    with pytest.raises(ValueError, match="apple"):
        generate("banana", 0)
    with pytest.raises(ValueError, match="pringles"):
        generate("can", 0, "tin")
    with pytest.raises(ValueError):
        generate("can", -1)


# --------------------------------------------------------------------------- loader

Y_UP_TO_FILE = trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])  # z-up -> y-up


@pytest.fixture
def object_dir(tmp_path):
    """A folder in the loader layout with a few awkward files; returns (dir, originals)."""
    for c in ("apple", "bottle", "box", "bowl", "hammer"):
        (tmp_path / c).mkdir()
    orig = {}
    apple = generate("apple", 3)
    apple.mesh.export(tmp_path / "apple" / "apple3.obj")
    orig["apple3"] = apple
    bottle = generate("bottle", 4)
    m = bottle.mesh.copy()
    m.apply_transform(Y_UP_TO_FILE)
    m.apply_scale(1000.0)
    m.export(tmp_path / "bottle" / "bottle_mm.stl")
    (tmp_path / "bottle" / "bottle_mm.json").write_text(
        json.dumps({"up": "y", "scale": 0.001, "color_name": "navy blue", "label": "water bottle"})
    )
    m.export(tmp_path / "bottle" / "bottle_mm_guess.ply")  # no sidecar: up from meta.json
    (tmp_path / "bottle" / "meta.json").write_text(json.dumps({"bottle_mm_guess": {"up": "y"}}))
    orig["bottle_mm"] = orig["bottle_mm_guess"] = bottle
    box = trimesh.creation.box([0.05, 0.06, 0.07])
    box.update_faces(np.arange(1, 12))  # one triangle removed -> not watertight
    box.remove_unreferenced_vertices()
    assert not box.is_watertight
    box.export(tmp_path / "box" / "open_box.ply")
    hammer = generate("hammer", 5)
    hm = hammer.mesh.copy()
    hm.apply_transform(Y_UP_TO_FILE)
    hm.export(tmp_path / "hammer" / "hammer5.glb")  # glTF is y-up: the loader's default
    orig["hammer5"] = hammer
    # an open hemispherical sheet (zero thickness), in centimetres, y-up GLB, red
    sheet = trimesh.creation.icosphere(3, radius=7.0)
    sheet.update_faces(sheet.triangles_center[:, 2] < 0)
    sheet.remove_unreferenced_vertices()
    sheet.apply_translation([0, 0, 7.0])
    sheet.visual.face_colors = [200, 30, 30, 255]
    sheet.apply_transform(Y_UP_TO_FILE)
    sheet.export(tmp_path / "bowl" / "sheet_bowl.glb")
    return tmp_path, orig


def test_load_folder_round_trip(object_dir):
    root, orig = object_dir
    objs = load_folder(root, resolution=40)
    assert set(objs) == {"apple", "bottle", "box", "bowl", "hammer"}
    by_name = {o.name: o for lst in objs.values() for o in lst}
    for o in by_name.values():
        m = o.mesh
        assert m.is_watertight and m.is_winding_consistent and m.volume > 0, o.name
        assert np.linalg.norm(m.center_mass) < 1e-3, o.name
        assert 0.03 < o.extents.max() < 0.5, o.name  # metres
        assert 0.05 - 1e-6 <= o.mass <= 1.0 + 1e-6
    for name, src in orig.items():
        assert np.allclose(by_name[name].extents, src.extents, atol=2e-4), name
    b = by_name["bottle_mm"]
    assert (b.label, b.color_name, b.category) == ("water bottle", "navy blue", "bottle")
    assert np.allclose(by_name["open_box"].extents, [0.05, 0.06, 0.07], atol=1e-6)
    assert abs(by_name["open_box"].mesh.volume - 0.05 * 0.06 * 0.07) < 1e-8
    bowl = by_name["sheet_bowl"]
    assert bowl.color_name == "red"
    assert 0.13 < bowl.extents[0] < 0.16 and 0.06 < bowl.extents[2] < 0.085  # cm guessed, z-up
    v = bowl.mesh.vertices
    z = v[:, 2] - v[:, 2].min()
    r_low = np.linalg.norm(v[z < 0.01, :2], axis=1).max()
    r_high = np.linalg.norm(v[z > bowl.extents[2] - 0.01, :2], axis=1).max()
    assert r_high > r_low  # opening up
    assert bowl.mesh.volume < 0.3 * bowl.mesh.convex_hull.volume  # a shell, not a filled dome


def test_load_mesh_file_options(object_dir):
    root, orig = object_dir
    path = root / "bottle" / "bottle_mm_guess.ply"
    o = load_mesh_file(path, "bottle", name="b", up="y")  # unit guessed: millimetres
    assert o.name == "b" and np.allclose(o.extents, orig["bottle_mm"].extents, atol=2e-4)
    o = load_mesh_file(path, "bottle", up="auto")  # longest axis stands up
    assert np.allclose(o.extents, orig["bottle_mm"].extents, atol=2e-4)
    o = load_mesh_file(path, "bottle", up="y", scale=0.0005)
    assert np.allclose(o.extents, orig["bottle_mm"].extents / 2, atol=2e-4)


def test_loader_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing.obj"):
        load_mesh_file(tmp_path / "nothing.obj", "apple")
    bad = tmp_path / "broken.stl"
    bad.write_bytes(b"\x00garbage" * 3)
    with pytest.raises(ValueError, match="broken.stl"):
        load_mesh_file(bad, "apple")
    with pytest.raises(ValueError, match="banana"):
        load_mesh_file(bad, "banana")
    (tmp_path / "spoon").mkdir()
    with pytest.raises(ValueError, match="spoon"):
        load_folder(tmp_path)
    with pytest.raises(FileNotFoundError):
        load_folder(tmp_path / "missing")


# --------------------------------------------------------------------------- catalogs


def test_split_seeds_disjoint():
    assert set(range(TRAIN_SEEDS.start, TRAIN_SEEDS.stop, 997)).isdisjoint(TEST_SEEDS)
    assert TRAIN_SEEDS.stop <= TEST_SEEDS.start
    rng = np.random.default_rng(0)
    train, test = ProceduralCatalog("train"), ProceduralCatalog("test")
    for _ in range(5):
        seed_tr, _ = parse_key("can", train.sample("can", rng).name)
        seed_te, _ = parse_key("can", test.sample("can", rng).name)
        assert seed_tr in TRAIN_SEEDS and seed_te in TEST_SEEDS
    with pytest.raises(ValueError, match="split"):
        test.get("can", 5)
    with pytest.raises(ValueError):
        ProceduralCatalog("val")


def test_procedural_catalog():
    cat = open_catalog(None, "train")
    assert isinstance(cat, ProceduralCatalog)
    assert cat.categories() == CATEGORIES
    rng = np.random.default_rng(1)
    obj = cat.sample("can", rng, "pringles")
    assert obj.label == "pringles can"
    again = cat.get("can", obj.name)
    assert np.array_equal(again.mesh.vertices, obj.mesh.vertices)
    assert np.array_equal(
        cat.get("bowl", "procedural:bowl:42").mesh.vertices, generate("bowl", 42).mesh.vertices
    )
    assert cat.get("bowl", 42).name == "bowl-00042"
    with pytest.raises(ValueError):
        cat.get("bowl", "can-00042")
    with pytest.raises(ValueError):
        cat.sample("banana", rng)
    with pytest.raises(ValueError):
        open_catalog(None, "validation")


def test_folder_catalog(object_dir):
    root, _ = object_dir
    cat = open_catalog(root, "test")
    assert isinstance(cat, FolderCatalog)
    assert cat.categories() == ("apple", "bottle", "bowl", "box", "hammer")
    assert cat.keys("bottle") == ("bottle_mm", "bottle_mm_guess")
    rng = np.random.default_rng(0)
    a = cat.sample("apple", rng)
    a.mesh.apply_translation([1.0, 0, 0])  # callers get copies
    b = cat.get("apple", "apple3")
    assert np.linalg.norm(b.mesh.center_mass) < 1e-3
    assert cat.sample("bottle", rng, "water_bottle").label == "water bottle"
    assert cat.get("box", 0).name == "open_box"
    with pytest.raises(ValueError):
        cat.get("apple", "pear")
    with pytest.raises(ValueError):
        cat.sample("can", rng)


def test_gallery_smoke(tmp_path):
    from scgrasp.objects.gallery import render

    rows = {"apple": [generate("apple", 0)], "hammer": [generate("hammer", 0, "claw")]}
    out = tmp_path / "g.png"
    render(rows, out)
    assert out.stat().st_size > 1000
