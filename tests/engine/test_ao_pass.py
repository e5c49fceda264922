import numpy as np
import pytest
import torch

from deepao.engine.ao_pass import METHODS, PRESETS, AmbientOcclusion
from deepao.engine.ao_settings import PRESET_STEP_POWER
from deepao.engine.camera import Camera
from deepao.engine.errors import InputError
from deepao.engine.gbuffer import render_gbuffer
from deepao.engine.procedural import SceneSpec, generate
from deepao.engine.raytrace import AOTracer
from deepao.model_export.freeze import freeze
from deepao.training.model import DeepAO


@pytest.fixture(scope="module")
def frozen():
    torch.manual_seed(0)
    return freeze(DeepAO().eval())


@pytest.fixture
def view(egl_ctx):
    scene = generate(SceneSpec("room", 3))
    lo, hi = scene.bounds()
    cam = Camera(eye=tuple(lo + (hi - lo) * [0.2, 0.5, 0.8]), target=tuple((lo + hi) / 2),
                 width=48, height=40, near=0.01, far=100)
    gb = render_gbuffer(egl_ctx, scene, cam)
    return scene, cam, gb


def make(ctx, method, frozen, **kw):
    if method == "deepao":
        return AmbientOcclusion(ctx, "deepao", radius=0.5, model=frozen, **kw)
    return AmbientOcclusion(ctx, method, radius=0.5, **kw)


@pytest.mark.parametrize("method", METHODS)
def test_every_method_finite_in_range_background_open(egl_ctx, view, method, frozen):
    _, cam, gb = view
    ao = make(egl_ctx, method, frozen)
    try:
        a = ao.render_arrays(gb.depth, gb.normal, cam)
    finally:
        ao.release()
    assert np.all(np.isfinite(a)) and a.min() >= 0 and a.max() <= 1
    assert np.all(a[gb.depth == 0] == 1)
    assert a[gb.depth > 0].min() < 0.95  # corners of the room are occluded


@pytest.mark.parametrize("method", ["gtao", "hbao", "ssao", "crytek", "vbao"])
def test_presets_compile_and_differ(egl_ctx, view, method):
    _, cam, gb = view
    outs = []
    for preset in PRESETS[method]:
        ao = AmbientOcclusion(egl_ctx, method, radius=0.5, preset=preset)
        outs.append(ao.render_arrays(gb.depth, gb.normal, cam))
        ao.release()
    assert not np.array_equal(outs[0], outs[-1])


def test_deepao_presets_pick_the_shipped_models(egl_ctx, view, frozen):
    """deepao's presets are its shipped models: medium (the default) and high, whose prior
    marches more VBAO slices and steps; configure(preset=) switches between them; a preset
    it does not have, or a preset beside model=, is a one-line error."""
    from deepao.engine import format as fmt
    from deepao.engine.inference.model_file import SHIPPED, SHIPPED_DIR
    from deepao.engine.prior import resolve
    spec = {k: resolve(fmt.load(SHIPPED_DIR / f).meta["config"]["prior"])
            for k, f in SHIPPED.items()}
    assert spec["high"] != spec["medium"]
    _, cam, gb = view
    ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5)
    try:
        medium = ao.render_arrays(gb.depth, gb.normal, cam)
        assert ao._neural.prior == spec["medium"]
        ao.configure(preset="high")
        assert ao._neural.prior == spec["high"]
        high = ao.render_arrays(gb.depth, gb.normal, cam)
        assert np.isfinite(high).all() and np.abs(high - medium).max() > 0.01
        for bad in ("low", "ultra", 2):
            with pytest.raises(InputError, match="deepao's presets are medium and high"):
                ao.configure(preset=bad)
        assert ao.settings.preset == "high"          # a rejected change leaves it as it was
    finally:
        ao.release()
    with pytest.raises(InputError, match="preset='high' picks one of the shipped models"):
        AmbientOcclusion(egl_ctx, "deepao", radius=0.5, model=frozen, preset="high")


def test_gtao_tracks_ground_truth(egl_ctx, view):
    from deepao.training.metrics import image_metrics
    scene, cam, gb = view
    _, gt = AOTracer(scene).render(cam, 0.5, 512)
    gt = np.where(gb.depth > 0, gt, 1)
    ao = AmbientOcclusion(egl_ctx, "gtao", radius=0.5, preset="high")
    m = image_metrics(ao.render_arrays(gb.depth, gb.normal, cam), gt)
    ao.release()
    flat = image_metrics(np.where(gb.depth > 0, 0.9, 1.0), gt)
    assert m["rmse"] < flat["rmse"] and m["rmse"] < 0.15


@pytest.mark.parametrize("method", ["deepao", "gtao"])
def test_gl_layout_input_gives_flipped_output(egl_ctx, view, method, frozen):
    """Host textures in GL layout (row 0 at the bottom) give the same AO, in GL layout."""
    _, cam, gb = view
    ao = make(egl_ctx, method, frozen)
    top_down = ao.render_arrays(gb.depth, gb.normal, cam)
    h, w = gb.depth.shape
    dt = egl_ctx.texture((w, h), 1, np.ascontiguousarray(gb.depth[::-1]).tobytes(), dtype="f4")
    nt = egl_ctx.texture((w, h), 3, np.ascontiguousarray(gb.normal[::-1]).tobytes(), dtype="f4")
    out = ao.render(dt, nt, cam)
    bottom_up = np.frombuffer(out.read(), np.float32).reshape(h, w)
    ao.release()
    dt.release()
    nt.release()
    np.testing.assert_allclose(bottom_up[::-1], top_down, atol=2e-5)


def test_pass_counts_follow_inputs(egl_ctx, view, frozen):
    _, cam, gb = view
    ao = AmbientOcclusion(egl_ctx, "gtao", radius=0.5)
    ao.render_arrays(gb.depth, gb.normal, cam)
    assert ao.passes_last_frame == 2          # AO + denoise, no pre-pass
    ao.configure(denoise=False)
    ao.render_arrays(gb.depth, gb.normal, cam)
    assert ao.passes_last_frame == 1
    ao.render_arrays(gb.depth, None, cam)      # no normals: reconstruction pre-pass
    assert ao.passes_last_frame == 2
    ao.release()
    d = make(egl_ctx, "deepao", frozen)
    d.render_arrays(gb.depth, gb.normal, cam)
    assert d.passes_last_frame == 8           # the fused network: 2 passes per level
    d.release()


def test_hardware_depth_matches_linear(egl_ctx, view):
    _, cam, gb = view
    n, f = cam.near, cam.far
    z = np.where(gb.depth > 0, (f + n) / (f - n) - 2 * f * n / ((f - n) * np.maximum(gb.depth,
                                                                                   1e-9)), 1.0)
    window = np.where(gb.depth > 0, (z + 1) / 2, 1.0).astype(np.float32)
    lin = AmbientOcclusion(egl_ctx, "hbao", radius=0.5)
    hw = AmbientOcclusion(egl_ctx, "hbao", radius=0.5, depth_mode="hardware")
    a = lin.render_arrays(gb.depth, gb.normal, cam)
    b = hw.render_arrays(window, gb.normal, cam)
    assert np.mean(np.abs(a - b)) < 5e-3
    rz = AmbientOcclusion(egl_ctx, "hbao", radius=0.5, depth_mode="hardware", reversed_z=True)
    c = rz.render_arrays((1 - window).astype(np.float32), gb.normal, cam)
    assert np.mean(np.abs(a - c)) < 5e-3
    for x in (lin, hw, rz):
        x.release()


def test_bad_settings_and_inputs(egl_ctx, view):
    _, cam, gb = view
    with pytest.raises(InputError, match="method='vxao'"):
        AmbientOcclusion(egl_ctx, "vxao")
    with pytest.raises(InputError, match="radius must be"):
        AmbientOcclusion(egl_ctx, "gtao", radius=-1)
    with pytest.raises(InputError, match="preset='ultra'"):
        AmbientOcclusion(egl_ctx, "gtao", preset="ultra")
    ao = AmbientOcclusion(egl_ctx, "gtao", radius=0.5)
    with pytest.raises(InputError, match="unknown AO setting 'quality'"):
        ao.configure(quality=3)
    before = ao.settings
    with pytest.raises(InputError, match="preset='ultra'"):
        ao.configure(radius=2.0, preset="ultra")          # rejected as a whole
    assert ao.settings == before and ao.settings.radius == 0.5
    with pytest.raises(InputError, match="reads='imageload': expected one of auto, texture"):
        ao.configure(reads="imageload")
    with pytest.raises(InputError, match="camera is 10x10"):
        ao.render_arrays(gb.depth, gb.normal, cam.resized(10, 10))
    # arrays of the wrong shape are named (they reached GL as a size mismatch or an unpack)
    with pytest.raises(InputError, match=r"normal: expected shape \(\d+, \d+, 3\)"):
        ao.render_arrays(gb.depth, gb.normal[:-1], cam)
    with pytest.raises(InputError, match="normal: expected shape"):
        ao.render_arrays(gb.depth, gb.normal[..., :2], cam)
    with pytest.raises(InputError, match="depth: expected an H×W array"):
        ao.render_arrays(gb.depth[..., None].repeat(2, axis=-1), None, cam)
    with pytest.raises(InputError, match="raw GL texture id"):
        ao.render(5, None, cam)
    h, w = gb.depth.shape
    d8 = egl_ctx.texture((w, h), 1, dtype="f1")
    n8 = egl_ctx.texture((w, h), 4, dtype="f1")
    n2 = egl_ctx.texture((w, h), 2, dtype="f4")
    df = egl_ctx.texture((w, h), 1, dtype="f4")
    try:
        with pytest.raises(InputError, match="depth texture has dtype 'f1'"):
            ao.render(d8, None, cam)
        with pytest.raises(InputError, match="normal texture has dtype 'f1'.*decoded"):
            ao.render(df, n8, cam)
        with pytest.raises(InputError, match="normal texture has 2 components"):
            ao.render(df, n2, cam)
    finally:
        for t in (d8, n8, n2, df):
            t.release()
    ao.release()


def test_ao_cli(tmp_path, scene_and_camera):
    from deepao.cli import main
    from deepao.engine import exr
    p, cam = scene_and_camera
    for method in ("gtao", "raytrace"):
        assert main(["ao", str(p), "--camera", str(cam), "--radius", "0.5", "--method", method,
                     "--rays", "16", "--out", str(tmp_path / method)]) == 0
        a = exr.read_ao(tmp_path / method / "ao.exr", shape=(20, 24))
        assert a.min() < 1 and (tmp_path / method / "depth.exr").is_file()
    # deepao's --preset picks its shipped model
    outs = []
    for preset in ("medium", "high"):
        assert main(["ao", str(p), "--camera", str(cam), "--radius", "0.5", "--preset", preset,
                     "--out", str(tmp_path / preset)]) == 0
        outs.append(exr.read_ao(tmp_path / preset / "ao.exr", shape=(20, 24)))
    assert not np.array_equal(*outs)


@pytest.mark.parametrize("method", METHODS)
def test_half_resolution(egl_ctx, view, method, frozen):
    """resolution=0.5: two more passes, sky stays 1, close to full resolution on a real view,
    any size (odd, 1×1), and the same in GL layout."""
    _, cam, gb = view
    ao = make(egl_ctx, method, frozen)
    full = ao.render_arrays(gb.depth, gb.normal, cam)
    n_full = ao.passes_last_frame
    ao.configure(resolution=0.5)
    half = ao.render_arrays(gb.depth, gb.normal, cam)
    assert ao.passes_last_frame == n_full + 2
    assert np.all(np.isfinite(half)) and half.min() >= 0 and half.max() <= 1
    assert np.all(half[gb.depth == 0] == 1)
    geo = gb.depth > 0
    assert np.abs(half - full)[geo].mean() < 0.05, np.abs(half - full)[geo].mean()
    assert not np.array_equal(half, full)
    h, w = gb.depth.shape
    dt = egl_ctx.texture((w, h), 1, np.ascontiguousarray(gb.depth[::-1]).tobytes(), dtype="f4")
    nt = egl_ctx.texture((w, h), 3, np.ascontiguousarray(gb.normal[::-1]).tobytes(), dtype="f4")
    ao.configure(flip_y=True)
    bottom_up = np.frombuffer(ao.render(dt, nt, cam).read(), np.float32).reshape(h, w)
    dt.release()
    nt.release()
    # even sizes: the same 2×2 blocks in either row order
    np.testing.assert_allclose(bottom_up[::-1], half, atol=2e-5)
    ao.configure(flip_y=False)
    for hh, ww in ((1, 1), (7, 5)):
        c = Camera(eye=(0, 0, 0), target=(0, 0, -1), width=ww, height=hh)
        a = ao.render_arrays(np.full((hh, ww), 2.0, np.float32),
                             np.tile(np.float32([0, 0, 1]), (hh, ww, 1)), c)
        assert np.all(np.isfinite(a)) and a.min() >= 0 and a.max() <= 1, (hh, ww)
    with pytest.raises(InputError, match="resolution"):
        ao.configure(resolution=0.25)
    ao.release()


def test_vbao_lets_light_pass_behind_thin_occluders(egl_ctx):
    """A thin pole standing out of a wall (view straight at it): with a small thickness the
    wall beside the pole is occluded only where the pole covers the hemisphere, so it stays
    lighter than with a thick one; more thickness never lightens anything."""
    h, w = 40, 64
    depth = np.full((h, w), 4.0, np.float32)          # a wall facing the camera
    depth[:, 30:34] = 3.2                              # a pole 0.8 in front of it
    normal = np.zeros((h, w, 3), np.float32)
    normal[..., 2] = 1.0
    cam = Camera(eye=(0, 0, 0), target=(0, 0, -1), fov_y=50, width=w, height=h, near=0.1,
                 far=100)
    ao = AmbientOcclusion(egl_ctx, "vbao", radius=1.5, preset="high", denoise=False)
    out = {}
    for th in (0.05, 0.5, 4.0):
        ao.configure(thickness=th)
        out[th] = ao.render_arrays(depth, normal, cam)
    ao.release()
    beside = (slice(10, 30), slice(22, 29))            # wall pixels left of the pole
    assert out[0.05][beside].mean() > out[4.0][beside].mean() + 0.02
    # monotone up to one sector of one slice (32 sectors; jittered slices differ per pixel)
    assert np.all(out[0.05] >= out[0.5] - 0.02) and np.all(out[0.5] >= out[4.0] - 0.02)
    assert out[0.5].mean() > out[4.0].mean() - 1e-3
    assert out[4.0][:, :8].mean() > 0.99                # far from the pole: an open wall
    with pytest.raises(InputError, match="thickness"):
        AmbientOcclusion(egl_ctx, "vbao", radius=1.0, thickness=0)


def test_taps_on_the_slice_read_an_open_plane_open(egl_ctx):
    """A ground plane seen at a grazing angle, nothing on it: GTAO and VBAO with their taps
    left at texel centres (off the slice's line) raise false horizons and read it occluded;
    moved back onto the slice's line (``tap_plane``, the presets' default) VBAO reads it 1
    and GTAO within its few slices' estimator error. HBAO has no such taps."""
    import trimesh
    from deepao.engine.scene import from_trimesh
    scene = from_trimesh(trimesh.creation.box(extents=(40, 0.01, 40)))
    cam = Camera(eye=(0, 0.5, 6), target=(0, 0, 0), fov_y=50, width=64, height=64, near=0.01,
                 far=100)
    gb = render_gbuffer(egl_ctx, scene, cam)
    plane = gb.depth > 0
    assert plane.mean() > 0.4
    mean = {}
    for method in ("gtao", "vbao"):
        for on in (None, True, False):
            ao = AmbientOcclusion(egl_ctx, method, radius=0.5, preset="high", denoise=False,
                                  flip_y=False, tap_plane=on)
            mean[method, on] = float(ao.render_arrays(gb.depth, gb.normal, cam)[plane].mean())
            ao.release()
        assert mean[method, None] == mean[method, True]          # the presets' default: on
        assert mean[method, False] < 0.99, mean
    assert mean["vbao", True] > 0.9999 and mean["gtao", True] > 0.995, mean
    for bad in ("yes", 1):
        with pytest.raises(InputError, match="tap_plane must be true or false"):
            AmbientOcclusion(egl_ctx, "vbao", radius=1.0, tap_plane=bad)
    with pytest.raises(InputError, match="not hbao"):
        AmbientOcclusion(egl_ctx, "hbao", radius=1.0, tap_plane=True)
    AmbientOcclusion(egl_ctx, "hbao", radius=1.0, tap_plane=False).release()


@pytest.mark.parametrize("method", ["gtao", "vbao"])
def test_spread_taps_find_a_crease_a_texel_wide(egl_ctx, method):
    """A wall with a groove two texels wide and as deep (view straight at it): with R many
    texels across, uniform taps step over the groove's rims, so its floor reads nearly open;
    taps spread towards the centre (step_power 2) land on the rims and darken it. The wall
    away from the groove reads the same either way; step_power 1 is the uniform taps, and no
    step_power the presets' spread (XeGTAO's power 2)."""
    h, w = 32, 96
    depth = np.full((h, w), 4.0, np.float32)
    depth[:, 47:49] = 4.25                              # the groove, ~2 texels deep
    normal = np.zeros((h, w, 3), np.float32)
    normal[..., 2] = 1.0
    cam = Camera(eye=(0, 0, 0), target=(0, 0, -1), fov_y=50, width=w, height=h, near=0.1,
                 far=100)
    ao = AmbientOcclusion(egl_ctx, method, radius=3.0, preset="low", denoise=False,
                          flip_y=False, step_power=1.0)  # R ~26 texels: steps ~4 texels apart
    uniform = ao.render_arrays(depth, normal, cam)
    ao.configure(step_power=2.0)
    spread = ao.render_arrays(depth, normal, cam)
    # a power in halves is products and a sqrt, any other a pow: the same spread
    ao.configure(step_power=2.0 + 1e-6)
    assert np.abs(ao.render_arrays(depth, normal, cam) - spread).mean() < 1e-3
    ao.configure(step_power=None)
    assert PRESET_STEP_POWER == 2.0
    assert np.array_equal(ao.render_arrays(depth, normal, cam), spread)
    for bad in (0, -1.0, 5.0, float("nan"), True, "2"):
        with pytest.raises(InputError, match="step_power"):
            ao.configure(step_power=bad)
    ao.release()
    with pytest.raises(InputError, match="not hbao"):
        AmbientOcclusion(egl_ctx, "hbao", radius=1.0, step_power=2.0)
    floor = (slice(4, 28), slice(47, 49))
    assert spread[floor].mean() < uniform[floor].mean() - 0.1, \
        (spread[floor].mean(), uniform[floor].mean())
    # away from the groove the wall reads as it did (GTAO reads an off-axis flat wall a
    # little occluded either way)
    assert np.abs(spread[:, :20] - uniform[:, :20]).mean() < 0.01


def test_a_denoised_pass_hands_its_depth_on_packed():
    """A pass that a denoise reads writes (AO, depth) (PACK_DEPTH: an RG target), which the
    denoise reads instead of the depth buffer; the last pass and an undenoised method write AO
    alone."""
    from deepao.engine.ao_settings import AOSettings, classical_passes
    sep = classical_passes(AOSettings(method="vbao", denoise_filter="separable"))
    assert [(p.tag, p.packed) for p in sep] == \
        [("ao", True), ("denoise_x", True), ("denoise_y", False)]
    full = classical_passes(AOSettings(method="gtao"))
    assert [(p.tag, p.packed) for p in full] == [("ao", True), ("denoise", False)]
    for s in (AOSettings(method="gtao", denoise=False), AOSettings(method="hbao")):
        (only,) = classical_passes(s)
        assert not only.packed and "PACK_DEPTH" not in only.defines


@pytest.mark.parametrize("method", ["gtao", "vbao", "hbao", "deepao"])
def test_a_hosts_blend_cull_and_depth_state_do_not_reach_the_passes(egl_ctx, view, frozen,
                                                                     method):
    """A host context left with blending (alpha blend), face culling of counter-clockwise
    faces and the depth test on — as pyrender leaves its own — gives the same AO bits as a
    clean one: the passes disable them (a blend mixed the AO with the target's old contents,
    and the (AO, depth) a denoise reads has alpha 0). A pass of its own for each, so the
    hosted one draws into fresh targets, not onto the same frame."""
    import moderngl
    _, cam, gb = view
    clean, hosted = (make(egl_ctx, method, frozen) for _ in range(2))
    try:
        want = clean.render_arrays(gb.depth, gb.normal, cam)
        egl_ctx.enable(moderngl.BLEND | moderngl.CULL_FACE | moderngl.DEPTH_TEST)
        egl_ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        egl_ctx.front_face = "cw"
        try:
            got = hosted.render_arrays(gb.depth, gb.normal, cam)
        finally:
            egl_ctx.disable(moderngl.BLEND | moderngl.CULL_FACE | moderngl.DEPTH_TEST)
            egl_ctx.front_face = "ccw"
        assert np.array_equal(want, got)
    finally:
        clean.release()
        hosted.release()


@pytest.mark.parametrize("method", METHODS + ("shipped",))
def test_image_reads_give_the_bits_of_texture_reads(egl_ctx, view, frozen, method):
    """reads='image' (what 'auto' picks on llvmpipe): the classical passes (a prior model's
    too: "shipped") load an R32F depth and a denoise its (AO, depth) as images — the same bits
    as reads='texture'. An R16F host depth does not load as an r32f image: its passes fetch
    it, the same bits again."""
    _, cam, gb = view
    kw = {"backend": "compute"} if method in ("deepao", "shipped") else {}
    model = None if method == "shipped" else frozen
    method = "deepao" if method == "shipped" else method
    fetch, load = (make(egl_ctx, method, model, reads=r, **kw) for r in ("texture", "image"))
    try:
        assert np.array_equal(fetch.render_arrays(gb.depth, gb.normal, cam),
                              load.render_arrays(gb.depth, gb.normal, cam))
        loaded = {d for (_, k) in load._programs for d, _ in k}
        assert ("DEPTH_IMAGE" in loaded) == (model is not frozen or method != "deepao")
        assert ("AO_IMAGE" in loaded) == any(name == "ao_denoise.glsl"
                                             for name, _ in load._programs)
        h, w = gb.depth.shape
        d16 = egl_ctx.texture((w, h), 1, np.ascontiguousarray(gb.depth[::-1], "f2").tobytes(),
                              dtype="f2")
        nt = egl_ctx.texture((w, h), 3, np.ascontiguousarray(gb.normal[::-1], "f4").tobytes(),
                             dtype="f4")
        try:
            a = np.frombuffer(fetch.render(d16, nt, cam).read(), np.float32).copy()
            b = np.frombuffer(load.render(d16, nt, cam).read(), np.float32).copy()
        finally:
            d16.release()
            nt.release()
        assert np.array_equal(a, b) and np.isfinite(a).all()
    finally:
        fetch.release()
        load.release()


def test_auto_reads_load_images_only_on_a_cpu_rasteriser(egl_ctx, view):
    """'auto' loads images where the context is a CPU rasteriser (llvmpipe here) and fetches
    textures on GPUs; 'texture' never loads."""
    from deepao.engine.context import info
    auto, tex = (AmbientOcclusion(egl_ctx, "gtao", radius=0.5, reads=r)
                 for r in ("auto", "texture"))
    try:
        assert auto._image_reads == (info(egl_ctx).cpu_rasteriser
                                     and egl_ctx.version_code >= 420)
        assert not tex._image_reads
    finally:
        auto.release()
        tex.release()


def test_deepao_two_turns(egl_ctx, view):
    """turns=2 runs the shipped network also on the mirror image and returns the mean (its
    parity with torch: tests/export, test_two_turns_match_torch), different from one turn, in
    [0, 1]; configure(turns=) switches it; 3, or turns beside a classical method, is a one-line
    error that leaves the settings as they were."""
    _, cam, gb = view
    ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5)
    try:
        one = ao.render_arrays(gb.depth, gb.normal, cam)
        ao.configure(turns=2)
        two = ao.render_arrays(gb.depth, gb.normal, cam)
        assert ((two >= 0) & (two <= 1)).all() and np.abs(two - one).max() > 0.01
        with pytest.raises(InputError, match="turns must be 1 or 2"):
            ao.configure(turns=3)
        assert ao.settings.turns == 2
        ao.configure(turns=1)
        assert np.array_equal(ao.render_arrays(gb.depth, gb.normal, cam), one)
    finally:
        ao.release()
    with pytest.raises(InputError, match="applies to deepao"):
        AmbientOcclusion(egl_ctx, "gtao", radius=0.5, turns=2)
