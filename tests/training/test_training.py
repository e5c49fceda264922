import csv
import json
import os

import numpy as np
import pytest
import torch

from deepao.engine.errors import InputError
from deepao.training import dataset as ds
from deepao.training.data import PairSet, flip, rot90
from deepao.training.metrics import image_metrics, ssim
from deepao.training.model import DeepAO, UNetConfig, load_model, receptive_radius
from deepao.training.recipes import tiny
from deepao.training.train import TrainConfig, train


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    ds.build(tiny(), out, quiet=True)
    return out


@pytest.mark.parametrize("size", [(1, 1), (17, 9), (33, 31), (64, 48)])
def test_any_size(size):
    torch.manual_seed(0)
    m = DeepAO().eval()
    h, w = size
    d = torch.rand(2, 1, h, w) + 0.5
    y = m(d, torch.randn(2, 3, h, w), torch.ones(2))
    assert y.shape == (2, 1, h, w) and torch.all((y >= 0) & (y <= 1))


def test_receptive_radius_is_where_inputs_reach_an_output():
    """The positive-weight measurement equals the reach of a randomly initialised network (its
    gradient is non-zero exactly there: LeakyReLU and the sigmoid output never zero one; the
    clamp output would, outside [0, 1]); each level reaches
    further; a prior does not change it."""
    torch.manual_seed(0)
    for widths in ([2, 4], [4, 8, 16, 32]):
        cfg = UNetConfig(widths=widths, output="sigmoid")
        net = DeepAO(cfg).double().eval()
        x = torch.randn(1, 4, 2 * cfg.multiple, 16 * cfg.multiple, dtype=torch.float64,
                        requires_grad=True)
        cx = x.shape[-1] // 2
        net.forward_features(x)[0, 0, cfg.multiple, cx].backward()
        cols = torch.nonzero(x.grad[0].abs().sum(dim=(0, 1)) > 0).flatten()
        reach = max(cx - cols.min().item(), cols.max().item() - cx)
        assert receptive_radius(cfg) == reach
    radii = [receptive_radius(UNetConfig(widths=[4 * 2 ** k for k in range(n)]))
             for n in range(2, 7)]
    assert radii == sorted(radii) and len(set(radii)) == len(radii)
    assert receptive_radius(UNetConfig(prior={"method": "vbao", "preset": "low"})) == \
        receptive_radius(UNetConfig())


def test_head_contraction_is_the_1x1_conv():
    from deepao.training.model import conv1x1
    torch.manual_seed(0)
    for c_in, c_out in ((2, 1), (8, 3)):
        conv = torch.nn.Conv2d(c_in, c_out, 1)
        x = torch.randn(3, c_in, 9, 7)
        torch.testing.assert_close(conv1x1(x, conv), conv(x), atol=1e-6, rtol=1e-6)


def test_background_is_one_and_nan_sanitised():
    m = DeepAO().eval()
    d = torch.rand(1, 1, 20, 20) + 0.5
    d[..., :5, :] = 0
    d[..., 10, 10] = float("nan")
    n = torch.randn(1, 3, 20, 20)
    n[..., 3, 3] = float("inf")
    y = m(d, n, torch.ones(1))
    assert torch.all(y[..., :5, :] == 1) and y[..., 10, 10] == 1 and torch.isfinite(y).all()


def test_scale_invariance():
    torch.manual_seed(1)
    m = DeepAO().eval()
    d = torch.rand(1, 1, 32, 32) + 0.5
    n = torch.randn(1, 3, 32, 32)
    a = m(d, n, torch.tensor([0.3]))
    b = m(d * 1000, n, torch.tensor([300.0]))
    torch.testing.assert_close(a, b, atol=1e-6, rtol=0)


def test_config_variants_need_no_code_change():
    m = DeepAO(UNetConfig(widths=(8, 16, 32), slope=0.2))
    y = m(torch.rand(1, 1, 24, 40) + 1, torch.randn(1, 3, 24, 40), torch.ones(1))
    assert y.shape == (1, 1, 24, 40) and m.cfg.multiple == 8
    m = DeepAO(UNetConfig(up_widths=(32, 16, 8, 4)))
    assert [c.out_channels for c in m.up] == [32, 16, 8, 4] and m.n_parameters() == 33941
    assert UNetConfig.from_dict(m.cfg.to_dict()) == m.cfg
    assert "up_widths" not in UNetConfig().to_dict()       # old config files stay identical
    with pytest.raises(ValueError, match="up_widths"):
        UNetConfig(up_widths=(4, 2))


def test_log_depth_encoding():
    """``depth_encoding="log"``: the depth feature is log2(d/R) clamped to [1/clamp, clamp]
    and scaled (background and padding at the far end); still scale-free; linear configs
    keep their files."""
    from deepao.training.model import normalise_inputs
    cfg = UNetConfig(depth_encoding="log")
    d = torch.tensor([0.001, 0.5, 2.0, 8.0, 1e6, 0.0]).reshape(1, 1, 1, 6)
    x, mask = normalise_inputs(d, torch.ones(1, 3, 1, 6), torch.tensor([2.0]), cfg)
    want = [-5.0, -2.0, 0.0, 2.0, 5.0, 5.0]       # log2 of d/R clamped to [1/32, 32]
    torch.testing.assert_close(x[0, 0, 0], torch.tensor(want) * 0.25)
    assert mask[0, 0, 0].tolist() == [True] * 5 + [False]
    m = DeepAO(cfg).eval()
    dd, n = torch.rand(1, 1, 20, 28) + 0.5, torch.randn(1, 3, 20, 28)   # padded to 32×32
    torch.testing.assert_close(m(dd, n, torch.tensor([0.3])),
                               m(dd * 1000, n, torch.tensor([300.0])), atol=1e-6, rtol=0)
    xp, _ = m.features(dd, n, torch.tensor([0.3]))
    assert (xp[0, 0, 20:] == 5.0 * 0.25).all() and (xp[0, 0, :, 28:] == 5.0 * 0.25).all()
    assert UNetConfig.from_dict(cfg.to_dict()) == cfg
    assert "depth_encoding" not in UNetConfig().to_dict()   # old config files stay identical
    with pytest.raises(ValueError, match="depth_encoding"):
        UNetConfig(depth_encoding="sqrt")


def test_crop_candidates_keep_the_most_occluded_window():
    """Per-pair crops: the kept window is the most occluded of the drawn candidates, and
    depth, normal and AO are cut from the same window (then flipped/turned together)."""
    n_pairs, size, crop, k = 6, 40, 16, 5
    ps = PairSet.__new__(PairSet)
    yy, xx = np.mgrid[:size, :size]
    code = (yy * 1000 + xx).astype(np.float64)        # identifies a pixel's position
    ps.depth = np.stack([code[None] + i * 1e5 for i in range(n_pairs)])
    ps.normal = np.concatenate([np.zeros((n_pairs, 2, size, size)), ps.depth], 1)
    ps.ao = 1.0 - ps.depth / 1e7
    ps.radius = np.ones(n_pairs, np.float32)
    ps.prior = ps.depth / 1e8                          # a prior moves with its pair
    idx = np.arange(n_pairs)
    d, n, a, _, pr = ps.batch(idx, np.random.default_rng(3), crop, candidates=k)
    assert np.allclose(pr.numpy() * 1e8, d.numpy(), rtol=1e-12, atol=0) and pr.shape == a.shape
    d, n, a = d.numpy(), n.numpy(), a.numpy()
    draw = np.random.default_rng(3)
    ys = draw.integers(0, size - crop + 1, (n_pairs, k))
    xs = draw.integers(0, size - crop + 1, (n_pairs, k))
    for j in range(n_pairs):
        occ = [(1 - ps.ao[j, 0, y:y + crop, x:x + crop]).sum() for y, x in zip(ys[j], xs[j])]
        best = int(np.argmax(occ))
        corner = d[j, 0].min() - j * 1e5                # the window's top-left pixel code
        assert corner == ys[j, best] * 1000 + xs[j, best]
        assert np.array_equal(n[j, 2], d[j, 0]) and np.allclose(1 - a[j, 0], d[j, 0] / 1e7)
    # one candidate: the old behaviour, one window for the whole batch
    ps.prior = None
    d1, *rest = ps.batch(idx, np.random.default_rng(3), crop)
    assert rest[-1] is None
    corners = d1.numpy().reshape(n_pairs, -1).min(1) - idx * 1e5
    assert len(set(corners)) == 1


def test_flip_negates_matching_normal_component(rng):
    d = rng.random((1, 1, 4, 5))
    n = rng.normal(size=(1, 3, 4, 5))
    a = rng.random((1, 1, 4, 5))
    d2, n2, a2 = flip(d, n, a, horizontal=True)
    assert np.allclose(n2[0, 0], -n[0, 0, :, ::-1]) and np.allclose(n2[0, 1], n[0, 1, :, ::-1])
    d3, n3, _ = flip(d, n, a, horizontal=False)
    assert np.allclose(n3[0, 1], -n[0, 1, ::-1]) and np.allclose(n3[0, 0], n[0, 0, ::-1])
    assert np.allclose(d2, d[..., ::-1]) and np.allclose(n3[0, 2], n[0, 2, ::-1])
    # four quarter turns are the identity
    r = (d, n, a)
    for _ in range(4):
        r = rot90(*r, 1)
    assert all(np.allclose(x, y) for x, y in zip(r, (d, n, a)))


def test_ssim_matches_definition():
    x = torch.rand(1, 1, 32, 32, dtype=torch.float64)
    assert abs(float(ssim(x, x)) - 1) < 1e-12
    m = image_metrics(np.zeros((16, 16)), np.full((16, 16), 0.5))
    assert abs(m["rmse"] - 0.5) < 1e-12 and abs(m["mae"] - 0.5) < 1e-12
    m = image_metrics(np.r_[np.zeros(128), np.ones(128)].reshape(16, 16), np.zeros((16, 16)))
    assert abs(m["rmse"] - np.sqrt(0.5)) < 1e-9 and abs(m["mae"] - 0.5) < 1e-9  # RMSE ≠ MAE


def test_noise_aware_ssim_estimates_the_clean_score():
    """A target with known per-pixel noise: SSIM to it is far below SSIM to the clean target,
    and taking the noise's variance out of the target's (``y_noise``) brings it back close;
    no noise (a zero map) changes nothing, and the loss uses the AO(1 − AO) model."""
    from deepao.training.metrics import gt_noise_variance, ssim_loss
    g = torch.Generator().manual_seed(0)
    yy, xx = torch.meshgrid(torch.linspace(0, 1, 96), torch.linspace(0, 1, 96), indexing="ij")
    clean = (0.55 + 0.3 * torch.sin(6 * xx) * torch.cos(4 * yy))[None, None].repeat(4, 1, 1, 1)
    pred = clean + 0.01 * torch.randn(clean.shape, generator=g)
    k = 5.6e-3
    var = gt_noise_variance(clean, k)
    noisy = clean + var.sqrt() * torch.randn(clean.shape, generator=g)
    truth = float(ssim(pred, clean).mean())
    raw = float(ssim(pred, noisy).mean())
    fixed = float(ssim(pred, noisy, gt_noise_variance(noisy, k)).mean())
    assert truth - raw > 0.3              # the noise costs a lot of SSIM ...
    assert abs(fixed - truth) < 0.015     # ... and the correction wins most of it back
    assert torch.equal(ssim(pred, noisy, torch.zeros_like(noisy)), ssim(pred, noisy))
    assert float(gt_noise_variance(torch.tensor([0.0, 0.5, 1.0]), 0.1).max()) == \
        pytest.approx(0.025)
    assert float(ssim_loss(pred, noisy, gt_noise=k)) == pytest.approx(1 - fixed, rel=1e-5)
    assert float(ssim_loss(pred, noisy)) == pytest.approx(1 - raw, rel=1e-5)
    for bad in (-1e-3, float("nan"), True):
        with pytest.raises(InputError, match="gt_noise"):
            TrainConfig(gt_noise=bad).checked()


def test_train_checkpoint_resume_eval(tiny_data, tmp_path):
    run = tmp_path / "run"
    cfg = TrainConfig(epochs=2, batch=4, crop=None, seed=3)
    train(tiny_data, run, cfg, progress=False)
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [r["epoch"] for r in rows] == ["1", "2"]
    assert (run / "curve.png").is_file() and (run / "best.pt").is_file()
    with pytest.raises(Exception, match="--resume"):
        train(tiny_data, run, cfg, progress=False)
    cfg3 = TrainConfig(epochs=3, batch=4, crop=None, seed=3)
    train(tiny_data, run, cfg3, resume=True, progress=False)
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [r["epoch"] for r in rows] == ["1", "2", "3"]
    # resuming gives the same result as an uninterrupted run
    ref = tmp_path / "ref"
    train(tiny_data, ref, cfg3, progress=False)
    a = torch.load(run / "checkpoint.pt", weights_only=True)["model"]
    b = torch.load(ref / "checkpoint.pt", weights_only=True)["model"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=1e-6, rtol=1e-5)
    from deepao.training.evaluate import evaluate
    r = evaluate(load_model(run / "best.pt"), tiny_data, "val", tmp_path / "ev", ceiling_pairs=1,
                 progress=False)
    assert set(r["overall"]) >= {"ssim", "rmse", "mae", "psnr", "gt_vs_gt_ssim"}
    assert all(np.isfinite(v) for v in r["overall"].values())
    assert (tmp_path / "ev" / "eval.png").is_file()
    assert "visible_only" not in r and "depth_buffer_only" not in r    # only when asked for


def test_eval_visible_geometry_ceiling(tiny_data):
    """--visible-pairs traces the views again against only the triangles they show, with
    the GT's rays and seed: never darker than the GT, so its hidden share is in [0, 1]."""
    from deepao.training.evaluate import evaluate, format_table
    model = DeepAO().eval()
    r = evaluate(model, tiny_data, "val", None, ceiling_pairs=0, visible_pairs=2,
                 progress=False)
    vis = r["visible_only"]
    assert vis and all(0.0 <= v["hidden_share"] <= 1.0 and 0.0 < v["ssim"] <= 1.0 and
                       v["rays"] > 0 for v in vis.values())
    assert 0.0 < r["overall"]["visible_only_ssim"] <= 1.0
    assert "visible-only SSIM" in format_table(r)
    with pytest.raises(InputError, match="--visible-pairs -1"):
        evaluate(model, tiny_data, "val", None, visible_pairs=-1, progress=False)


def test_eval_depth_buffer_reference(tiny_data):
    """--depth-buffer-pairs traces the views again against only their depth buffer's
    surface, with the GT's rays and seed, beside the model's scores."""
    from deepao.training.evaluate import evaluate, format_table
    model = DeepAO().eval()
    r = evaluate(model, tiny_data, "val", None, ceiling_pairs=0, depth_buffer_pairs=2,
                 progress=False)
    ref = r["depth_buffer_only"]
    assert ref and all(0.0 < v["ssim"] <= 1.0 and v["rays"] > 0 and v["break_ratio"] == 1.1
                       and v["hidden_share"] <= 1.0 for v in ref.values())
    assert 0.0 < r["overall"]["depth_buffer_only_ssim"] <= 1.0
    assert "visible_only" not in r
    assert "depth-buffer-only SSIM" in format_table(r)
    with pytest.raises(InputError, match="--depth-buffer-pairs -2"):
        evaluate(model, tiny_data, "val", None, depth_buffer_pairs=-2, progress=False)


def test_l2_term_and_fine_tune_from_a_model(tiny_data, tmp_path):
    from deepao.training.metrics import ssim_loss
    p, t = torch.rand(2, 1, 24, 24), torch.rand(2, 1, 24, 24)
    base = 1 - float(ssim(p, t).mean())
    assert float(ssim_loss(p, t, 0.5, 3.0)) == pytest.approx(
        base + 0.5 * float((p - t).abs().mean()) + 3.0 * float(((p - t) ** 2).mean()), rel=1e-6)
    with pytest.raises(InputError, match="l2_weight"):
        TrainConfig(l2_weight=-1.0).checked()
    src = tmp_path / "src"
    train(tiny_data, src, TrainConfig(epochs=1, batch=4, crop=None, seed=5), progress=False)
    # a fine-tune starts from the init model's weights, not the seed's: at a vanishing lr
    # its convs stay the init's (another seed's fresh start differs)
    ft = TrainConfig(epochs=1, batch=4, crop=None, seed=9, lr=1e-12, l2_weight=2.0,
                     init=str(src / "best.pt"))
    train(tiny_data, tmp_path / "ft", ft, progress=False)
    a = load_model(src / "best.pt").state_dict()
    b = torch.load(tmp_path / "ft" / "checkpoint.pt", weights_only=True)["model"]
    fresh = DeepAO(UNetConfig()).state_dict()
    convs = [k for k in a if k.endswith("weight") and a[k].dim() == 4]
    assert convs and all(torch.allclose(a[k], b[k], atol=1e-9) for k in convs)
    assert not any(torch.allclose(fresh[k], b[k]) for k in convs)
    assert json.loads((tmp_path / "ft" / "config.json").read_text())["init"] == ft.init
    # a model of another architecture, or no file: a clear error, and no run folder left
    other = TrainConfig(epochs=1, batch=4, crop=None, init=str(src / "best.pt"),
                        model=UNetConfig(widths=(4, 8)).to_dict())
    for cfg, msg in ((other, "differs from the run's"),
                     (TrainConfig(init=str(tmp_path / "none.pt")), "does not exist")):
        with pytest.raises(InputError, match=msg):
            train(tiny_data, tmp_path / "bad", cfg, progress=False)
        assert not (tmp_path / "bad").exists()


def test_init_may_swap_the_prior_spec_only(tmp_path):
    """A prior model fine-tunes from one with another classical prior (the same weights, a
    new input); any other difference in the model config is refused."""
    from deepao.training.model import save_model
    from deepao.training.train import _init_weights
    gtao = UNetConfig(prior={"method": "gtao", "preset": "low"})
    save_model(tmp_path / "g.pt", DeepAO(gtao))
    vbao = UNetConfig(prior={"method": "vbao", "preset": "low"}).to_dict()
    sd = _init_weights(TrainConfig(init=str(tmp_path / "g.pt"), model=vbao))
    DeepAO(UNetConfig.from_dict(vbao)).load_state_dict(sd)        # loads as is
    for model, msg in ((UNetConfig().to_dict(), "differs"),
                       (dict(vbao, widths=[4, 8, 16, 16]), "narrower"),
                       (dict(vbao, widths=[4, 8, 16, 32, 64, 64]), "same levels"),
                       (dict(vbao, widths=[4, 8, 16, 32, 16]), "at least 32 wide"),
                       (dict(vbao, widths=[8, 8, 16, 32, 64]), "keeps the init's widths"),
                       (dict(vbao, slope=0.2), "differs")):
        with pytest.raises(InputError, match=msg):
            _init_weights(TrainConfig(init=str(tmp_path / "g.pt"), model=model))


@pytest.mark.parametrize("prior", [None, {"method": "gtao", "preset": "low"}])
def test_init_from_a_narrower_model_computes_the_same(tmp_path, prior):
    """A wider model (wider levels, the same number) starts from a narrower one's weights
    with the same output, and its new channels do learn: a function-preserving widening."""
    from deepao.training.model import save_model
    from deepao.training.train import _init_weights
    torch.manual_seed(3)
    narrow = DeepAO(UNetConfig(widths=(4, 8, 16), up_widths=(16, 4, 2), prior=prior))
    with torch.no_grad():           # BatchNorm statistics and affine terms away from 0 / 1
        for bn in narrow.bn:
            bn.running_mean.uniform_(-0.5, 0.5), bn.running_var.uniform_(0.5, 2.0)
            bn.weight.uniform_(0.5, 1.5), bn.bias.uniform_(-0.3, 0.3)
    save_model(tmp_path / "n.pt", narrow)
    wide_cfg = UNetConfig(widths=(8, 8, 32), up_widths=(32, 8, 4), prior=prior)
    wide = DeepAO(wide_cfg)
    wide.load_state_dict(_init_weights(TrainConfig(init=str(tmp_path / "n.pt"),
                                                   model=wide_cfg.to_dict())))
    narrow.eval(), wide.eval()
    d = torch.rand(2, 1, 24, 40) * 4 + 0.5
    n = torch.nn.functional.normalize(torch.randn(2, 3, 24, 40), dim=1)
    r = torch.tensor([1.0, 0.6])
    p = None if prior is None else torch.rand(2, 1, 24, 40)
    with torch.no_grad():
        a, b = narrow(d, n, r, p), wide(d, n, r, p)
    assert (a - b).abs().max() < 1e-6 and a.std() > 1e-3
    # the new channels are read with zero weight but get gradients there, so they learn
    wide.train()
    wide(d, n, r, p).mean().backward()
    assert wide.up[0].weight.grad[:16].abs().sum() > 0      # the old outputs' weights
    assert wide.down[2].weight[16:].abs().sum() > 0          # new channels' fresh inputs
    assert wide.up[0].weight.grad[:, 32 + 16:].abs().sum() > 0   # reading the new skip lanes


@pytest.mark.parametrize("prior", [None, {"method": "gtao", "preset": "low"}])
def test_init_from_a_shallower_model_computes_nearly_the_same(tmp_path, tiny_data, prior):
    """A model with one more, coarser level starts from the shallower one's weights: the same
    output where the bottleneck is not negative (exactly in eval mode, to a batch's
    statistics in training mode), and the new level learns. The trainer sets the new
    BatchNorm from training crops, on its own generator."""
    from deepao.training.model import deepened_state, save_model
    from deepao.training.train import _init_weights
    torch.manual_seed(4)
    cfg = UNetConfig(widths=(4, 8, 16), up_widths=(16, 4, 2), prior=prior)
    src = DeepAO(cfg)
    with torch.no_grad():           # a non-negative bottleneck: the copy is exact there
        src.down[2].bias.fill_(3.0)
        src.head.weight.uniform_(-1.0, 1.0)     # an output that varies
        for bn in src.bn:
            bn.running_mean.uniform_(-0.5, 0.5), bn.running_var.uniform_(0.5, 2.0)
            bn.weight.uniform_(0.5, 1.5), bn.bias.uniform_(-0.3, 0.3)
    src.eval()
    deep_cfg = UNetConfig(widths=(4, 8, 16, 24), up_widths=(20, 16, 4, 2), prior=prior)
    d = torch.rand(3, 1, 32, 48) * 4 + 0.5
    n = torch.nn.functional.normalize(torch.randn(3, 3, 32, 48), dim=1)
    r = torch.tensor([1.0, 0.6, 0.8])
    p = None if prior is None else torch.rand(3, 1, 32, 48)
    deep = DeepAO(deep_cfg)
    deep.load_state_dict(deepened_state(src, deep_cfg, src.features(d, n, r, p)[0]))
    deep.eval()
    with torch.no_grad():
        a, b = src(d, n, r, p), deep(d, n, r, p)
        assert (a - b).abs().max() < 1e-5 and a.std() > 1e-3
        # in training mode every BatchNorm reads this batch's statistics, the new one too,
        # which were the population's
        src.train(), deep.train()
        assert (deep(d, n, r, p) - src(d, n, r, p)).abs().max() < 1e-5
    deep(d, n, r, p).mean().backward()
    assert deep.up[0].weight.grad[:16, :24].abs().sum() > 0     # reading the coarser level
    assert deep.up[1].weight.grad[:, 16:20].abs().sum() > 0     # reading the new up lanes
    assert deep.down[3].weight[16:].abs().sum() > 0             # new channels' fresh inputs
    # the trainer's path: from a model file, its BatchNorm set from 64 training crops
    save_model(tmp_path / "s.pt", src)
    tc = TrainConfig(init=str(tmp_path / "s.pt"), model=deep_cfg.to_dict(), crop=16)
    ts = PairSet(tiny_data, "train", progress=False, prior=deep_cfg.prior)
    sd = _init_weights(tc, ts)
    assert not torch.equal(sd["bn.0.running_mean"][:16], torch.zeros(16))
    assert torch.equal(sd["bn.0.running_mean"], _init_weights(tc, ts)["bn.0.running_mean"])
    assert torch.equal(sd["up.1.weight"][:, :16], src.state_dict()["up.0.weight"][:, :16])


def test_footprint_ref_scales_radii_and_is_recorded(tiny_data, tmp_path):
    from deepao.engine.footprint import FOOTPRINT_EXPONENT, train_focal_px
    from deepao.model_export.export import frozen_from_torch
    f = train_focal_px(ds.load_manifest(tiny_data)["recipe"])
    plain = PairSet(tiny_data, "train", progress=False)
    half = PairSet(tiny_data, "train", progress=False, footprint_ref_px=f / 2)
    np.testing.assert_allclose(half.radius, plain.radius * 2 ** FOOTPRINT_EXPONENT, rtol=1e-6)
    run = tmp_path / "run"
    train(tiny_data, run, TrainConfig(epochs=1, batch=4, crop=None, footprint_ref_px=f / 2),
          progress=False)
    assert load_model(run / "best.pt").train_focal_px == f / 2      # not the recipe's f
    assert frozen_from_torch(run / "best.pt").train_focal_px == f / 2
    with pytest.raises(InputError, match="footprint_ref_px"):
        TrainConfig(footprint_ref_px=0.0).checked()


def test_lr_schedule_cosine_and_resume(tiny_data, tmp_path):
    cfg = TrainConfig(epochs=4, batch=4, crop=None, seed=1, lr=1e-3, lr_min=1e-5,
                      lr_schedule="cosine")
    assert cfg.lr_at(0) == 1e-3 and abs(cfg.lr_at(4) - 1e-5) < 1e-15
    assert abs(cfg.lr_at(2) - (1e-5 + (1e-3 - 1e-5) / 2)) < 1e-15
    assert all(cfg.lr_at(e) > cfg.lr_at(e + 1) for e in range(4))
    assert TrainConfig(epochs=4).lr_at(3) == 1e-4              # the paper's constant default
    for bad, msg in (({"lr_schedule": "step"}, "lr_schedule 'step'"),
                     ({"lr": 1e-4, "lr_min": 1e-3}, "lr_min <= lr")):
        with pytest.raises(InputError, match=msg):
            TrainConfig(**bad).checked()
        f = tmp_path / "bad.json"
        f.write_text(json.dumps(bad))
        with pytest.raises(InputError, match="bad.json"):
            TrainConfig.load(f)
    # interrupted after 2 of 4 epochs and resumed == uninterrupted, and the optimiser ran
    # at the scheduled rate of the last epoch
    run, ref = tmp_path / "run", tmp_path / "ref"
    train(tiny_data, run, TrainConfig(**{**cfg.__dict__, "max_minutes": 1e-9}), progress=False)
    assert len(list(csv.DictReader(open(run / "metrics.csv")))) == 1
    train(tiny_data, run, cfg, resume=True, progress=False)
    train(tiny_data, ref, cfg, progress=False)
    a = torch.load(run / "checkpoint.pt", weights_only=True)
    b = torch.load(ref / "checkpoint.pt", weights_only=True)
    assert a["epoch"] == b["epoch"] == 4
    assert a["optimizer"]["param_groups"][0]["lr"] == pytest.approx(cfg.lr_at(3), rel=1e-12)
    for k in a["model"]:
        torch.testing.assert_close(a["model"][k], b["model"][k], atol=1e-6, rtol=1e-5)


def test_export_infer_cli_all_backends(tiny_data, tmp_path, capsys):
    from deepao.cli import main
    from deepao.engine import exr
    run = tmp_path / "run"
    train(tiny_data, run, TrainConfig(epochs=1, batch=4, crop=None), progress=False)
    assert main(["export", str(run), "--out", str(tmp_path / "m.deepao")]) == 0
    m = ds.load_manifest(tiny_data)
    pair = m["pairs"][0]
    outs = {}
    for backend in ("torch", "compute", "fragment", "auto"):
        model = str(run) if backend == "torch" else str(tmp_path / "m.deepao")
        out = tmp_path / backend / "ao.exr"
        assert main(["infer", "--model", model, "--gbuffer", str(tiny_data / pair["path"]),
                     "--radius", str(pair["radius"]), "--backend", backend,
                     "--out", str(out)]) == 0
        outs[backend] = exr.read_ao(out)
    for b in ("compute", "fragment", "auto"):
        assert np.abs(outs[b] - outs["torch"]).max() <= 1e-4, b
    # the model file records its training focal length; with --camera of another focal
    # length every backend gives the network R·(f / f_train)^e
    from deepao.engine.camera import Camera
    from deepao.engine.footprint import FOOTPRINT_EXPONENT, train_focal_px
    from deepao.engine import format as fmt
    from deepao.training.infer import run_torch
    f_train = train_focal_px(m["recipe"])
    assert f_train and fmt.load(tmp_path / "m.deepao").train_focal_px == f_train
    assert load_model(run / "best.pt").train_focal_px == f_train
    cam = Camera.of_pair(pair)
    cam.fov_y /= 2
    cam.save(tmp_path / "narrow.json")
    capsys.readouterr()
    for backend in ("torch", "compute", "fragment"):
        model = str(run) if backend == "torch" else str(tmp_path / "m.deepao")
        out = tmp_path / backend / "narrow.exr"
        assert main(["infer", "--model", model, "--gbuffer", str(tiny_data / pair["path"]),
                     "--radius", str(pair["radius"]), "--camera", str(tmp_path / "narrow.json"),
                     "--backend", backend, "--out", str(out)]) == 0
        assert "radius for the network" in capsys.readouterr().out
        outs[backend + "_narrow"] = exr.read_ao(out)
    d, n = exr.read_gbuffer(tiny_data / pair["path"])
    want = run_torch(load_model(run / "best.pt"), d, n,
                     pair["radius"] * (cam.focal_px / f_train) ** FOOTPRINT_EXPONENT)
    for b in ("torch", "compute", "fragment"):
        assert np.abs(outs[b + "_narrow"] - want).max() <= 1e-4, b
    assert np.abs(outs["torch_narrow"] - outs["torch"]).max() > 1e-3
    assert main(["infer", "--model", str(tmp_path / "m.deepao"), "--gbuffer",
                 str(tiny_data / pair["path"]), "--radius", "-1", "--out",
                 str(tmp_path / "x.exr")]) == 2
    assert "--radius must be > 0" in capsys.readouterr().err


def test_bench_footprint_compensation_report(tiny_data, tmp_path):
    from deepao.bench_footprint import bench_footprint, narrowed
    from deepao.engine.camera import Camera
    cam = Camera(fov_y=50.0, width=32, height=24)
    assert narrowed(cam, 2.0).focal_px == pytest.approx(2 * cam.focal_px, rel=1e-12)
    run = tmp_path / "run"
    train(tiny_data, run, TrainConfig(epochs=1, batch=4, crop=None), progress=False)
    out = tmp_path / "fp"
    r = bench_footprint(tiny_data, out, model=run / "best.pt", ratios=(1.0, 2.0),
                        exponents=(0.0, 0.5), views=2, rays=8, progress=False)
    assert {(t["ratio"], t["method"]) for t in r["rows"]} == {
        (q, k) for q in (1.0, 2.0) for k in ("deepao e=0", "deepao e=0.5", "gtao medium",
                                             "hbao medium")}
    by = {(t["ratio"], t["method"]): t for t in r["rows"]}
    # at the training focal length the exponent changes nothing; at twice it, it does
    assert by[1.0, "deepao e=0"]["ssim"] == by[1.0, "deepao e=0.5"]["ssim"]
    assert by[2.0, "deepao e=0"]["rmse"] != by[2.0, "deepao e=0.5"]["rmse"]
    assert all(0 <= t["ssim"] <= 1 and t["rmse"] >= 0 for t in r["rows"])
    for f in ("report.md", "footprint.json", "footprint.png"):
        assert (out / f).is_file()
    # a model without a recorded training focal length has nothing to measure
    from deepao.training.model import save_model
    save_model(tmp_path / "bare.pt", load_model(run / "best.pt"))
    with pytest.raises(InputError, match="training focal length is not recorded"):
        bench_footprint(tiny_data, out, model=tmp_path / "bare.pt", views=1, rays=4,
                        progress=False)


def test_bench_accuracy_views_cover_every_scene():
    from deepao.bench_accuracy import spread_over_scenes
    pairs = [{"scene": s, "camera": c, "frame": f} for s in "ab" for c in range(2)
             for f in range(3)]
    got = spread_over_scenes(pairs, 8)
    assert [(p["scene"], p["camera"], p["frame"]) for p in got] == \
        [(s, c, f) for s in "ab" for c, f in ((0, 0), (0, 1), (0, 2), (1, 0))]
    assert {p["scene"] for p in spread_over_scenes(pairs, 1)} == {"a", "b"}
    assert len(spread_over_scenes(pairs, 100)) == 12


def test_bench_accuracy_quick(tiny_data, tmp_path):
    import json
    import math
    from deepao.bench_accuracy import bench_accuracy
    run = tmp_path / "run"
    train(tiny_data, run, TrainConfig(epochs=1, batch=4, crop=None), progress=False)
    narrow = tmp_path / "narrow"          # a width variant, as a second trained model
    train(tiny_data, narrow, TrainConfig(model={"widths": [2, 4]}, epochs=1, batch=4, crop=None),
          progress=False)
    out = tmp_path / "acc"
    bench_accuracy(tiny_data, out, quick=True, model=str(run / "best.pt"), progress=False,
                   variants=[str(narrow / "best.pt")])
    for f in ("report.md", "pareto.png", "ratios.json", "grid.png", "accuracy.json",
              "figure.png"):
        assert (out / f).is_file(), f
    rep = json.loads((out / "accuracy.json").read_text())
    assert "timed in turn on each view (interleaved)" in (out / "report.md").read_text()
    if "llvmpipe" in rep["renderer"]:      # the times' threads, beside the renderer
        assert f"llvmpipe threads: {rep['rasteriser_threads']}" in \
            (out / "report.md").read_text()
    methods = {v["method"] for v in rep["points"].values()}
    assert {"deepao", "gtao", "hbao", "ssao", "crytek", "raytrace"} <= methods
    settings = {v["setting"] for v in rep["points"].values() if v["method"] == "deepao"}
    assert {"compute fp32 unfused", "compute fp32 half-res"} <= settings
    assert any("widths 2-4" in s for s in settings), settings
    assert any(s.startswith("compute fp32 [narrow: ") for s in settings), settings
    # no ray-traced rows when asked for none (half a run's time); a bad count is refused
    bench_accuracy(tiny_data, tmp_path / "norays", quick=True, model=str(run / "best.pt"),
                   progress=False, rays=())
    pts = json.loads((tmp_path / "norays" / "accuracy.json").read_text())["points"].values()
    assert pts and not any(v["method"] == "raytrace" for v in pts)
    with pytest.raises(InputError, match="--rays 8 0"):
        bench_accuracy(tiny_data, tmp_path / "bad", quick=True, progress=False, rays=(8, 0))
    # two variants with one label would be one point: refused before anything runs
    with pytest.raises(InputError, match="same label"):
        bench_accuracy(tiny_data, tmp_path / "dup", quick=True, progress=False,
                       variants=[str(narrow / "best.pt"), str(narrow / "best.pt")])
    for v in rep["points"].values():
        assert all(math.isfinite(v[k]) for k in ("ssim", "rmse", "mae", "psnr", "ms"))
        assert v["gl_ms"] is None or math.isfinite(v["gl_ms"])
    assert rep["pareto_front"] and json.loads((out / "ratios.json").read_text())
    # the variant table: one row per network, its numbers read from the report
    from deepao.bench_accuracy import variant_table
    nets = {v["network"]["file"]: v for v in rep["points"].values() if "network" in v}
    assert set(nets) == {str(run / "best.pt"), str(narrow / "best.pt")}
    table = variant_table([out])
    rows = [r for r in table.splitlines() if r.startswith("| widths")]
    assert len(rows) == 2
    for v in nets.values():
        row = next(r for r in rows if v["network"]["file"] in r)
        assert f"{v['ssim']:.4f} / {v['rmse']:.4f}" in row and f"{v['ms']:.1f}" in row
        assert f"{v['network']['params']:,}" in row
    # two runs on one split: each pair of columns names its run's folder
    head = variant_table([out, tmp_path / "norays"]).splitlines()[0]
    assert f", `{out.name}`)" in head and ", `norays`)" in head
    assert "`" not in table.splitlines()[0]
    with pytest.raises(InputError, match="no accuracy.json"):
        variant_table([tmp_path])


@pytest.mark.parametrize("matmul_max_side", [512, 0])    # band-matrix filter / convolutions
def test_numpy_and_torch_ssim_agree(rng, monkeypatch, matmul_max_side):
    from deepao.engine.metrics import ssim as np_ssim
    from deepao.training import metrics
    monkeypatch.setattr(metrics, "MATMUL_MAX_SIDE", matmul_max_side)
    a = rng.random((37, 41))
    b = np.clip(a + rng.normal(0, 0.1, a.shape), 0, 1)
    x = torch.from_numpy(a)[None, None].requires_grad_()
    t = ssim(x, torch.from_numpy(b)[None, None])[0]
    assert abs(np_ssim(a, b) - float(t.detach())) < 1e-10
    # the gradient (what training sees) against finite differences
    (g,) = torch.autograd.grad(t, x)
    e = np.zeros_like(a)
    e[18, 20] = 1e-6
    fd = (np_ssim(a + e, b) - np_ssim(a - e, b)) / 2e-6
    assert abs(float(g[0, 0, 18, 20]) - fd) < 1e-6 * max(1.0, abs(fd))


def test_calibrate_fits_every_preset(tiny_data, tmp_path, capsys):
    import json
    from deepao.cli import main
    from deepao.engine.ao_settings import PRESET_STEP_POWER
    out = tmp_path / "cal.json"
    # a file from before per-method provenance: its other methods keep their dataset
    out.write_text(json.dumps({"dataset": "older", "pairs": 9, "scenes": ["a"],
                               "gtao": {"low": {"radius_scale": 2.0, "power": 1.0,
                                                "train_ssim": 0.5, "train_rmse": 0.1}}}))
    assert main(["calibrate", "--data", str(tiny_data), "--pairs", "2", "--methods", "ssao",
                 "vbao", "--out", str(out)]) == 0
    cal = json.loads(out.read_text())
    assert set(cal["ssao"]) == set(cal["vbao"]) == {"low", "medium", "high"}
    name = json.loads((tiny_data / "manifest.json").read_text())["recipe"]["name"]
    for meth in ("ssao", "vbao"):
        for pre, v in cal[meth].items():
            assert v["calibrated_on"] == pre and 0 <= v["train_ssim"] <= 1 and v["power"] > 0
            assert v["dataset"] == name
            # a method that spreads its taps records the spread it was fitted with
            assert v.get("step_power") == (PRESET_STEP_POWER if meth == "vbao" else None)
            assert v.get("tap_plane") == (True if meth == "vbao" else None)
    assert cal["gtao"]["low"]["dataset"] == "older" and cal["gtao"]["low"]["radius_scale"] == 2
    assert cal["datasets"] == {"older": {"pairs": 9, "scenes": ["a"]},
                               name: {"pairs": 2, "scenes": cal["datasets"][name]["scenes"]}}
    printed = capsys.readouterr().out
    assert f"| ssao | high | {name} |" in printed and "| gtao | low | older |" in printed
    assert f" | spread {PRESET_STEP_POWER}, on the slice | " in printed
    assert "| 2.0 | 1.0 | spread 1.0 | 0.5000 |" in printed
    assert main(["calibrate", "--data", str(tiny_data), "--methods", "vxao",
                 "--out", str(out)]) == 2
    assert "unknown method" in capsys.readouterr().err


def test_compact_cache_holds_the_same_pairs(tiny_data):
    """The training split's float16 memory-mapped cache: made once, then mapped; the same
    pairs as a plain load to float16 rounding (depth exactly)."""
    plain = PairSet(tiny_data, "train", progress=False)
    a = PairSet(tiny_data, "train", progress=False, compact=True)
    b = PairSet(tiny_data, "train", progress=False, compact=True)     # from the cache
    assert isinstance(b.depth, np.memmap) and len(list((tiny_data / ".cache").glob("*.npy"))) == 3
    for x in (a, b):
        assert x.normal.dtype == np.float16 and np.array_equal(x.depth, plain.depth)
        np.testing.assert_allclose(x.normal, plain.normal, atol=1e-3, rtol=0)
        np.testing.assert_allclose(x.ao, plain.ao, atol=5e-4, rtol=0)
    d, n, ao, r, _ = b.batch(np.arange(3))
    assert d.dtype == n.dtype == ao.dtype == torch.float32


def test_compact_cache_removes_what_a_killed_run_left(tiny_data):
    """A run killed while filling the cache (no ``finally`` runs) leaves its temporary files;
    the next run, under the cache's lock, removes those of its own cache and builds it; another
    cache's temporaries (a live run may be filling it) stay."""
    from deepao.engine.atomic import atomic_path
    PairSet(tiny_data, "train", progress=False, compact=True)
    cache = tiny_data / ".cache"
    (done,) = [f for f in cache.glob("train-*.json") if "-prior-" not in f.name]
    done.unlink()                       # as if the run had died before finishing
    left = []
    for f in sorted(cache.glob(f"{done.stem}.*.npy")):
        t = atomic_path(f).with_name(atomic_path(f).name.replace(f"tmp{os.getpid()}",
                                                                  "tmp99999"))
        t.write_bytes(b"half-written")
        left.append(t)
    other = cache / ".train-0123456789abcdef.depth.tmp99999.npy"
    other.write_bytes(b"another cache's")
    b = PairSet(tiny_data, "train", progress=False, compact=True)
    assert len(left) == 3 and not any(t.exists() for t in left)
    assert other.exists() and done.is_file()
    assert isinstance(b.depth, np.memmap) and b.depth.shape[0] == len(b)
    other.unlink()


def test_compact_prior_is_rendered_once_and_cached(tiny_data, monkeypatch):
    """A prior model's training prior (compact): rendered once into DATA/.cache, then mapped by
    later runs without a GL pass; the same values as an uncached render to float16 rounding
    (of the prior, and of the compact normals it is rendered from: with the presets' taps on
    the slice's line a grazing tap moves with the normal, ~2e-3 at a few texels); another spec
    is another cache."""
    import deepao.engine.prior_pass as prior_pass
    spec = {"method": "gtao", "preset": "low"}
    plain = PairSet(tiny_data, "train", progress=False, prior=spec)
    a = PairSet(tiny_data, "train", progress=False, prior=spec, compact=True)

    class NoRender:
        def __init__(self, *a, **k):
            raise AssertionError("the cached prior was rendered again")
    monkeypatch.setattr(prior_pass, "PriorRenderer", NoRender)
    b = PairSet(tiny_data, "train", progress=False, prior=spec, compact=True)
    assert isinstance(b.prior, np.memmap) and b.prior.dtype == np.float16
    for x in (a, b):
        err = np.abs(x.prior.astype(np.float32) - plain.prior)
        assert err.max() <= 5e-3 and err.mean() <= 2.5e-4 and (err > 5e-4).mean() < 1e-3, \
            (err.max(), err.mean())
    with pytest.raises(AssertionError, match="rendered again"):
        PairSet(tiny_data, "train", progress=False, prior=dict(spec, preset="medium"),
                compact=True)


def test_a_bad_dataset_writes_no_run_folder(tiny_data, tmp_path, capsys):
    """`deepao train` with a --data that is no dataset, or one without validation pairs,
    fails in one line before it writes the run folder, so the corrected command then runs
    (a config.json left behind would refuse it as "already holds a run")."""
    from deepao.cli import main
    run = tmp_path / "run"
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({"epochs": 1, "batch": 4, "crop": None}))
    assert main(["train", "--data", str(tmp_path / "none"), "--out", str(run),
                 "--config", str(cfg)]) == 2
    assert "no manifest.json" in capsys.readouterr().err and not run.exists()
    no_val = tmp_path / "no_val"
    no_val.mkdir()
    m = json.loads((tiny_data / "manifest.json").read_text())
    m["pairs"] = [q for q in m["pairs"] if q["split"] != "val"]
    (no_val / "manifest.json").write_text(json.dumps(m))
    assert main(["train", "--data", str(no_val), "--out", str(run), "--config", str(cfg)]) == 2
    assert "lists no val pairs" in capsys.readouterr().err and not run.exists()
    assert main(["train", "--data", str(tiny_data), "--out", str(run), "--config", str(cfg)]) == 0
    assert (run / "metrics.csv").is_file()


def test_cli_resume_with_only_a_time_limit(tiny_data, tmp_path, capsys):
    """`deepao train --resume --out RUN --max-minutes M` continues the run's own config."""
    from deepao.cli import main
    import json as _json
    run = tmp_path / "run"
    cfg = tmp_path / "c.json"
    cfg.write_text(_json.dumps({"epochs": 1, "batch": 4, "crop": None, "seed": 2}))
    assert main(["train", "--data", str(tiny_data), "--out", str(run), "--config", str(cfg)]) == 0
    assert main(["train", "--data", str(tiny_data), "--out", str(run), "--resume",
                 "--epochs", "2", "--max-minutes", "30"]) == 0
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [r["epoch"] for r in rows] == ["1", "2"]
    assert _json.loads((run / "config.json").read_text())["max_minutes"] == 30


def test_turn_is_the_augmentation_and_unturn_takes_it_back():
    """data.turn moves tensors as the arrays' flip and rot90 do (normals turned with them) for
    each of the square's 8 symmetries, and unturn brings an image back."""
    from deepao.training.data import turn, unturn
    rng = np.random.default_rng(0)
    d, n, a = rng.random((2, 1, 5, 7)), rng.standard_normal((2, 3, 5, 7)), rng.random((2, 1, 5, 7))
    seen = set()
    for t in range(8):
        dn, nn_, an = (d, n, a) if t < 4 else flip(d, n, a, horizontal=True)
        dn, nn_, an = rot90(dn, nn_, an, t % 4)
        dt, nt, at = turn(*(torch.from_numpy(x) for x in (d, n, a)), t)
        for want, got in ((dn, dt), (nn_, nt), (an, at)):
            np.testing.assert_array_equal(got.numpy(), want)
        np.testing.assert_array_equal(unturn(at, t).numpy(), a)
        seen.add(at.numpy().tobytes())
        assert turn(torch.from_numpy(d), torch.from_numpy(n), None, t)[2] is None
    assert len(seen) == 8
    with pytest.raises(ValueError, match="0..7"):
        turn(torch.from_numpy(d), torch.from_numpy(n), None, 8)


def test_consistency_weight_trains_and_is_checked(tiny_data, tmp_path):
    """consistency_weight > 0 trains (each step two predictions, one of a turned batch) and
    moves the weights otherwise than the same run without it; bad values are refused."""
    for bad in (-1.0, float("nan"), True):
        with pytest.raises(InputError, match="consistency_weight"):
            TrainConfig(consistency_weight=bad).checked()
    runs = {}
    for w in (0.0, 5.0):
        cfg = TrainConfig(epochs=1, batch=4, crop=None, seed=3, consistency_weight=w)
        res = train(tiny_data, tmp_path / f"w{w:g}", cfg, progress=False)
        assert np.isfinite(res["last"]["train_loss"])
        runs[w] = torch.load(tmp_path / f"w{w:g}" / "checkpoint.pt", weights_only=True)["model"]
    assert json.loads((tmp_path / "w5" / "config.json").read_text())["consistency_weight"] == 5.0
    assert any(not torch.equal(runs[0.0][k], runs[5.0][k]) for k in runs[0.0]
               if runs[0.0][k].is_floating_point())


def test_train_turns_two_trains_and_is_checked(tiny_data, tmp_path):
    """turns = 2 trains and validates the mean of the view's and its mirror's AO (what the
    runtime shows with AOSettings.turns = 2): the validation score is the two-turn model's,
    the weights move otherwise than one turn's; bad values are refused."""
    from deepao.training.train import validate
    from deepao.training.data import PairSet
    for bad in (0, 3, True, 1.5):
        with pytest.raises(InputError, match="turns must be 1 or 2"):
            TrainConfig(turns=bad).checked()
    with pytest.raises(InputError, match="cannot be combined"):
        TrainConfig(turns=2, consistency_weight=1.0).checked()
    runs = {}
    for t in (1, 2):
        cfg = TrainConfig(epochs=1, batch=4, crop=None, seed=3, turns=t)
        res = train(tiny_data, tmp_path / f"t{t}", cfg, progress=False)
        runs[t] = torch.load(tmp_path / f"t{t}" / "checkpoint.pt", weights_only=True)["model"]
        model = load_model(tmp_path / f"t{t}" / "best.pt")
        v = validate(model, PairSet(tiny_data, "val", progress=False), turns=t)
        assert res["last"]["val_ssim"] == pytest.approx(v["ssim"], abs=1e-6)
    assert any(not torch.equal(runs[1][k], runs[2][k]) for k in runs[1]
               if runs[1][k].is_floating_point())


def test_infer_and_eval_two_turns(tiny_data, tmp_path, capsys):
    """deepao infer --turns 2 gives the torch reference's two-turn AO on every backend (and
    another AO than one turn); deepao eval --turns 2 scores that AO."""
    from deepao.cli import main
    from deepao.engine import exr
    from deepao.training.evaluate import evaluate
    from deepao.training.infer import run_torch
    run = tmp_path / "run"
    train(tiny_data, run, TrainConfig(epochs=1, batch=4, crop=None), progress=False)
    assert main(["export", str(run), "--out", str(tmp_path / "m.deepao")]) == 0
    pair = ds.load_manifest(tiny_data)["pairs"][0]
    d, n = exr.read_gbuffer(tiny_data / pair["path"])
    model = load_model(run / "best.pt")
    want = run_torch(model, d, n, pair["radius"], turns=2)
    assert np.abs(want - run_torch(model, d, n, pair["radius"])).max() > 1e-4
    for backend in ("torch", "compute", "fragment"):
        out = tmp_path / backend / "ao.exr"
        m = str(run) if backend == "torch" else str(tmp_path / "m.deepao")
        assert main(["infer", "--model", m, "--gbuffer", str(tiny_data / pair["path"]),
                     "--radius", str(pair["radius"]), "--backend", backend, "--turns", "2",
                     "--out", str(out)]) == 0
        assert "2 turns" in capsys.readouterr().out
        assert np.abs(exr.read_ao(out) - want).max() <= 1e-4, backend
    one = evaluate(model, tiny_data, "val", None, ceiling_pairs=0, progress=False)
    two = evaluate(model, tiny_data, "val", None, ceiling_pairs=0, progress=False, turns=2)
    assert two["turns"] == 2 and one["turns"] == 1
    assert two["overall"]["ssim"] != one["overall"]["ssim"]
    with pytest.raises(InputError, match="--turns must be 1 or 2"):
        evaluate(model, tiny_data, "val", None, ceiling_pairs=0, progress=False, turns=3)
    assert main(["eval", "--model", str(run / "best.pt"), "--data", str(tiny_data),
                 "--turns", "2", "--ceiling-pairs", "0", "--out", str(tmp_path / "ev")]) == 0
    assert "the network in 2 turns" in capsys.readouterr().out
    assert json.loads((tmp_path / "ev" / "eval.json").read_text())["turns"] == 2
