"""The reference C host runs packs headless and matches the Python runtime (same driver)."""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from deepao.engine.camera import Camera
from deepao.engine.gbuffer import render_gbuffer
from deepao.engine.inference.pack import build_pack, save_pack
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


def _prior_args(ctx, frozen, gb, cam, radius, tmp_path):
    """(--prior arguments, prior array) for a model with a classical AO prior, else ([], None)."""
    spec = frozen.graph.prior_spec
    if spec is None:
        return [], None
    from deepao.engine.prior_pass import PriorRenderer
    pr = PriorRenderer(spec, ctx)
    prior = pr.render(gb.depth, gb.normal, cam, radius)
    pr.release()
    prior.astype("<f4").tofile(tmp_path / "p.f32")
    return ["--prior", str(tmp_path / "p.f32")], prior


@pytest.mark.parametrize("target,weights,store,fp16", [
    ("compute", "literal", "image", False), ("fragment", "literal", "image", False),
    ("compute", "ubo", "image", False), ("compute", "literal", "buffer", False),
    ("compute", "literal", "buffer", True)])
def test_c_host_matches_python(egl_ctx, host, frozen, tmp_path, target, weights, store, fp16):
    cam, gb = _room_view(egl_ctx, tmp_path, 131, 77)
    pack = tmp_path / "pack"
    save_pack(build_pack(frozen, target, fp16=fp16, weights=weights, store=store), pack)
    prior = _prior_args(egl_ctx, frozen, gb, cam, 0.5, tmp_path)
    r = subprocess.run([str(host), str(pack), "--size", "131", "77", "--radius", "0.5",
                        "--depth", str(tmp_path / "d.f32"), "--normal", str(tmp_path / "n.f32"),
                        "--out", str(tmp_path / "ao.f32")] + prior[0], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    c = np.fromfile(tmp_path / "ao.f32", "<f4").reshape(77, 131)
    nao = NeuralAO(egl_ctx, pack)
    assert nao.pack.store == store
    py = nao.run_arrays(gb.depth, gb.normal, 0.5, prior=prior[1])
    nao.release()
    assert np.abs(c - py).max() <= 1e-5


def test_c_host_scales_radius_by_focal_length(egl_ctx, host, frozen, tmp_path):
    assert frozen.train_focal_px, "the shipped model records its training focal length"
    cam, gb = _room_view(egl_ctx, tmp_path, 64, 48, fov_y=40.0)
    pack = tmp_path / "pack"
    save_pack(build_pack(frozen, "compute"), pack)
    outs = {}
    prior = _prior_args(egl_ctx, frozen, gb, cam, 0.5, tmp_path)
    for fov in (None, "40"):
        r = subprocess.run([str(host), str(pack), "--size", "64", "48", "--radius", "0.5",
                            "--depth", str(tmp_path / "d.f32"), "--normal",
                            str(tmp_path / "n.f32"), "--out", str(tmp_path / "ao.f32")]
                           + (["--fov-y", fov] if fov else []) + prior[0],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        outs[fov] = np.fromfile(tmp_path / "ao.f32", "<f4").reshape(48, 64)
    nao = NeuralAO(egl_ctx, pack)
    scaled = nao.run_arrays(gb.depth, gb.normal, 0.5, focal_px=cam.focal_px, prior=prior[1])
    plain = nao.run_arrays(gb.depth, gb.normal, 0.5, prior=prior[1])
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
    if frozen.graph.prior_spec is not None:        # a prior model also needs its prior
        np.zeros(10, "<f4").tofile(tmp_path / "p.f32")
        base += ["--prior", str(tmp_path / "p.f32")]
    r = subprocess.run(base + ["--size", "4", "4"], capture_output=True, text=True)
    assert r.returncode != 0 and "has 40 bytes; --size needs 64" in r.stderr
    good = (pack / "pack.json").read_text()
    (pack / "pack.json").write_text(good.replace('"store": "image"', '"store": "texture"'))
    r = subprocess.run(base + ["--size", "5", "2"], capture_output=True, text=True)
    assert r.returncode != 0 and "unknown store 'texture'" in r.stderr
    (pack / "pack.json").write_text(good.replace('"version": 3', '"version": 7'))
    r = subprocess.run(base + ["--size", "5", "2"], capture_output=True, text=True)
    assert r.returncode != 0 and "version 3" in r.stderr
    r = subprocess.run(base[:1] + [str(tmp_path / "nowhere")] + base[2:] + ["--size", "5", "2"],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "cannot read" in r.stderr


def test_c_host_runs_a_prior_model(egl_ctx, host, tmp_path):
    from deepao.training.model import UNetConfig
    torch.manual_seed(5)
    m = DeepAO(UNetConfig(prior={"method": "gtao", "preset": "low"})).eval()
    with torch.no_grad():
        for p in m.parameters():
            p.add_(torch.randn_like(p) * 0.1)
    fz = freeze(m)
    cam, gb = _room_view(egl_ctx, tmp_path, 40, 24)
    save_pack(build_pack(fz, "compute"), tmp_path / "pack")
    args = [str(host), str(tmp_path / "pack"), "--size", "40", "24", "--radius", "0.5",
            "--depth", str(tmp_path / "d.f32"), "--normal", str(tmp_path / "n.f32"),
            "--out", str(tmp_path / "ao.f32")]
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode != 0 and "--prior" in r.stderr and "gtao low" in r.stderr
    prior, want = _prior_args(egl_ctx, fz, gb, cam, 0.5, tmp_path)
    r = subprocess.run(args + prior, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    nao = NeuralAO(egl_ctx, tmp_path / "pack")
    py = nao.run_arrays(gb.depth, gb.normal, 0.5, prior=want)
    nao.release()
    assert np.abs(np.fromfile(tmp_path / "ao.f32", "<f4").reshape(24, 40) - py).max() <= 1e-5
