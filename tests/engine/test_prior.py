"""Models with a classical AO prior (engine/prior.py): the spec, the PyTorch model, the numpy
reference and every GLSL backend on the same prior, the AO pass rendering the prior itself,
packs and the torch CLI path."""

import json

import numpy as np
import pytest
import torch

from parity import ATOL_MODEL as ATOL, torch_ao

from deepao.engine.ao_pass import AmbientOcclusion, calibration
from deepao.engine.camera import Camera
from deepao.engine.errors import InputError
from deepao.engine.inference import plan as planner
from deepao.engine.inference import reference
from deepao.engine.inference.pack import build_pack, load_pack, save_pack
from deepao.engine.inference.runtime import NeuralAO
from deepao.engine.prior import describe, resolve
from deepao.engine.prior_pass import PriorRenderer
from deepao.model_export.freeze import freeze
from deepao.training.infer import run_torch
from deepao.training.model import DeepAO, UNetConfig

SPEC = {"method": "gtao", "preset": "low"}


def test_spec_is_resolved_with_the_calibrated_values():
    s = resolve(SPEC)
    cal = calibration().get("gtao", {}).get("low", {})
    assert s["radius_scale"] == cal.get("radius_scale", 1.0)
    assert s["power"] == cal.get("power", 1.0)
    assert s["denoise"] is True and s["method"] == "gtao" and s["preset"] == "low"
    assert resolve(s) == s                                     # a resolved spec is fixed
    assert resolve(dict(SPEC, power=2.0))["power"] == 2.0
    # a vbao spec records its thickness too (so a later default cannot change the prior);
    # other methods' specs have no such field
    assert resolve({"method": "vbao", "preset": "low"})["thickness"] == 0.5
    assert "thickness" not in s
    for bad, msg in (({"method": "deepao"}, "method"), ({"method": "gtao", "preset": "x"},
                     "preset"), (dict(SPEC, thickness=1.0), "vbao only"),
                     ({"method": "vbao", "thickness": 0.0}, "thickness"),
                     (dict(SPEC, power=-1.0), "power"), (dict(SPEC, colour=1),
                     "unknown field"), (dict(SPEC, denoise=1), "denoise"), ("gtao", "dict")):
        with pytest.raises(InputError, match=msg):
            resolve(bad, "here")


def _random_model(seed=0, spec=SPEC, up_widths=(8, 8, 4, 2), batchnorm_stats=True):
    """A prior model of ``spec`` with perturbed weights (and BatchNorm statistics)."""
    torch.manual_seed(seed)
    m = DeepAO(UNetConfig(prior=spec, up_widths=up_widths)).eval()
    with torch.no_grad():
        for p in m.parameters():
            p.add_(torch.randn_like(p) * 0.1)
        for bn in m.bn if batchnorm_stats else ():
            bn.running_mean.normal_(0, 0.1)
            bn.running_var.uniform_(0.5, 2.0)
    return m


def _inputs(h=37, w=45, seed=0):
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.5, 3.0, (h, w)).astype(np.float32)
    d[:5, :7] = 0.0                                            # background
    n = rng.normal(size=(h, w, 3)).astype(np.float32)
    pr = rng.uniform(-0.2, 1.2, (h, w)).astype(np.float32)     # out of range: clamped
    pr[10, 10], pr[11, 12] = np.nan, np.inf                    # not finite: 1
    return d, n, pr


def test_torch_model_starts_as_the_prior_and_checks_its_input():
    torch.manual_seed(0)
    m = DeepAO(UNetConfig(prior=SPEC)).eval()
    assert m.n_parameters() == DeepAO(UNetConfig()).n_parameters() + 4 * 9 + 1   # first conv, head
    d, n, pr = _inputs()
    out = torch_ao(m, d, n, 1.3, pr)
    want = np.where(d > 0, np.where(np.isfinite(pr), np.clip(pr, 0, 1), 1.0), 1.0)
    assert np.abs(out - want).max() < 0.02                     # the prior + a small correction
    with pytest.raises(ValueError, match="takes a classical AO prior"):
        m(torch.ones(1, 1, 8, 8), torch.ones(1, 3, 8, 8), torch.tensor([1.0]))
    with pytest.raises(ValueError, match="takes no prior"):
        DeepAO()(torch.ones(1, 1, 8, 8), torch.ones(1, 3, 8, 8), torch.tensor([1.0]),
                 torch.ones(1, 1, 8, 8))
    cfg = UNetConfig.from_dict(json.loads(json.dumps(m.cfg.to_dict())))
    assert cfg.prior == resolve(SPEC) and cfg == m.cfg
    assert "prior" not in UNetConfig().to_dict()              # old files stay byte-identical


def test_reference_matches_torch_and_the_prior_matters():
    m = _random_model()
    fz = freeze(m)
    assert fz.graph.prior_spec == resolve(SPEC)
    d, n, pr = _inputs()
    want = torch_ao(m, d, n, 1.3, pr)
    got = reference.run(fz, d, n, 1.3, prior=pr)
    assert np.abs(got - want).max() <= 1e-5
    other = reference.run(fz, d, n, 1.3, prior=np.clip(pr[::-1], 0, 1).copy())
    assert np.abs(other - got).max() > 100 * ATOL
    with pytest.raises(ValueError, match="prior"):
        reference.run(fz, d, n, 1.3)


@pytest.mark.parametrize("backend", ["compute", "fragment"])
@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize("weights", ["literal", "ubo"])
def test_glsl_matches_torch_on_the_same_prior(egl_ctx, backend, fused, weights):
    m = _random_model(1)
    d, n, pr = _inputs(29, 51, seed=2)                         # odd size: padding
    want = torch_ao(m, d, n, 1.3, pr)
    nao = NeuralAO(egl_ctx, freeze(m), backend, fused=fused, weights=weights)
    try:
        assert nao.prior == resolve(SPEC)
        got = nao.run_arrays(d, n, 1.3, prior=pr)
        assert np.abs(got - want).max() <= ATOL
        with pytest.raises(InputError, match="renders its classical prior.*pass fov_y"):
            nao.run_arrays(d, n, 1.3)            # no prior and no camera to render it
    finally:
        nao.release()


def test_split_passes_read_the_prior(egl_ctx):
    m = _random_model(2)
    d, n, pr = _inputs(20, 24, seed=3)
    nao = NeuralAO(egl_ctx, freeze(m), "compute",
                   limits=planner.Limits(max_outputs=1, max_textures=5, max_ubo_bytes=4096))
    try:
        assert nao.n_passes > len(planner.fused_plan(freeze(m)))
        assert np.abs(nao.run_arrays(d, n, 1.3, prior=pr) - torch_ao(m, d, n, 1.3, pr)).max() <= ATOL
    finally:
        nao.release()


@pytest.mark.parametrize("backend", ["compute", "fragment"])
def test_ao_pass_renders_the_prior_itself(egl_ctx, view, backend):
    cam, gb = view
    m = _random_model(3)
    pr = PriorRenderer(SPEC, egl_ctx)
    prior = pr.render(gb.depth, gb.normal, cam, 0.5)
    pr.release()
    classical = AmbientOcclusion(egl_ctx, "gtao", radius=0.5, preset="low", flip_y=False)
    assert np.array_equal(classical.render_arrays(gb.depth, gb.normal, cam), prior)
    classical.release()
    want = run_torch(m, gb.depth, gb.normal, 0.5, prior=prior)
    ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5, model=freeze(m), backend=backend,
                          flip_y=False)
    try:
        got = ao.render_arrays(gb.depth, gb.normal, cam)
        assert np.abs(got - want).max() <= ATOL
        assert ao.passes_last_frame == ao._neural.n_passes + 2   # GTAO + its denoise
        ao.configure(resolution=0.5)                               # the prior at half res too
        half = ao.render_arrays(gb.depth, gb.normal, cam)
        assert half.shape == got.shape and np.isfinite(half).all()
    finally:
        ao.release()
    with pytest.raises(InputError, match="prior"):
        run_torch(m, gb.depth, gb.normal, 0.5)


def test_pack_records_the_prior(egl_ctx, tmp_path):
    m = _random_model(4)
    fz = freeze(m)
    pack = build_pack(fz, "compute")
    assert pack.prior == resolve(SPEC)
    # self-contained: its own prior passes write the texture the network passes read
    assert [p.name for p in pack.passes if p.classical] == ["prior_gtao", "prior_denoise"]
    assert any(t == "prior" for p in pack.passes if not p.classical for _, t in p.samplers)
    save_pack(pack, tmp_path / "pk")
    doc = json.loads((tmp_path / "pk" / "pack.json").read_text())
    assert doc["prior"] == resolve(SPEC) and "prior" not in doc["inputs"]
    loaded = load_pack(tmp_path / "pk")
    assert loaded.prior == pack.prior
    d, n, pr = _inputs(24, 32, seed=5)
    nao = NeuralAO(egl_ctx, loaded)
    try:
        assert np.abs(nao.run_arrays(d, n, 1.3, prior=pr) - torch_ao(m, d, n, 1.3, pr)).max() <= ATOL
    finally:
        nao.release()
    # the AO pass's output, which the denoise reads: (AO, depth) in RG32F
    assert doc["textures"]["prior_raw"]["format"] == "rg32f"
    bad = dict(doc, textures=dict(doc["textures"], prior_raw=dict(doc["textures"]["prior_raw"],
                                                                  format="rgb32f")))
    (tmp_path / "pk" / "pack.json").write_text(json.dumps(bad))
    with pytest.raises(InputError, match="prior_raw: format 'rgb32f'"):
        load_pack(tmp_path / "pk")
    doc["prior"] = {"method": "gtao", "preset": "ultra"}
    (tmp_path / "pk" / "pack.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="preset"):
        load_pack(tmp_path / "pk")
    # packs without a prior say nothing about one
    plain = build_pack(freeze(DeepAO().eval()), "compute")
    assert plain.prior is None
    save_pack(plain, tmp_path / "plain")
    assert json.loads((tmp_path / "plain" / "pack.json").read_text())["prior"] is None


def test_train_eval_export_infer_a_prior_model(tmp_path, capsys):
    """A prior config trains (priors rendered per pair), records its resolved spec, evaluates,
    exports and infers the same on torch and GLSL; infer without --camera is refused."""
    from deepao.cli import main
    from deepao.engine import exr
    from deepao.training import dataset as ds
    from deepao.training.evaluate import evaluate
    from deepao.training.model import load_model
    from deepao.training.recipes import tiny
    from deepao.training.train import TrainConfig, train

    data = tmp_path / "tiny"
    ds.build(tiny(), data, quiet=True)
    run = tmp_path / "run"
    cfg = TrainConfig(model=dict(UNetConfig().to_dict(), prior=SPEC), epochs=1, batch=4,
                      crop=None)
    train(data, run, cfg, progress=False)
    saved = json.loads((run / "config.json").read_text())
    assert saved["model"]["prior"] == resolve(SPEC)             # every setting recorded
    model = load_model(run / "best.pt")
    assert model.cfg.prior == resolve(SPEC)
    r = evaluate(model, data, "val", None, ceiling_pairs=0, progress=False)
    assert np.isfinite(r["overall"]["ssim"])
    assert main(["export", str(run), "--out", str(tmp_path / "m.deepao")]) == 0
    pair = ds.load_manifest(data)["pairs"][0]
    Camera.of_pair(pair).save(tmp_path / "cam.json")
    outs = {}
    for backend in ("torch", "compute", "fragment"):
        m = str(run) if backend == "torch" else str(tmp_path / "m.deepao")
        base = ["infer", "--model", m, "--gbuffer", str(data / pair["path"]), "--radius",
                str(pair["radius"]), "--backend", backend]
        capsys.readouterr()
        assert main(base + ["--out", str(tmp_path / "x.exr")]) == 2
        assert "--camera is required" in capsys.readouterr().err
        out = tmp_path / backend / "ao.exr"
        assert main(base + ["--camera", str(tmp_path / "cam.json"), "--out", str(out)]) == 0
        outs[backend] = exr.read_ao(out)
    for b in ("compute", "fragment"):
        assert np.abs(outs[b] - outs["torch"]).max() <= ATOL, b
    with pytest.raises(InputError, match="model: .*preset"):
        TrainConfig(model=dict(UNetConfig().to_dict(),
                               prior={"method": "gtao", "preset": "x"})).checked()


def test_scaling_a_scene_and_its_radius_leaves_a_prior_model_unchanged(egl_ctx, view):
    """The prior is a function of depth / R too, so one prior model serves any scene scale."""
    cam, gb = view
    m = _random_model(6)
    ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5, model=freeze(m), flip_y=False)
    try:
        a = ao.render_arrays(gb.depth, gb.normal, cam)
        ao.configure(radius=0.5 * 100.0)
        b = ao.render_arrays(gb.depth * 100.0, gb.normal, cam)
    finally:
        ao.release()
    assert np.abs(a - b).max() <= 1e-3 and np.abs(a - 1).max() > 0.05


@pytest.mark.parametrize("spec,names", [
    ({"method": "vbao", "preset": "low"}, ["prior_vbao", "prior_denoise"]),
    ({"method": "vbao", "preset": "low", "denoise_filter": "separable"},
     ["prior_vbao", "prior_denoise_x", "prior_denoise_y"]),
    ({"method": "hbao", "preset": "low"}, ["prior_hbao"])])
def test_packs_carry_every_horizon_prior(egl_ctx, view, spec, names):
    """A vbao- or hbao-prior model's pack carries that method's passes (the AO pass's own
    description: shader, defines, calibrated uniforms; the denoise where the method has one,
    two passes for a separable one), and its self-rendered frame equals the AO pass's (which
    renders the prior itself)."""
    cam, gb = view
    torch.manual_seed(7)
    fz = freeze(DeepAO(UNetConfig(prior=spec)).eval())
    pack = build_pack(fz, "compute")
    assert [p.name for p in pack.passes if p.classical] == names
    first = next(p for p in pack.passes if p.classical)
    assert first.uniforms["u_power"] == pytest.approx(resolve(spec)["power"])
    nao = NeuralAO(egl_ctx, pack)
    ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5, model=fz, flip_y=False)
    try:
        own = nao.run_arrays(gb.depth, gb.normal, 0.5, focal_px=cam.focal_px, fov_y=cam.fov_y)
        assert np.abs(own - ao.render_arrays(gb.depth, gb.normal, cam)).max() <= 1e-5
    finally:
        nao.release()
        ao.release()


def test_the_prior_keeps_its_own_denoise_filter(egl_ctx, view):
    """A prior model's classical pass takes every setting from the model's spec: the AO pass's
    own ``denoise_filter`` does not reach it (a 5×5-denoised prior stays one denoise pass, a
    separable one two, whatever the pass is configured with)."""
    cam, gb = view
    torch.manual_seed(7)
    for filt, extra in (("5x5", 1), ("separable", 2)):
        spec = {"method": "vbao", "preset": "low", "denoise_filter": filt}
        fz = freeze(DeepAO(UNetConfig(prior=spec)).eval())
        other = "separable" if filt == "5x5" else "5x5"
        ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5, model=fz, flip_y=False,
                              denoise_filter=other)
        try:
            ao.render_arrays(gb.depth, gb.normal, cam)
            assert ao.passes_last_frame == ao._neural.n_passes + 1 + extra
        finally:
            ao.release()


HALF = {"method": "vbao", "preset": "low", "resolution": 0.5}


def test_a_half_resolution_prior_is_the_half_resolution_classical_pass(egl_ctx, view):
    """A spec with ``resolution: 0.5`` (a cheaper prior): the prior is the method's AO pass at
    half resolution (2×2 nearest-geometry downsample, depth-aware upsample), bit for bit, in
    the trainer's renderer and under the AO pass; the spec records the field only when set."""
    cam, gb = view
    assert "resolution" not in resolve({"method": "vbao", "preset": "low"})
    assert "resolution" not in resolve(dict(HALF, resolution=1.0))
    assert resolve(HALF)["resolution"] == 0.5 and resolve(resolve(HALF)) == resolve(HALF)
    for bad in (0.25, True, "half"):
        with pytest.raises(InputError, match="resolution must be one of 1.0, 0.5"):
            resolve(dict(HALF, resolution=bad), "here")
    pr = PriorRenderer(HALF, egl_ctx)
    half = pr.render(gb.depth, gb.normal, cam, 0.5)
    pr.release()
    classical = AmbientOcclusion(egl_ctx, "vbao", radius=0.5, preset="low", resolution=0.5,
                                 flip_y=False)
    assert np.array_equal(classical.render_arrays(gb.depth, gb.normal, cam), half)
    classical.configure(resolution=1.0)
    assert np.abs(classical.render_arrays(gb.depth, gb.normal, cam) - half).max() > 0.01
    classical.release()
    m = _random_model(8, HALF, None, batchnorm_stats=False)
    want = run_torch(m, gb.depth, gb.normal, 0.5, prior=half)
    ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5, model=freeze(m), flip_y=False)
    try:
        assert np.abs(ao.render_arrays(gb.depth, gb.normal, cam) - want).max() <= ATOL
        # downsample, VBAO, its denoise and the upsample, then the network
        assert ao.passes_last_frame == ao._neural.n_passes + 4
    finally:
        ao.release()


def test_a_pack_carries_a_half_resolution_prior(egl_ctx, view, tmp_path):
    """The pack's prior passes for a half-resolution prior: the downsample, the method's passes
    and the upsample, with half-size textures (``"size": "half"``); saved and loaded, its
    self-rendered frame equals the AO pass's (which renders the prior itself)."""
    cam, gb = view
    torch.manual_seed(9)
    fz = freeze(DeepAO(UNetConfig(prior=HALF)).eval())
    for target in ("compute", "fragment"):
        pack = build_pack(fz, target)
        assert [p.name for p in pack.passes if p.classical] == \
            ["prior_downsample", "prior_vbao", "prior_denoise", "prior_upsample"]
        assert [p.dispatch for p in pack.passes if p.classical] == \
            ["half", "half", "half", "image"]
        assert pack.textures["prior_half_normal"] == {"level": 0, "format": "rgba32f",
                                                      "size": "half"}
        assert pack.textures["prior"]["size"] == "image"
        save_pack(pack, tmp_path / target)
        nao = NeuralAO(egl_ctx, load_pack(tmp_path / target))
        ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5, model=fz, backend=target,
                              flip_y=False)
        try:
            own = nao.run_arrays(gb.depth, gb.normal, 0.5, focal_px=cam.focal_px,
                                 fov_y=cam.fov_y)
            assert np.abs(own - ao.render_arrays(gb.depth, gb.normal, cam)).max() <= 1e-5
        finally:
            nao.release()
            ao.release()


STEPS4 = {"method": "vbao", "preset": "low", "denoise_filter": "separable", "steps": 4}


def test_a_prior_with_fewer_steps_is_that_classical_pass(egl_ctx, view, tmp_path):
    """A spec with ``steps`` (a cheaper prior: fewer march steps per direction than its
    preset's): the prior is the classical pass with ``steps`` set, bit for bit, in the trainer's
    renderer, under the AO pass (which takes the spec's steps, not its own setting) and in a
    pack; the spec records the field only where it differs from the preset's."""
    cam, gb = view
    assert "steps" not in resolve(dict(STEPS4, steps=6))      # vbao low's own step count
    assert resolve(STEPS4)["steps"] == 4 and resolve(resolve(STEPS4)) == resolve(STEPS4)
    prior, classical = _the_classical_pass(
        egl_ctx, view, STEPS4, "steps",
        ((dict(STEPS4, steps=0), "integer in 1..64"), (dict(STEPS4, steps=4.0),
         "integer in 1..64"), ({"method": "ssao", "preset": "low", "steps": 4}, "not ssao")))
    classical.configure(steps=6)
    six = classical.render_arrays(gb.depth, gb.normal, cam)
    classical.configure(steps=None)
    assert np.array_equal(classical.render_arrays(gb.depth, gb.normal, cam), six)
    for bad, msg in (({"steps": 0}, "integer in 1..64"), ({"steps": 4, "method": "ssao"},
                                                          "not ssao")):
        with pytest.raises(InputError, match=msg):
            classical.configure(**bad)
    assert classical.settings.steps is None and classical.settings.method == "vbao"
    classical.release()
    _model_agrees_everywhere(egl_ctx, view, tmp_path, STEPS4, prior, "#define STEPS 4\n",
                             seed=10, steps=None)


def _the_classical_pass(egl_ctx, view, spec, field, bad_specs):
    """``bad_specs`` (spec, message) are refused; the prior of ``spec`` is the classical VBAO
    pass with ``spec[field]`` set, bit for bit, and not the pass without it. Returns the
    prior and that classical pass, with ``field`` unset."""
    cam, gb = view
    for bad, msg in bad_specs:
        with pytest.raises(InputError, match=msg):
            resolve(bad, "here")
    pr = PriorRenderer(spec, egl_ctx)
    prior = pr.render(gb.depth, gb.normal, cam, 0.5)
    pr.release()
    classical = AmbientOcclusion(egl_ctx, "vbao", radius=0.5, preset="low",
                                 denoise_filter="separable", flip_y=False,
                                 **{field: spec[field]})
    assert np.array_equal(classical.render_arrays(gb.depth, gb.normal, cam), prior)
    classical.configure(**{field: None})                      # the preset's own
    assert np.abs(classical.render_arrays(gb.depth, gb.normal, cam) - prior).max() > 0.01
    return prior, classical


def _model_agrees_everywhere(egl_ctx, view, tmp_path, spec, prior, define, seed, **ao_kw):
    """A random model of prior ``spec``: the AO pass (rendering the prior itself) agrees with
    torch on ``prior``, and a saved pack (whose prior pass carries ``define``) with the AO
    pass."""
    cam, gb = view
    m = _random_model(seed, spec, None, batchnorm_stats=False)
    want = run_torch(m, gb.depth, gb.normal, 0.5, prior=prior)
    fz = freeze(m)
    ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5, model=fz, flip_y=False, **ao_kw)
    pack = build_pack(fz, "compute")
    assert define in next(p for p in pack.passes if p.classical).shaders["fragment"]
    save_pack(pack, tmp_path / "p")
    nao = NeuralAO(egl_ctx, load_pack(tmp_path / "p"))
    try:
        got = ao.render_arrays(gb.depth, gb.normal, cam)
        assert np.abs(got - want).max() <= ATOL
        own = nao.run_arrays(gb.depth, gb.normal, 0.5, focal_px=cam.focal_px, fov_y=cam.fov_y)
        assert np.abs(own - got).max() <= 1e-5
    finally:
        nao.release()
        ao.release()


SPREAD = {"method": "vbao", "preset": "low", "denoise_filter": "separable", "step_power": 1.5}


def test_a_prior_with_spread_taps_is_that_classical_pass(egl_ctx, view, tmp_path):
    """A spec with ``step_power`` (the prior's taps spread towards the centre): recorded only
    where not 1; the prior is the classical pass with it, bit for bit, in the trainer's
    renderer, the AO pass and a pack, and it is not the uniform taps' prior."""
    cam, gb = view
    assert "step_power" not in resolve(dict(SPREAD, step_power=1.0))     # 1: uniform taps
    assert resolve(SPREAD)["step_power"] == 1.5 and resolve(resolve(SPREAD)) == resolve(SPREAD)
    prior, classical = _the_classical_pass(
        egl_ctx, view, SPREAD, "step_power",
        ((dict(SPREAD, step_power=0.0), r"number in \(0, 4\]"), (dict(SPREAD, step_power="2"),
         r"number in \(0, 4\]"), ({"method": "hbao", "preset": "low", "step_power": 2.0},
                                  "not hbao")))
    classical.release()
    _model_agrees_everywhere(egl_ctx, view, tmp_path, SPREAD, prior,
                             "#define STEP_POWER 1.5\n", seed=11)


def test_a_spec_takes_the_taps_its_calibration_was_fitted_with(egl_ctx, view, tmp_path):
    """A spec that leaves radius scale and power to the calibration takes the taps they were
    fitted with (spread, on the slice's line); one with its own and neither field (every
    model's resolved spec from before the presets changed their taps) keeps uniform taps at
    texel centres in the trainer's renderer, the AO pass and a pack: the classical pass with
    ``step_power=1, tap_plane=False``, not the presets' taps."""
    cal = calibration().get("vbao", {}).get("low", {})
    assert resolve({"method": "vbao", "preset": "low"}).get("step_power", 1.0) == \
        cal.get("step_power", 1.0)
    old = {"method": "vbao", "preset": "low", "radius_scale": 1.275, "power": 1.725}
    assert "step_power" not in resolve(old) and "step_power" not in resolve(dict(old,
                                                                                 step_power=1))
    cam, gb = view
    pr = PriorRenderer(old, egl_ctx)
    prior = pr.render(gb.depth, gb.normal, cam, 0.5)
    pr.release()
    classical = AmbientOcclusion(egl_ctx, "vbao", radius=0.5, preset="low", radius_scale=1.275,
                                 power=1.725, step_power=1.0, tap_plane=False, flip_y=False)
    assert np.array_equal(classical.render_arrays(gb.depth, gb.normal, cam), prior)
    for field in ("step_power", "tap_plane"):                 # the presets' taps
        classical.configure(**{field: None})
        assert np.abs(classical.render_arrays(gb.depth, gb.normal, cam) - prior).max() > 0.01
        classical.configure(step_power=1.0, tap_plane=False)
    classical.release()
    assert resolve({"method": "vbao", "preset": "low"}).get("tap_plane", False) == \
        cal.get("tap_plane", False)
    assert "tap_plane" not in resolve(old) and resolve(dict(old, tap_plane=True))["tap_plane"]
    fz = freeze(_random_model(12, old, None, batchnorm_stats=False))
    shader = next(p for p in build_pack(fz, "compute").passes if p.classical).shaders["fragment"]
    assert "#define STEPS 6\n" in shader and "#define STEP_POWER" not in shader
    assert "#define TAP_PLANE" not in shader
    ao = AmbientOcclusion(egl_ctx, "deepao", radius=0.5, model=fz, flip_y=False)
    try:
        want = run_torch(_random_model(12, old, None, batchnorm_stats=False), gb.depth,
                         gb.normal, 0.5, prior=prior)
        assert np.abs(ao.render_arrays(gb.depth, gb.normal, cam) - want).max() <= ATOL
    finally:
        ao.release()


NORMALS = {"method": "vbao", "preset": "low", "denoise_filter": "separable",
           "denoise_normals": 8}


def _is_the_vbao_low_pass(egl_ctx, view, spec, off, **settings):
    """The trainer's prior of ``spec`` (a separable-denoised VBAO ``low`` one) is the AO
    pass's VBAO ``low`` with ``settings``, bit for bit, and not with ``off`` changed; returns
    it."""
    cam, gb = view
    pr = PriorRenderer(spec, egl_ctx)
    prior = pr.render(gb.depth, gb.normal, cam, 0.5)
    pr.release()
    classical = AmbientOcclusion(egl_ctx, "vbao", radius=0.5, preset="low", flip_y=False,
                                 denoise_filter="separable", **settings)
    try:
        assert np.array_equal(classical.render_arrays(gb.depth, gb.normal, cam), prior)
        classical.configure(**off)
        assert np.abs(classical.render_arrays(gb.depth, gb.normal, cam) - prior).max() > 0.01
    finally:
        classical.release()
    return prior


def test_a_prior_whose_denoise_weighs_normals_is_that_classical_pass(egl_ctx, view, tmp_path):
    """A spec with ``denoise_normals`` (the denoise's taps weighed by their normals' cosine
    to the pixel's, to that power): recorded only where not 0; the prior is the classical
    pass with it, bit for bit, in the trainer's renderer, the AO pass and a pack (whose
    packed textures are RGBA32F: AO, depth and normal), and it is not the depth-only one."""
    assert "denoise_normals" not in resolve(dict(NORMALS, denoise_normals=0))
    assert resolve(NORMALS)["denoise_normals"] == 8
    assert resolve(resolve(NORMALS)) == resolve(NORMALS)
    for bad in (3, "8", True):
        with pytest.raises(InputError, match="here: denoise_normals must be one of 0, 1, 2"):
            resolve(dict(NORMALS, denoise_normals=bad), "here")
    prior = _is_the_vbao_low_pass(egl_ctx, view, NORMALS, {"denoise_normals": 0},
                                  denoise_normals=8)
    torch.manual_seed(3)
    pack = build_pack(freeze(DeepAO(UNetConfig(prior=NORMALS)).eval()), "compute")
    assert pack.textures["prior_raw"]["format"] == "rgba32f"
    assert pack.textures["prior_denoise_x"]["format"] == "rgba32f"
    _model_agrees_everywhere(egl_ctx, view, tmp_path, NORMALS, prior,
                             "#define PACK_NORMAL 1\n", seed=13)


def test_a_prior_with_a_wider_denoise_is_that_classical_pass(egl_ctx, view, tmp_path):
    """``denoise_radius`` (7 taps an axis at 3): recorded only where not 2, named in the
    prior's description, refused with the 5×5 filter; the prior is the classical pass with it,
    bit for bit, and the model with it agrees with torch on every path."""
    wide = dict(NORMALS, denoise_radius=3)
    assert "denoise_radius" not in resolve(dict(NORMALS, denoise_radius=2))
    assert resolve(wide)["denoise_radius"] == 3
    assert resolve(resolve(wide)) == resolve(wide)
    assert "denoise radius 3" in describe(resolve(wide))
    with pytest.raises(InputError, match="here: denoise_radius must be one of 2, 3, 4, 5"):
        resolve(dict(wide, denoise_radius=7), "here")
    with pytest.raises(InputError, match='here: denoise_radius=3: needs denoise_filter'):
        resolve(dict(wide, denoise_filter="5x5"), "here")
    prior = _is_the_vbao_low_pass(egl_ctx, view, wide, {"denoise_radius": 2},
                                  denoise_normals=8, denoise_radius=3)
    pack = build_pack(freeze(DeepAO(UNetConfig(prior=wide)).eval()), "compute")
    assert ["#define DENOISE_RADIUS 3\n" in p.shaders["fragment"]
            for p in pack.passes if p.classical] == [False, True, True]
    _model_agrees_everywhere(egl_ctx, view, tmp_path, wide, prior, "#define PACK_NORMAL 1\n",
                             seed=17)
