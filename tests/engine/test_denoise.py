"""The depth-aware denoise after GTAO/VBAO (``glsl/ao_denoise.glsl``) against its NumPy
reference (:mod:`deepao.engine.denoise`), for the 5×5 filter and its separable approximation."""

import numpy as np
import pytest

from deepao.engine.ao_pass import AmbientOcclusion
from deepao.engine.ao_settings import AOSettings, classical_passes
from deepao.engine.denoise import denoise_reference
from deepao.engine.errors import InputError

# float32 in the shader against float64 here: weights ~1e-7 apart, means of AO in [0, 1]
ATOL = 2e-6


@pytest.mark.parametrize("method", ["vbao", "gtao"])
@pytest.mark.parametrize("filt", ["5x5", "separable"])
@pytest.mark.parametrize("normals", [0, 8])
def test_the_denoise_pass_is_its_reference(egl_ctx, view, method, filt, normals):
    """Also with the normal weight (``denoise_normals``: the pass before packs each pixel's
    normal octahedron-encoded, the denoise decodes it; both within fp32 rounding)."""
    cam, gb = view
    raw = AmbientOcclusion(egl_ctx, method, radius=0.5, preset="low", denoise=False,
                           flip_y=False)
    dn = AmbientOcclusion(egl_ctx, method, radius=0.5, preset="low", denoise_filter=filt,
                          flip_y=False, denoise_normals=normals)
    try:
        a = raw.render_arrays(gb.depth, gb.normal, cam)
        got = dn.render_arrays(gb.depth, gb.normal, cam)
        assert dn.passes_last_frame == (3 if filt == "separable" else 2)
    finally:
        raw.release()
        dn.release()
    want = denoise_reference(a, gb.depth, 0.05, filt, gb.normal, normals)
    assert np.abs(got - want).max() <= ATOL
    assert np.abs(got - a).max() > 0.05            # it filtered something
    if normals:     # and not as the depth weight alone: the view has creases
        assert np.abs(got - denoise_reference(a, gb.depth, 0.05, filt)).max() > 0.01


@pytest.mark.parametrize("radius", [3, 5])
def test_a_wider_separable_denoise_is_its_reference(egl_ctx, view, radius):
    """``denoise_radius`` r: 2r + 1 taps an axis and σ = (r + 1) / 2 in both passes (the
    define reaches the x and the y pass only), the same weights as the reference's; a wider
    filter than the default's, so not the radius-2 output."""
    cam, gb = view
    kw = dict(radius=0.5, preset="low", flip_y=False, denoise_filter="separable",
              denoise_normals=32)
    ps = classical_passes(AOSettings(method="vbao", preset="low", denoise_filter="separable",
                                     denoise_radius=radius))
    assert [p.defines.get("DENOISE_RADIUS") for p in ps] == [None, radius, radius]
    raw = AmbientOcclusion(egl_ctx, "vbao", denoise=False, **kw)
    dn = AmbientOcclusion(egl_ctx, "vbao", denoise_radius=radius, **kw)
    try:
        a = raw.render_arrays(gb.depth, gb.normal, cam)
        got = dn.render_arrays(gb.depth, gb.normal, cam)
    finally:
        raw.release()
        dn.release()
    want = denoise_reference(a, gb.depth, 0.05, "separable", gb.normal, 32, radius)
    assert np.abs(got - want).max() <= ATOL
    narrow = denoise_reference(a, gb.depth, 0.05, "separable", gb.normal, 32)
    assert np.abs(got - narrow).max() > 0.01


def test_bad_denoise_radii_are_refused(egl_ctx):
    """One of 2 … 5, and 2 (the default) with the 5×5 filter, whose name is its size."""
    for bad in (1, 6, 2.5, True, "3"):
        with pytest.raises(InputError, match="denoise_radius must be one of 2, 3, 4, 5"):
            AmbientOcclusion(egl_ctx, "vbao", radius=1.0, denoise_filter="separable",
                             denoise_radius=bad)
    with pytest.raises(InputError, match='denoise_radius=3: needs denoise_filter "separable"'):
        AmbientOcclusion(egl_ctx, "vbao", radius=1.0, denoise_radius=3)
    with pytest.raises(InputError, match="radius=4: needs denoise_filter"):
        denoise_reference(np.ones((4, 4)), np.ones((4, 4)), 0.05, "5x5", radius=4)


def test_the_separable_filter_is_close_to_the_5x5_one(view):
    """Two 5-tap passes instead of 25 taps: the same Gaussian, the depth weight taken per pass;
    on the test view the mean difference is small, the largest at depth edges."""
    cam, gb = view
    rng = np.random.default_rng(0)
    a = np.clip(0.7 + 0.2 * rng.standard_normal(gb.depth.shape), 0, 1).astype(np.float32)
    full = denoise_reference(a, gb.depth, 0.05, "5x5")
    sep = denoise_reference(a, gb.depth, 0.05, "separable")
    assert np.abs(full - sep).mean() < 0.01 < np.abs(full - a).mean()


def test_separable_is_two_passes_and_bad_filters_are_refused(egl_ctx):
    tags = [p.tag for p in classical_passes(AOSettings(method="vbao", preset="low",
                                                       denoise_filter="separable"))]
    assert tags == ["ao", "denoise_x", "denoise_y"]
    assert [p.tag for p in classical_passes(AOSettings(method="gtao"))] == ["ao", "denoise"]
    with pytest.raises(InputError, match="denoise_filter='3x3': expected one of 5x5, separable"):
        AmbientOcclusion(egl_ctx, "vbao", radius=1.0, denoise_filter="3x3")
    with pytest.raises(InputError, match="filter='3x3'"):
        denoise_reference(np.ones((4, 4)), np.ones((4, 4)), 0.05, "3x3")


def test_the_normal_weight_packs_normals_and_bad_powers_are_refused(egl_ctx):
    """With ``denoise_normals`` the AO pass (and a separable denoise's x pass) write RGBA
    (AO, depth, normal); the power is a power of two (squarings in the shader), 0 = off."""
    ps = classical_passes(AOSettings(method="vbao", preset="low", denoise_filter="separable",
                                     denoise_normals=16))
    assert [p.components for p in ps] == [4, 4, 1]
    assert [p.defines.get("DENOISE_NORMAL_SQUARINGS") for p in ps] == [None, 4, 4]
    assert [p.components for p in classical_passes(AOSettings(method="gtao"))] == [2, 1]
    for bad in (3, -1, 128, 2.5, True):
        with pytest.raises(InputError, match="denoise_normals must be one of 0, 1, 2, 4"):
            AmbientOcclusion(egl_ctx, "vbao", radius=1.0, denoise_normals=bad)
    with pytest.raises(InputError, match="normal: expected an H×W×3 array"):
        denoise_reference(np.ones((4, 4)), np.ones((4, 4)), 0.05, "5x5", None, 8)


def test_the_normal_weight_reads_the_same_bits_as_images(egl_ctx, view):
    """reads='image' loads the RGBA32F (AO, depth, normal) target as an rgba32f image: the
    same bits as fetching it."""
    cam, gb = view
    outs = []
    for reads in ("texture", "image"):
        ao = AmbientOcclusion(egl_ctx, "vbao", radius=0.5, preset="low", flip_y=False,
                              denoise_filter="separable", denoise_normals=8, reads=reads)
        try:
            outs.append(ao.render_arrays(gb.depth, gb.normal, cam))
            assert ("AO_IMAGE" in {d for (_, k) in ao._programs for d, _ in k}) == \
                (reads == "image")
        finally:
            ao.release()
    assert np.array_equal(*outs)
