import json

import numpy as np
import pytest

from deepao.engine.camera import Camera
from deepao.engine.errors import InputError
from deepao.engine.gbuffer import render_gbuffer
from deepao.engine.procedural import SceneSpec, generate
from deepao.training import dataset as ds
from deepao.training.recipes import SceneEntry, load_recipe, tiny


def checksums(folder):
    m = ds.load_manifest(folder)
    return [(p["path"], p["sha256"]) for p in m["pairs"]]


@pytest.fixture(scope="module")
def tiny_built(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny_a")
    ds.build(tiny(), out, quiet=True)
    return out


def test_tiny_twice_identical(tiny_built, tmp_path):
    ds.build(tiny(), tmp_path / "b", quiet=True)
    assert checksums(tiny_built) == checksums(tmp_path / "b")


def test_manifest_split_is_by_scene(tiny_built):
    m = ds.load_manifest(tiny_built)
    assert not set(m["split"]["train"]) & set(m["split"]["val"])
    assert m["split"]["val"] == ["stairs_13"]
    for p in m["pairs"]:
        assert {"scene", "camera", "seed", "radius", "rays", "sha256"} <= set(p)
        assert p["split"] == ("val" if p["scene"] in m["split"]["val"] else "train")
    val = [p for p in m["pairs"] if p["split"] == "val"]
    assert all(p["rays"] == tiny().rays_val for p in val)
    assert len(m["pairs"]) == tiny().n_pairs


def test_resume_after_partial_run(tmp_path):
    out = tmp_path / "r"
    s = ds.build(tiny(), out, quiet=True, shard_limit=2)
    assert s["shards_done"] == 2 and not (out / "manifest.json").exists()
    # a half-written pair folder from a killed run must not be taken as done
    junk = out / "train" / "room_11" / "c01_f00_r000.tmp999"
    junk.mkdir(parents=True)
    s = ds.build(tiny(), out, quiet=True)
    assert s["shards_done"] == s["shards_total"] and (out / "manifest.json").is_file()
    assert s["pairs_built"] == tiny().n_pairs - 2 * 2 * 4  # only the missing shards ran
    ref = tmp_path / "ref"
    ds.build(tiny(), ref, quiet=True)
    assert checksums(out) == checksums(ref)


def test_other_recipe_in_same_folder_is_refused(tiny_built):
    r = tiny()
    r.rays_train = 17
    with pytest.raises(InputError, match="another recipe"):
        ds.build(r, tiny_built, quiet=True)


def test_dask_runner_matches_local(tiny_built, tmp_path):
    pytest.importorskip("dask.distributed")
    ds.build(tiny(), tmp_path / "d", workers=2, engine="dask", quiet=True)
    assert checksums(tmp_path / "d") == checksums(tiny_built)


def test_rotation_equals_rolled_camera(egl_ctx):
    scene = generate(SceneSpec("room", 4))
    lo, hi = scene.bounds()
    cam = Camera(eye=tuple(lo + (hi - lo) * [0.3, 0.5, 0.7]), target=tuple((lo + hi) / 2),
                 width=48, height=48, near=0.01, far=100)
    g = render_gbuffer(egl_ctx, scene, cam)
    rolled = Camera(eye=cam.eye, target=cam.target, up=tuple(cam.basis()[0]), width=48,
                    height=48, near=0.01, far=100)
    g2 = render_gbuffer(egl_ctx, scene, rolled)
    d, n, _ = ds.rotate_pair(g.depth, g.normal, np.ones_like(g.depth), 90)
    same = np.isclose(d, g2.depth, rtol=1e-5) & (np.abs(n - g2.normal).max(-1) < 1e-4)
    assert same.mean() > 0.98


def test_recipes():
    for name in ("tiny", "default", "paper"):
        r = load_recipe(name)
        assert r.scenes_of("train") and r.scenes_of("val")
    d = load_recipe("default")
    assert len(d.scenes_of("train")) >= 15 and d.n_pairs >= 5000
    assert sum(d.cameras_per_scene * d.frames_per_camera * 4 for _ in d.scenes_of("train")) >= 5000
    assert load_recipe("paper").resolution == 512 and abs(load_recipe("paper").n_pairs - 42000) < 1000
    assert d.rays_train >= 278  # per-pixel standard error 0.5/sqrt(N) <= 0.03
    with pytest.raises(InputError, match="never trained"):
        SceneEntry("s", "train", "asset", assets=["sponza/sponza.obj"])
    with pytest.raises(InputError, match="never trained"):
        SceneEntry("s", "val", "asset", assets=["sponza_dabrovic/sponza.obj"])
    sp = load_recipe("sponza")       # the generalisation set: test split only, converged GT
    assert {s.split for s in sp.scenes} == {"test"} and sp.rays_for("test") >= 4096
    with pytest.raises(InputError, match="split must be one of"):
        SceneEntry("s", "holdout", "room")
    with pytest.raises(InputError, match="neither a built-in recipe"):
        load_recipe("nonexistent")


def test_recipe_file(tmp_path, tiny_built):
    p = tmp_path / "r.json"
    p.write_text(json.dumps(tiny().to_dict()))
    assert load_recipe(p).to_dict() == tiny().to_dict()
    p.write_text(json.dumps({"name": "x", "scenes": [], "bogus": 1}))
    with pytest.raises(InputError, match="r.json"):
        load_recipe(p)
    # each fault named with the file and the scene, before any build (a bad kind reached the
    # build as a ValueError traceback; a missing field read "SceneEntry.__init__() missing …")
    val = {"name": "v", "split": "val", "kind": "room"}
    for recipe, want in [
            ({"name": "x"}, r"r.json: recipe: missing field\(s\) scenes"),
            ({"name": "x", "scenes": [{"name": "a", "kind": "room"}, val]},
             r"r.json: scene 0 \(a\): missing field\(s\) split"),
            ({"name": "x", "scenes": [{"name": "a", "split": "train", "kind": "room",
                                       "colour": 1}, val]},
             r"scene 0 \(a\): unknown field\(s\) colour"),
            ({"name": "x", "scenes": [{"name": "a", "split": "train", "kind": "nope"}, val]},
             r"r.json: scene 'a': kind 'nope': expected a procedural kind \(room"),
            ({"name": "x", "scenes": [3, val]}, r"scene 0: expected a JSON object")]:
        p.write_text(json.dumps(recipe))
        with pytest.raises(InputError, match=want):
            load_recipe(p)


def test_preview(tiny_built):
    from deepao.training.preview import preview
    png, stats = preview(tiny_built)
    assert png.is_file() and stats["train"]["pairs"] == 32 and stats["val"]["pairs"] == 16
    assert abs(sum(stats["train"]["ao_histogram_10_bins"]) - 1) < 1e-3


def test_preview_picks_distinct_pairs():
    from deepao.training.preview import pick_pairs
    m = {"pairs": [{"split": "test", "rotation": 0, "scene": "s", "path": f"p{i}"}
                   for i in range(12)]}
    got = [p["path"] for p in pick_pairs(m, "test", 8)]
    assert len(got) == len(set(got)) == 8 and got[:4] == ["p0", "p3", "p6", "p9"]


def test_real_recipe_meets_the_data_rules():
    from deepao.training.recipes import ASSET_KINDS
    r = load_recipe("real")
    train, val = r.scenes_of("train"), r.scenes_of("val")
    real_train = [s for s in train if s.kind in ASSET_KINDS]
    assert len(real_train) >= 24 and len(val) >= 5 and all(s.kind in ASSET_KINDS for s in val)
    pairs = {s.name: r.cameras_of(s) * r.frames_for(s.split) * len(r.rotations) for s in r.scenes}
    n_train = sum(pairs[s.name] for s in train)
    assert n_train >= 15000 and r.resolution == 256 and r.rotations == (0,)   # distinct views
    assert sum(pairs[s.name] for s in train if s.kind not in ASSET_KINDS) <= n_train / 3
    # validation scenes are never trained on, and Sponza is in neither split
    files = lambda ss: {a for s in ss for a in s.assets}                     # noqa: E731
    assert not files(train) & files(val)
    assert not any("sponza" in a for a in files(train) | files(val))
    # the kinds the issue names: interior, exterior/city, vehicle, statue/scan, voxel/CAD
    val_files = " ".join(files(val))
    assert {s.kind for s in val} >= {"interior", "exterior", "object"}
    for word in ("scooter", "statue", "rocker"):
        assert word in val_files
    assert r.fov_range == (30.0, 90.0) and r.rays_for("val") >= 1024


def _room_tracer():
    from deepao.engine.procedural import SceneSpec, generate
    from deepao.engine.raytrace import AOTracer
    return AOTracer(generate(SceneSpec("room", 3, 1.0)))


def test_interior_cameras_stand_at_eye_height_under_a_ceiling():
    import numpy as np
    from deepao.training.cameras import _vertical, camera_path, eye_ok
    tr = _room_tracer()
    diag = tr.scene.diagonal
    for seed in range(3):
        cams = camera_path(tr, np.random.default_rng(seed), "interior", 4, 16, 60.0,
                           1e-4 * diag, 4 * diag, eye_height=1.6)
        for c in cams:
            down, up = _vertical(tr, *c.eye)
            assert np.isfinite(up) and eye_ok(tr, c.eye, 2e-4 * diag)
            # 1.6 m ± 15 %, or lower under a low ceiling (at most 0.7 of the room height)
            assert down <= 1.6 * 1.15 + 1e-6 and (down >= 1.6 * 0.85 - 1e-6
                                                  or down <= 0.7 * (down + up) + 1e-6)


def test_objects_rest_on_a_ground_plane_and_are_orbited_from_above_it(tmp_path):
    import numpy as np
    import trimesh
    from deepao.engine.raytrace import AOTracer
    from deepao.training.cameras import camera_path
    from deepao.training.dataset import build_scene
    (tmp_path / "obj").mkdir()
    trimesh.creation.capsule(height=30.0, radius=8.0).export(tmp_path / "obj" / "thing.obj")
    sc = build_scene(SceneEntry("thing", "train", "object", assets=["obj/thing.obj"]), tmp_path)
    v = np.concatenate([m.vertices for m in sc.meshes if m.name != "ground"])
    assert abs(v[:, 1].min()) < 1e-9 and abs(np.ptp(v, axis=0).max() - 1.0) < 1e-9
    tr = AOTracer(sc)
    dists = []
    for seed in range(4):
        for c in camera_path(tr, np.random.default_rng(seed), "object", 3, 16, 50.0,
                             1e-4 * sc.diagonal, 4 * sc.diagonal):
            assert c.eye[1] > 0
            dists.append(np.linalg.norm(np.subtract(c.eye, c.target)))
    assert max(dists) > 1.5 * min(dists)          # several distances


def test_card(tiny_built, tmp_path):
    from deepao.training.card import card
    md = card(tiny_built, tmp_path / "card.md")
    text = md.read_text()
    for scene in ("room_11", "clutter_12", "stairs_13"):
        assert f"| {scene} |" in text
    assert (tmp_path / "card_previews.png").is_file()
    assert (tmp_path / "card_histograms.png").is_file()
    assert "training pairs: **32**" in text and "validation pairs: **16**" in text
    # R in pixels: the focal length (height / (2 tan(fov / 2))) × R / the median depth
    import math

    from deepao.engine import exr
    from deepao.training.card import footprint_px
    pair = ds.load_manifest(tiny_built)["pairs"][0]
    d = exr.read_depth(tiny_built / pair["path"] / "depth.exr")
    v = pair["view"]
    want = v["height"] / (2 * math.tan(math.radians(v["fov_y"]) / 2)) * pair["radius"] \
        / np.median(d[d > 0])
    assert footprint_px(pair, d) == pytest.approx(want, rel=1e-9)
    assert "R in pixels (10 / 50 / 90 %)" in text


def test_prior_cache_key_follows_the_classical_shaders_only(tmp_path, monkeypatch):
    """The prior cache renders anew when a classical pass's GLSL changes, not when a network
    shader (nn_*.glsl, which no classical pass includes) does."""
    import shutil
    from deepao.engine import shader_source
    from deepao.training.data import _prior_cache_stem
    glsl = tmp_path / "glsl"
    shutil.copytree(shader_source.glsl_dir(), glsl)
    assert not any('include "nn_' in p.read_text() for p in glsl.glob("*.glsl")
                   if not p.name.startswith("nn_"))
    monkeypatch.setattr(shader_source, "glsl_dir", lambda: glsl)
    pairs, spec = [{"path": "a", "sha256": "0"}], {"method": "vbao", "preset": "low"}
    stem = _prior_cache_stem("train", pairs, spec)
    (glsl / "nn_common.glsl").write_text((glsl / "nn_common.glsl").read_text() + "\n// x\n")
    assert _prior_cache_stem("train", pairs, spec) == stem
    (glsl / "ao_common.glsl").write_text((glsl / "ao_common.glsl").read_text() + "\n// x\n")
    assert _prior_cache_stem("train", pairs, spec) != stem
