"""The reference C host runs packs headless and matches the Python runtime (same driver)."""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from deepao.engine.camera import Camera
from deepao.engine.gbuffer import render_gbuffer
from deepao.engine.inference.pack import PACK_VERSION, build_pack, save_pack
from deepao.engine.inference.runtime import NeuralAO
from deepao.engine.procedural import SceneSpec, generate
from deepao.model_export.freeze import freeze
from deepao.training.model import DeepAO

C_DIR = Path(__file__).resolve().parents[2] / "engine" / "c"


@pytest.fixture(scope="module")
def host():
    if shutil.which("make") is None or shutil.which("cc") is None:
        pytest.fail("make and a C compiler are needed (install.sh installs them)")
    r = subprocess.run(["make", "-C", str(C_DIR)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return C_DIR / "deepao_host"


@pytest.fixture(scope="module")
def frozen():
    from deepao.engine.inference.model_file import SHIPPED_FROZEN
    from deepao.engine import format as fmt
    if SHIPPED_FROZEN.is_file():
        return fmt.load(SHIPPED_FROZEN)
    torch.manual_seed(0)
    return freeze(DeepAO().eval())


def _room_view(ctx, tmp_path, width, height, **camera):
    """Camera and G-buffer of procedural room 8, written as d.f32 / n.f32 for the host."""
    scene = generate(SceneSpec("room", 8))
    lo, hi = scene.bounds()
    cam = Camera(eye=tuple(lo + (hi - lo) * [0.2, 0.5, 0.8]), target=tuple((lo + hi) / 2),
                 width=width, height=height, near=0.01, far=100, **camera)
    gb = render_gbuffer(ctx, scene, cam)
    gb.depth.astype("<f4").tofile(tmp_path / "d.f32")
    gb.normal.astype("<f4").tofile(tmp_path / "n.f32")
    return cam, gb


def _run_host(host, pack, tmp_path, w, h, *extra, radius=0.5):
    r = subprocess.run([str(host), str(pack), "--size", str(w), str(h), "--radius", str(radius),
                        "--depth", str(tmp_path / "d.f32"), "--normal", str(tmp_path / "n.f32"),
                        "--out", str(tmp_path / "ao.f32"), *extra], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return np.fromfile(tmp_path / "ao.f32", "<f4").reshape(h, w)


def _python_frame(ctx, frozen, gb, cam, radius, target, **settings):
    """The whole frame of the Python AO pass (its own prior pass for a prior model), from the
    same depth and normals in the host's row order (row 0 first: flip_y off)."""
    from deepao.engine.ao_pass import AmbientOcclusion
    ao = AmbientOcclusion(ctx, "deepao", radius=radius, model=frozen, backend=target,
                          flip_y=False, **settings)
    out = ao.render_arrays(gb.depth, gb.normal, cam)
    ao.release()
    return out


@pytest.mark.parametrize("target,weights,store,fp16,reads", [
    ("compute", "literal", "image", False, "texture"),
    ("fragment", "literal", "image", False, "texture"),
    ("compute", "ubo", "image", False, "texture"),
    ("compute", "literal", "buffer", False, "texture"),
    ("compute", "literal", "buffer", True, "texture"),
    ("compute", "literal", "buffer", False, "image"),
    ("compute", "literal", "image", True, "image")])
def test_c_host_matches_python(egl_ctx, host, frozen, tmp_path, target, weights, store, fp16,
                               reads):
    """The host runs the whole frame — the shipped model's own prior passes included — from
    depth and normals alone, and matches the pack in Python and the Python AO pass (a pack
    with imageLoad reads binds its images)."""
    cam, gb = _room_view(egl_ctx, tmp_path, 131, 77)
    pack = tmp_path / "pack"
    save_pack(build_pack(frozen, target, fp16=fp16, weights=weights, store=store, reads=reads),
              pack)
    c = _run_host(host, pack, tmp_path, 131, 77, "--fov-y", str(cam.fov_y))
    nao = NeuralAO(egl_ctx, pack)
    assert nao.pack.store == store
    assert any(p.images for p in nao.pack.passes) == (reads == "image")
    py = nao.run_arrays(gb.depth, gb.normal, 0.5, focal_px=cam.focal_px, fov_y=cam.fov_y)
    nao.release()
    assert np.abs(c - py).max() <= 1e-5
    if not fp16:    # (fp16 intermediates round differently under the AO pass's own limits)
        assert np.abs(c - _python_frame(egl_ctx, frozen, gb, cam, 0.5, target)).max() <= 1e-5


def test_c_host_scales_radius_by_focal_length(egl_ctx, host, tmp_path):
    """Without a prior (so --fov-y is optional; the trained depth/normal-only variant):
    --fov-y scales the network's R for the image's focal length, as the Python runtime does."""
    from deepao.training.model import load_model
    m = load_model(C_DIR.parents[1] / "training" / "models" / "variants" / "no_prior" /
                   "model.pt")
    fz = freeze(m, {"train_focal_px": 40.0})
    cam, gb = _room_view(egl_ctx, tmp_path, 64, 48, fov_y=40.0)
    pack = tmp_path / "pack"
    save_pack(build_pack(fz, "compute"), pack)
    outs = {fov: _run_host(host, pack, tmp_path, 64, 48, *(["--fov-y", fov] if fov else []))
            for fov in (None, "40")}
    nao = NeuralAO(egl_ctx, pack)
    scaled = nao.run_arrays(gb.depth, gb.normal, 0.5, focal_px=cam.focal_px)
    plain = nao.run_arrays(gb.depth, gb.normal, 0.5)
    nao.release()
    assert np.abs(outs["40"] - scaled).max() <= 1e-5
    assert np.abs(outs[None] - plain).max() <= 1e-5
    assert np.abs(scaled - plain).max() > 1e-3


def test_c_host_rejects_bad_input(host, frozen, tmp_path):
    pack = tmp_path / "pack"
    save_pack(build_pack(frozen, "compute"), pack)
    np.zeros(10, "<f4").tofile(tmp_path / "d.f32")
    np.zeros(30, "<f4").tofile(tmp_path / "n.f32")
    base = [str(host), str(pack), "--radius", "1", "--depth", str(tmp_path / "d.f32"),
            "--normal", str(tmp_path / "n.f32"), "--out", str(tmp_path / "o.f32")]
    if frozen.graph.prior_spec is not None:        # a prior model also needs the camera
        r = subprocess.run(base + ["--size", "4", "4"], capture_output=True, text=True)
        assert r.returncode != 0 and "--fov-y" in r.stderr and "classical AO prior" in r.stderr
        base += ["--fov-y", "50"]
    r = subprocess.run(base + ["--size", "4", "4"], capture_output=True, text=True)
    assert r.returncode != 0 and "has 40 bytes; --size needs 64" in r.stderr
    for w, h in (("0", "4"), ("4", "-2"), ("20000", "4")):     # named, not "need --size"
        r = subprocess.run(base + ["--size", w, h], capture_output=True, text=True)
        assert r.returncode != 0 and f"--size {w} {h}: width and height must be" in r.stderr
    good = (pack / "pack.json").read_text()
    (pack / "pack.json").write_text(good.replace('"store": "image"', '"store": "texture"'))
    r = subprocess.run(base + ["--size", "5", "2"], capture_output=True, text=True)
    assert r.returncode != 0 and "unknown store 'texture'" in r.stderr
    (pack / "pack.json").write_text(good.replace(f'"version": {PACK_VERSION}', '"version": 99'))
    r = subprocess.run(base + ["--size", "5", "2"], capture_output=True, text=True)
    assert r.returncode != 0 and f"version {PACK_VERSION}" in r.stderr
    r = subprocess.run(base[:1] + [str(tmp_path / "nowhere")] + base[2:] + ["--size", "5", "2"],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "cannot read" in r.stderr


def test_c_host_runs_a_prior_model_from_depth_and_normals(egl_ctx, host, tmp_path):
    """A prior model's pack is self-contained: its classical passes are ordinary entries of
    pack.json's passes (fragment passes even in a compute pack), and the host's frame equals
    the Python AO pass's (≤ 1e-5) on both targets."""
    import json
    from deepao.training.model import UNetConfig
    torch.manual_seed(5)
    m = DeepAO(UNetConfig(prior={"method": "gtao", "preset": "low"})).eval()
    with torch.no_grad():
        for p in m.parameters():
            p.add_(torch.randn_like(p) * 0.1)
    fz = freeze(m)
    cam, gb = _room_view(egl_ctx, tmp_path, 40, 24)
    for target in ("compute", "fragment"):
        pack = tmp_path / target
        save_pack(build_pack(fz, target), pack)
        doc = json.loads((pack / "pack.json").read_text())
        first = doc["passes"][:2]
        assert [p["name"] for p in first] == ["prior_gtao", "prior_denoise"]
        assert all(set(p["shaders"]) == {"vertex", "fragment"} and "uniforms" in p
                   for p in first)
        assert first[0]["radius_scale"] == pytest.approx(fz.graph.prior_spec["radius_scale"])
        assert "prior" not in doc["inputs"] and doc["textures"]["prior"]["size"] == "image"
        c = _run_host(host, pack, tmp_path, 40, 24, "--fov-y", str(cam.fov_y))
        assert np.abs(c - _python_frame(egl_ctx, fz, gb, cam, 0.5, target)).max() <= 1e-5


def test_c_host_runs_a_half_resolution_prior(egl_ctx, host, tmp_path):
    """A half-resolution prior's passes (half-size textures and draws, a two-target
    downsample) run in the host as in the Python AO pass (≤ 1e-5), at an odd size."""
    from deepao.training.model import UNetConfig
    torch.manual_seed(7)
    fz = freeze(DeepAO(UNetConfig(prior={"method": "vbao", "preset": "low",
                                         "resolution": 0.5})).eval())
    cam, gb = _room_view(egl_ctx, tmp_path, 41, 25)
    pack = tmp_path / "half"
    save_pack(build_pack(fz, "compute"), pack)
    c = _run_host(host, pack, tmp_path, 41, 25, "--fov-y", str(cam.fov_y))
    assert np.abs(c - _python_frame(egl_ctx, fz, gb, cam, 0.5, "compute")).max() <= 1e-5


@pytest.mark.parametrize("normals,radius", [(0, 2), (8, 2), (32, 3)])
def test_c_host_runs_a_separable_denoise_prior(egl_ctx, host, tmp_path, normals, radius):
    """A separable denoise (an x and a y pass, the x pass into its own texture) runs in the
    host as in the Python AO pass (≤ 1e-5); the passes a denoise reads write (AO, depth) into
    RG32F textures, or (AO, depth, normal) into RGBA32F ones for a denoise that weighs normals
    (the shipped model's), which the host allocates from pack.json; a wider denoise
    (``denoise_radius``) as well."""
    import json
    from deepao.training.model import UNetConfig
    torch.manual_seed(8)
    m = DeepAO(UNetConfig(prior={"method": "vbao", "preset": "low",
                                 "denoise_filter": "separable",
                                 "denoise_normals": normals,
                                 "denoise_radius": radius})).eval()
    with torch.no_grad():
        for p in m.parameters():
            p.add_(torch.randn_like(p) * 0.1)
    fz = freeze(m)
    cam, gb = _room_view(egl_ctx, tmp_path, 40, 24)
    pack = tmp_path / "sep"
    save_pack(build_pack(fz, "compute"), pack)
    doc = json.loads((pack / "pack.json").read_text())
    assert [p["name"] for p in doc["passes"][:3]] == \
        ["prior_vbao", "prior_denoise_x", "prior_denoise_y"]
    for t in ("prior_raw", "prior_denoise_x"):
        assert doc["textures"][t] == {"level": 0, "format": "rgba32f" if normals else "rg32f",
                                      "size": "image"}
    assert doc["textures"]["prior"]["format"] == "r32f"
    # a denoise takes the depth packed beside the AO: it samples u_ao only
    assert [s for s, _ in doc["passes"][1]["samplers"]] == ["u_ao"]
    c = _run_host(host, pack, tmp_path, 40, 24, "--fov-y", str(cam.fov_y))
    assert np.abs(c - _python_frame(egl_ctx, fz, gb, cam, 0.5, "compute")).max() <= 1e-5


def test_c_host_runs_an_orthographic_frame(egl_ctx, host, tmp_path):
    """--ortho-height: the pack's prior passes reconstruct positions with parallel rays and the
    network gets pack.json's orthographic depth offset (from the frame's depth); the host's
    frame equals the Python AO pass under the same orthographic camera (≤ 1e-5)."""
    import json
    from deepao.training.model import UNetConfig
    torch.manual_seed(6)
    fz = freeze(DeepAO(UNetConfig(prior={"method": "gtao", "preset": "low"})).eval())
    cam, gb = _room_view(egl_ctx, tmp_path, 40, 24, projection="orthographic",
                         ortho_height=3.0)
    pack = tmp_path / "ortho"
    save_pack(build_pack(fz, "compute"), pack)
    doc = json.loads((pack / "pack.json").read_text())
    assert "orthographic" in doc["projection"] and doc["footprint"]["ortho_focal_px"] > 0
    c = _run_host(host, pack, tmp_path, 40, 24, "--ortho-height", "3.0")
    py = _python_frame(egl_ctx, fz, gb, cam, 0.5, "compute")
    assert np.abs(c - py).max() <= 1e-5
    persp = _run_host(host, pack, tmp_path, 40, 24, "--fov-y", "50")
    assert np.abs(c - persp).max() > 1e-3          # the projection is in effect


@pytest.mark.parametrize("target", ["compute", "fragment"])
def test_c_host_runs_two_turns(egl_ctx, host, frozen, tmp_path, target):
    """--turns 2 (pack.json turns): the prior once, the network again on the mirror image, the
    pack's mean pass; the frame equals the Python AO pass's with turns=2 (<= 1e-5), and differs
    from one turn. --turns 3 and a pack without the entry are one-line errors."""
    import json
    cam, gb = _room_view(egl_ctx, tmp_path, 131, 77)
    pack = tmp_path / "pack"
    save_pack(build_pack(frozen, target), pack)
    fov = ["--fov-y", str(cam.fov_y)]
    r = subprocess.run([str(host), str(pack), "--size", "131", "77", "--radius", "0.5",
                        "--depth", str(tmp_path / "d.f32"), "--normal", str(tmp_path / "n.f32"),
                        "--out", str(tmp_path / "ao.f32"), "--turns", "2", "--time", *fov],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "second turn" in r.stdout and "mean of the turns" in r.stdout
    assert "the network's twice (2 turns)" in r.stdout
    two = np.fromfile(tmp_path / "ao.f32", "<f4").reshape(77, 131)
    one = _run_host(host, pack, tmp_path, 131, 77, *fov)
    want = _python_frame(egl_ctx, frozen, gb, cam, 0.5, target, turns=2)
    assert np.abs(two - want).max() <= 1e-5
    assert np.abs(two - one).max() > 1e-3
    r = subprocess.run([str(host), str(pack), "--turns", "3"], capture_output=True, text=True)
    assert r.returncode != 0 and "--turns 3: expected 1 or 2" in r.stderr
    doc = json.loads((pack / "pack.json").read_text())
    del doc["turns"]
    (pack / "pack.json").write_text(json.dumps(doc))
    r = subprocess.run([str(host), str(pack), "--size", "131", "77", "--radius", "0.5",
                        "--depth", str(tmp_path / "d.f32"), "--normal", str(tmp_path / "n.f32"),
                        "--out", str(tmp_path / "x.f32"), "--turns", "2", *fov],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "no 'turns' entry" in r.stderr and "rebuild" in r.stderr
