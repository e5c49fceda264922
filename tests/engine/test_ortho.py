"""Orthographic projection end to end: the camera JSON and matrices, the ground-truth tracer,
the G-buffer, every AO method (the network with its orthographic footprint rule and prior),
and perspective results unchanged bit for bit."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from deepao.engine.ao_pass import METHODS, AmbientOcclusion
from deepao.engine.ao_settings import SPREAD
from deepao.engine.camera import Camera, camera_from_matrices, demo_camera
from deepao.engine.context import info
from deepao.engine.errors import InputError
from deepao.engine.footprint import ortho_depth_offset, shift_depth
from deepao.engine.gbuffer import render_gbuffer
from deepao.engine.raytrace import AOTracer
from deepao.engine.scene import from_trimesh

ORTHO = {"eye": [3.0, 4.0, 3.0], "target": [0.0, 0.0, 0.0], "width": 48, "height": 40,
         "near": 0.1, "far": 50.0, "projection": "orthographic", "ortho_height": 4.0}


def test_camera_json_round_trip_and_perspective_files_unchanged(tmp_path):
    cam = Camera.from_dict(ORTHO)
    assert cam.orthographic and cam.focal_px is None and cam.pixel_size == 4.0 / 40
    cam.save(tmp_path / "c.json")
    assert Camera.load(tmp_path / "c.json") == cam
    persp = Camera(width=8, height=6).to_dict()
    assert "projection" not in persp and "ortho_height" not in persp   # as before
    assert Camera.from_dict(dict(ORTHO, projection="perspective", ortho_height=None)).focal_px


@pytest.mark.parametrize("change,msg", [
    ({"ortho_height": None}, "needs 'ortho_height'"),
    ({"ortho_height": -1.0}, "needs 'ortho_height'"),
    ({"projection": "fisheye"}, "'projection' must be one of"),
    ({"projection": "perspective"}, "'ortho_height' is for"),
])
def test_bad_orthographic_cameras(change, msg):
    with pytest.raises(InputError, match=msg):
        Camera.from_dict(dict(ORTHO, **change))


def test_orthographic_matrices():
    glm = pytest.importorskip("glm")
    p = glm.ortho(-2.4, 2.4, -2.0, 2.0, 0.5, 30.0)
    cam = camera_from_matrices(p, 48, 40)
    assert cam.orthographic and cam.ortho_height == pytest.approx(4.0)
    assert (cam.near, cam.far) == (pytest.approx(0.5, rel=1e-5), pytest.approx(30.0, rel=1e-5))
    np.testing.assert_allclose(cam.projection_matrix(), np.array(p), atol=1e-6)
    v = glm.lookAt(glm.vec3(3, 4, 3), glm.vec3(0, 0, 0), glm.vec3(0, 1, 0))
    assert Camera.from_glm(v, p, 48, 40).orthographic
    with pytest.raises(InputError, match="near plane"):
        camera_from_matrices(glm.ortho(-2.4, 2.4, -2.0, 2.0, -10.0, 30.0), 48, 40)
    with pytest.raises(InputError, match="off-centre"):
        camera_from_matrices(glm.ortho(-1.0, 3.0, -2.0, 2.0, 0.5, 30.0), 48, 48)
    with pytest.raises(InputError, match="aspect"):
        camera_from_matrices(p, 40, 40)


def test_rays_are_parallel_from_the_eye_plane():
    cam = Camera.from_dict(ORTHO)
    origins, dirs = cam.world_rays()
    fwd = -cam.basis()[2]
    np.testing.assert_allclose(dirs.reshape(-1, 3), np.broadcast_to(fwd, (48 * 40, 3)),
                               atol=1e-12)
    np.testing.assert_allclose((origins - cam.eye) @ fwd, 0, atol=1e-12)   # on the eye plane
    span = origins[0, -1] - origins[0, 0]
    assert np.linalg.norm(span) == pytest.approx(4.0 * 48 / 40 * 47 / 48)  # centre to centre


# --------------------------------------------------------------------- analytic cases
def _down_camera(size=24, height=6.0):
    """Orthographic, looking obliquely down at the floor y = 0 from the +x side."""
    return Camera(eye=(6.0, 5.0, 0.3), target=(1.5, 0.0, 0.0), width=size, height=size,
                  near=0.1, far=100.0, projection="orthographic", ortho_height=height)


def test_open_plane_is_one_under_ortho(egl_ctx):
    plane = trimesh.creation.box((100, 0.02, 100))
    plane.apply_translation((0, -0.01, 0))
    scene = from_trimesh(plane)
    cam = _down_camera()
    hits, gt = AOTracer(scene).render(cam, radius=1e6, rays=256)
    assert hits.mask.all() and np.all(gt == 1.0)
    gb = render_gbuffer(egl_ctx, scene, cam)
    np.testing.assert_allclose(gb.depth, hits.depth, rtol=1e-4)    # raster = tracer
    # the sample-kernel SSAOs self-occlude a plane by rounding samples to pixel centres (as
    # much under perspective: 0.895 and 0.889 on this view); the others stay open
    floor = {"ssao": 0.85, "crytek": 0.85}
    for method in METHODS:
        ao = AmbientOcclusion(egl_ctx, method, radius=0.5)
        a = ao.render_arrays(gb.depth, gb.normal, cam)
        ao.release()
        if method == "deepao":
            # the shipped network darkens the image's outermost 2-3 px, under either
            # projection, where the ground truth mostly has occluders off-screen (trained on
            # whole frames: on the real validation split its outermost pixels read +0.017 too
            # bright on average, its prior's +0.036). With nothing off-screen that rim reads
            # 0.925 here (0.86 at 64²); 3 px in, the plane is open again (1.000)
            assert a[3:-3, 3:-3].min() > 0.95, a[3:-3, 3:-3].min()
            assert a.min() > 0.80, a.min()
            continue
        assert a.min() > floor.get(method, 0.95), (method, a.min())


def test_floor_beside_infinite_wall_is_half_under_ortho():
    floor = trimesh.creation.box((1e4, 1, 1e4))
    floor.apply_translation((0, -0.5, 0))
    wall = trimesh.creation.box((1, 1e4, 1e4))
    wall.apply_translation((-0.5, 0, 0))      # wall face at x = 0
    scene = from_trimesh(trimesh.util.concatenate([floor, wall]))
    cam = _down_camera()
    hits, gt = AOTracer(scene).render(cam, radius=np.inf, rays=4096)
    on_floor = hits.mask & (hits.normal[..., 1] > 0.99)
    assert on_floor.sum() > 100
    assert abs(gt[on_floor].mean() - 0.5) < 0.01


# ------------------------------------------------------------- every method against GT
# SSIM floor and RMSE ceiling per method (preset high; deepao: the shipped model) of an
# orthographic view of the built-in default scene at 64² (the demo camera made orthographic,
# inside the room: GT also counts the walls behind its eye plane, which no screen-space method
# sees), against 1024-ray traced GT. Measured on llvmpipe, SSIM / RMSE (perspective view of the
# same camera in brackets): deepao 0.677 / 0.180 (0.801 / 0.106), gtao 0.707 / 0.162 (0.768 /
# 0.126), hbao 0.718 / 0.169 (0.839 / 0.094), ssao 0.411 / 0.274 (0.549 / 0.203), crytek
# 0.342 / 0.294 (0.397 / 0.216), vbao 0.664 / 0.181 (0.747 / 0.129); a flat AO (the GT's mean)
# has RMSE 0.232. Each tolerance leaves 0.04 SSIM and 0.03 RMSE of margin, and every method but
# the two weak sample-kernel SSAOs (as poor under perspective) must beat the flat AO's RMSE.
TOLERANCE = {"deepao": (0.64, 0.21), "gtao": (0.67, 0.19), "hbao": (0.68, 0.20),
             "ssao": (0.37, 0.30), "crytek": (0.30, 0.32), "vbao": (0.62, 0.21)}


@pytest.fixture(scope="module")
def ortho_view():
    from deepao.engine.context import create_context
    from deepao.engine.groundtruth import default_radius
    from deepao.engine.procedural import default_scene
    scene = default_scene()
    pc = demo_camera(scene, 64)
    dist = float(np.linalg.norm(np.subtract(pc.target, pc.eye)))
    cam = Camera.from_dict(dict(pc.to_dict(), projection="orthographic",
                                ortho_height=2 * dist * np.tan(np.radians(25))))
    radius = default_radius(scene, 0.1)
    ctx = create_context("egl")
    gb = render_gbuffer(ctx, scene, cam)
    hits, gt = AOTracer(scene).render(cam, radius, 1024)
    yield ctx, cam, radius, gb, hits, np.where(gb.depth > 0, gt, 1.0)
    ctx.release()


@pytest.mark.parametrize("method", METHODS)
def test_each_method_close_to_traced_gt_under_ortho(ortho_view, method):
    from deepao.engine.metrics import image_metrics
    ctx, cam, radius, gb, hits, gt = ortho_view
    kw = {} if method == "deepao" else {"preset": "high"}
    ao = AmbientOcclusion(ctx, method, radius=radius, **kw)
    a = ao.render_arrays(gb.depth, gb.normal, cam)
    ao.release()
    m = image_metrics(a, gt)
    ssim_min, rmse_max = TOLERANCE[method]
    assert m["ssim"] >= ssim_min and m["rmse"] <= rmse_max, (method, m)
    if method not in ("ssao", "crytek"):
        flat = image_metrics(np.where(gb.depth > 0, gt[gb.depth > 0].mean(), 1.0), gt)
        assert m["rmse"] < flat["rmse"], (method, m, flat)


def test_ortho_uses_parallel_rays_not_the_fov(ortho_view):
    """The same buffers read as a perspective view give a different AO: the orthographic
    uniforms are in effect (and the field of view unused)."""
    ctx, cam, radius, gb, _, _ = ortho_view
    ao = AmbientOcclusion(ctx, "gtao", radius=radius)
    a = ao.render_arrays(gb.depth, gb.normal, cam)
    b = ao.render_arrays(gb.depth, gb.normal, Camera.from_dict(dict(cam.to_dict(), fov_y=20.0)))
    p = ao.render_arrays(gb.depth, gb.normal, Camera.from_dict(
        {k: v for k, v in cam.to_dict().items() if k not in ("projection", "ortho_height")}))
    ao.release()
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - p).max() > 0.1


def test_network_footprint_rule_under_ortho(ortho_view):
    """The network passes add u_depth_offset to geometry depths: the GL network equals the
    torch model on shifted depths, and AmbientOcclusion uses the rule's offset."""
    pytest.importorskip("torch")
    from deepao.engine.inference.model_file import load_frozen
    from deepao.engine.inference.runtime import NeuralAO
    from deepao.engine.prior_pass import PriorRenderer
    from deepao.training.infer import run_torch, shipped_model_path
    from deepao.training.model import load_model
    from parity import ATOL_MODEL
    ctx, cam, radius, gb, _, _ = ortho_view
    frozen = load_frozen(None)
    offset = ortho_depth_offset(gb.depth, cam.pixel_size, frozen.train_focal_px)
    g = gb.depth[gb.depth > 0]
    z0 = frozen.train_focal_px * cam.pixel_size
    assert offset == pytest.approx(max(z0 - np.median(g), z0 / 4 - g.min()))
    assert shift_depth(gb.depth, offset)[gb.depth > 0].min() >= z0 / 4 * (1 - 1e-6)
    pr = PriorRenderer(frozen.graph.prior_spec, ctx)
    prior = pr.render(gb.depth, gb.normal, cam, radius)
    pr.release()
    nao = NeuralAO(ctx, frozen, "compute", fused=True)
    gl = nao.run_arrays(gb.depth, gb.normal, radius, prior=prior, depth_offset=offset)
    own = nao.run_arrays(gb.depth, gb.normal, radius, ortho_height=cam.ortho_height,
                         depth_offset=offset)   # the pack's own prior passes, orthographic
    nao.release()
    ref = run_torch(load_model(shipped_model_path()), gb.depth, gb.normal, radius,
                    prior=prior, depth_offset=offset)
    np.testing.assert_allclose(gl, ref, atol=ATOL_MODEL)
    np.testing.assert_allclose(own, gl, atol=1e-5)
    ao = AmbientOcclusion(ctx, "deepao", radius=radius)
    np.testing.assert_allclose(ao.render_arrays(gb.depth, gb.normal, cam), gl, atol=1e-5)
    ao.release()
    assert ortho_depth_offset(np.zeros((4, 4)), 0.1, None) == 0.0


def test_hardware_depth_under_ortho(ortho_view):
    """An orthographic depth buffer is linear in view depth: the pre-pass reads it."""
    ctx, cam, radius, gb, _, _ = ortho_view
    n, f = cam.near, cam.far
    hw = np.where(gb.depth > 0, (gb.depth - n) / (f - n), 1.0).astype(np.float32)
    lin = AmbientOcclusion(ctx, "gtao", radius=radius)
    hard = AmbientOcclusion(ctx, "gtao", radius=radius, depth_mode="hardware")
    a = lin.render_arrays(gb.depth, gb.normal, cam)
    b = hard.render_arrays(hw, gb.normal, cam)
    lin.release()
    hard.release()
    assert np.abs(a - b).max() < 2e-3


# ------------------------------------------------------- perspective unchanged bit for bit
GOLDEN = Path(__file__).with_name("perspective_ao_hashes.json")


def perspective_hashes(ctx) -> dict:
    """sha256 of every method's perspective AO (medium preset) on a room view, through each
    input path the projection touches (linear and hardware depth, reconstructed normals).
    deepao runs the golden codegen test's fixed model (the shipped architecture with its GTAO
    prior, seeded weights), so shipping a new model changes nothing here."""
    from test_codegen_golden import fixed_model
    model = fixed_model()
    from deepao.engine.procedural import SceneSpec, generate
    scene = generate(SceneSpec("room", 5))
    lo, hi = scene.bounds()
    cam = Camera(eye=tuple(lo + (hi - lo) * [0.2, 0.5, 0.8]), target=tuple((lo + hi) / 2),
                 width=48, height=40, fov_y=50.0, near=0.01, far=100)
    gb = render_gbuffer(ctx, scene, cam)
    n, f = cam.near, cam.far
    zndc = (f + n - 2 * f * n / np.where(gb.depth > 0, gb.depth, 1)) / (f - n)
    hw = np.where(gb.depth > 0, 0.5 * zndc + 0.5, 1.0).astype(np.float32)
    out = {}
    for method in METHODS:
        # fixed settings, not the calibration file's (a recalibration is not a change here)
        # (deepao: the direct conv kernel, which the hashes were recorded with; gtao/vbao:
        # the uniform taps at texel centres, not the presets' taps, changed later)
        kw = {"model": model, "kernel": "direct"} if method == "deepao" else \
            {"preset": "medium", "radius_scale": 1.0, "power": 1.0,
             **({"step_power": 1.0, "tap_plane": False} if method in SPREAD else {})}
        ao = AmbientOcclusion(ctx, method, **kw)      # one pass: the network compiles once
        for tag, mode, depth, normal in [("linear", "linear", gb.depth, gb.normal),
                                         ("hardware", "hardware", hw, gb.normal),
                                         ("reconstructed", "linear", gb.depth, None)]:
            ao.configure(depth_mode=mode)
            a = ao.render_arrays(depth, normal, cam)
            out[f"{method}/{tag}"] = hashlib.sha256(a.tobytes()).hexdigest()
        ao.release()
    return out


def machine(ctx) -> str:
    """The renderer and CPU model: llvmpipe's code (so its bits) depends on both."""
    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text()
                .splitlines() if ln.startswith("model name")), "unknown CPU") \
        if Path("/proc/cpuinfo").is_file() else "unknown CPU"
    return f"{info(ctx)} on {cpu}"


def test_perspective_results_unchanged_bit_for_bit(egl_ctx):
    """The hashes were recorded with the code from before orthographic support (commit
    cb5322f, fixed settings); the new code gives the same bits. VBAO's three were recorded
    again when its taps lost their acos and sin (a deliberate change: the same angles within
    rounding; deepao keeps the direct conv kernel it was recorded with). Bit-exact output
    is only known to hold per renderer and CPU, so the file keeps one set per machine and
    another machine skips. (The AMD Zen 4 set, recorded later, equals the Intel Xeon one: the
    same llvmpipe gave the same bits on both CPUs.)"""
    golden = json.loads(GOLDEN.read_text())["machines"]
    here = machine(egl_ctx)
    if here not in golden:
        pytest.skip(f"golden hashes are for {sorted(golden)}; this is {here!r}")
    assert perspective_hashes(egl_ctx) == golden[here]


if __name__ == "__main__":      # record this machine's set (only for a deliberate change)
    from deepao.engine.context import create_context
    c = create_context("egl")
    sets = json.loads(GOLDEN.read_text())["machines"] if GOLDEN.is_file() else {}
    sets[machine(c)] = perspective_hashes(c)
    GOLDEN.write_text(json.dumps({"machines": sets}, indent=1) + "\n")
    print(f"wrote {GOLDEN} ({machine(c)})")
