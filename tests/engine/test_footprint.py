"""Pixel-footprint compensation: the radius the network gets for images whose focal length in
pixels differs from its training images' (engine/footprint.py), the same on every backend."""

import math

import numpy as np
import pytest
import torch

from parity import ATOL_MODEL as ATOL

from deepao.engine.ao_pass import AmbientOcclusion
from deepao.engine.camera import Camera
from deepao.engine.errors import InputError
from deepao.engine.footprint import (FOOTPRINT_EXPONENT, check_exponent, net_radius,
                                    train_focal_px)
from deepao.engine.inference.pack import build_pack, load_pack, save_pack
from deepao.engine.inference.runtime import NeuralAO
from deepao.model_export.freeze import freeze
from deepao.training.infer import run_torch
from deepao.training.model import DeepAO



def test_focal_lengths_and_radius_rule():
    cam = Camera(fov_y=50.0, width=300, height=256)
    assert cam.focal_px == pytest.approx(256 / (2 * math.tan(math.radians(25))), rel=1e-12)
    f = train_focal_px({"resolution": 256, "fov_y": 50.0, "fov_range": None})
    assert f == pytest.approx(274.4969, abs=1e-3) and f == cam.focal_px
    assert train_focal_px({"resolution": 256, "fov_y": 50.0, "fov_range": [30, 60]}) is None
    assert train_focal_px(None) is None and train_focal_px({"name": "x"}) is None
    assert net_radius(2.0, f, f) == 2.0                        # training focal: unchanged
    assert net_radius(2.0, 2 * f, f, 0.5) == pytest.approx(2.0 * math.sqrt(2), rel=1e-12)
    assert net_radius(2.0, f / 2, f, 0.5) == pytest.approx(2.0 / math.sqrt(2), rel=1e-12)
    assert net_radius(2.0, 4 * f, f) == pytest.approx(2.0 * 4 ** FOOTPRINT_EXPONENT, rel=1e-12)
    assert net_radius(2.0, 4 * f, f, exponent=0.0) == 2.0      # off
    assert net_radius(2.0, None, f) == 2.0 and net_radius(2.0, 4 * f, None) == 2.0
    assert 0 < FOOTPRINT_EXPONENT < 1
    with pytest.raises(InputError, match="footprint_exponent"):
        check_exponent(float("nan"))


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(3)
    m = DeepAO().eval()
    m.train_focal_px = 40.0
    return m


@pytest.mark.parametrize("backend", ["compute", "fragment"])
def test_ao_pass_gives_the_network_the_scaled_radius(egl_ctx, view, model, backend):
    cam, gb = view
    frozen = freeze(model, {"train_focal_px": model.train_focal_px})
    assert frozen.train_focal_px == 40.0 and cam.focal_px != 40.0
    k = (cam.focal_px / 40.0) ** FOOTPRINT_EXPONENT
    want = run_torch(model, gb.depth, gb.normal, 0.5 * k)
    assert np.array_equal(run_torch(model, gb.depth, gb.normal, 0.5, cam.focal_px), want)
    ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5, model=frozen, backend=backend,
                          flip_y=False)
    got = ao.render_arrays(gb.depth, gb.normal, cam)
    assert np.abs(got - want).max() <= ATOL
    # exponent 0 runs the network on R as given, and that is a different picture
    ao.configure(footprint_exponent=0.0)
    plain = ao.render_arrays(gb.depth, gb.normal, cam)
    assert np.abs(plain - run_torch(model, gb.depth, gb.normal, 0.5)).max() <= ATOL
    assert np.abs(plain - got).max() > 10 * ATOL
    with pytest.raises(InputError, match="footprint_exponent"):
        ao.configure(footprint_exponent=-1)
    assert ao.settings.footprint_exponent == 0.0    # a rejected change applies nothing
    ao.release()


def test_half_resolution_uses_the_half_image_focal_length(egl_ctx, view, model):
    cam, gb = view
    # trained at exactly the half image's focal length: the half-res pass needs no scale, so
    # it must equal the same pass with the compensation off
    half = ((cam.height + 1) // 2) / (2.0 * math.tan(math.radians(cam.fov_y) / 2))
    frozen = freeze(model, {"train_focal_px": half})
    outs = []
    for e in (FOOTPRINT_EXPONENT, 0.0):
        ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5, model=frozen, resolution=0.5,
                              footprint_exponent=e, flip_y=False)
        outs.append(ao.render_arrays(gb.depth, gb.normal, cam))
        ao.release()
    assert np.array_equal(outs[0], outs[1])
    # ... while at full resolution the same model is given 2^e R (focal length ×2)
    ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5, model=frozen, flip_y=False)
    full = ao.render_arrays(gb.depth, gb.normal, cam)
    ao.release()
    want = run_torch(model, gb.depth, gb.normal,
                     0.5 * (cam.focal_px / half) ** FOOTPRINT_EXPONENT)
    assert np.abs(full - want).max() <= ATOL


def test_pack_records_the_training_focal_length(egl_ctx, view, model, tmp_path):
    cam, gb = view
    frozen = freeze(model, {"train_focal_px": 40.0})
    folder = tmp_path / "pack"
    save_pack(build_pack(frozen, "compute"), folder)
    pack = load_pack(folder)
    assert pack.train_focal_px == 40.0
    nao = NeuralAO(egl_ctx, pack)
    got = nao.run_arrays(gb.depth, gb.normal, 0.5, focal_px=cam.focal_px)
    nao.release()
    want = run_torch(model, gb.depth, gb.normal, 0.5, cam.focal_px)
    assert np.abs(got - want).max() <= ATOL
    # a pack (or model) without the field runs on R as given
    save_pack(build_pack(freeze(model), "compute"), tmp_path / "old")
    nao = NeuralAO(egl_ctx, load_pack(tmp_path / "old"))
    got = nao.run_arrays(gb.depth, gb.normal, 0.5, focal_px=cam.focal_px)
    with pytest.raises(InputError, match="focal_px"):
        nao.run_arrays(gb.depth, gb.normal, 0.5, focal_px=-3.0)
    nao.release()
    model.train_focal_px, saved = None, model.train_focal_px
    try:
        assert np.abs(got - run_torch(model, gb.depth, gb.normal, 0.5, cam.focal_px)).max() \
            <= ATOL
    finally:
        model.train_focal_px = saved
