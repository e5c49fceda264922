"""The CPU peak the inference benchmark compares against: FMA width by microarchitecture."""

import os

import numpy as np
import pytest

from deepao.bench import cpu_peak_gflops, fp32_flop_per_cycle


def test_fma_width_by_microarchitecture():
    avx512 = {"fma", "avx2", "avx512f"}
    assert fp32_flop_per_cycle("AuthenticAMD", 0x19, 0x61, avx512)[0] == 32   # Zen 4: 2×256
    assert fp32_flop_per_cycle("AuthenticAMD", 0x19, 0x21, {"fma"})[0] == 32  # Zen 3
    assert fp32_flop_per_cycle("AuthenticAMD", 0x17, 0x01, {"fma"})[0] == 16  # Zen 1: 2×128
    assert fp32_flop_per_cycle("GenuineIntel", 6, 85, avx512)[0] == 64        # Skylake-SP
    assert fp32_flop_per_cycle("GenuineIntel", 6, 140, avx512)[0] == 32       # Tiger Lake
    assert fp32_flop_per_cycle("GenuineIntel", 6, 60, {"fma", "avx2"})[0] == 32   # Haswell
    assert fp32_flop_per_cycle("GenuineIntel", 6, 42, {"sse2"})[0] == 8


def test_peak_prints_its_formula():
    peak, how = cpu_peak_gflops()
    assert peak > 0 and "cores ×" in how and "GHz ×" in how and "FLOP/cycle" in how


def test_llvmpipe_threads_are_named_beside_the_renderer(monkeypatch):
    """Benchmarks print llvmpipe's rasteriser threads (they set a CPU frame's cost): the
    environment's LP_NUM_THREADS where set, else one per CPU; nothing on another renderer."""
    from deepao.engine.context import ContextInfo
    lp = ContextInfo("egl", "llvmpipe (LLVM 15.0.6, 256 bits)", "4.5 (Core Profile)", "Mesa",
                     450)
    monkeypatch.setenv("LP_NUM_THREADS", "1")
    assert lp.rasteriser_threads == "1 (LP_NUM_THREADS)"
    monkeypatch.delenv("LP_NUM_THREADS")
    assert lp.rasteriser_threads.startswith(f"{os.cpu_count()} (")
    assert "LP_NUM_THREADS" not in str(lp)          # str() names the renderer only
    gpu = ContextInfo("egl", "NVIDIA H100 PCIe/PCIe/SSE2", "4.6.0", "NVIDIA Corporation", 460)
    assert gpu.rasteriser_threads is None


def test_gpu_cost_model(capsys):
    from deepao.bench import network_flops
    from deepao.cli import main
    from deepao.engine.inference.model_file import load_frozen
    from deepao.gpu_model import GPUS, classical_costs, frame_costs, network_costs
    f = load_frozen(None)
    net = network_costs(f, 1920, 1080)
    flops = sum(p.flops for p in net)
    # padded channel lanes: at least the true multiply-adds, not wildly more
    assert network_flops(f, 1920, 1080) <= flops <= 1.5 * network_flops(f, 1920, 1080)
    assert all(p.bytes_read > 0 and p.bytes_written > 0 and p.intensity > 0 for p in net)
    frames = frame_costs(f, 1920, 1080)
    assert {"gtao low", "gtao high", "hbao medium", "ssao low", "crytek high"} <= set(frames)
    # two turns: the prior once, the network's passes twice, a copy and the mean pass
    one, two = frames["deepao (shipped)"], frames["deepao (shipped), 2 turns"]
    assert len(two) == len(one) + len(net) + 2
    assert sum(p.flops for p in two) == pytest.approx(sum(p.flops for p in one) + flops +
                                                      2.0 * 1920 * 1080)
    for passes in frames.values():
        t = {g: sum(p.ms(g) for p in passes) for g in GPUS}
        assert 0 < t["H100 PCIe"] < t["RTX 2060"]
        assert all(p.ms(g, worst=True) >= p.ms(g) for p in passes for g in GPUS)
    lo, hi = (classical_costs("gtao", k, 64, 64)[0].flops for k in ("low", "high"))
    assert hi > 4 * lo                                     # 8×12 vs 2×6 taps per side
    # a half-resolution prior: a quarter of the classical work, plus its down- and upsample
    from deepao.gpu_model import prior_costs
    full = prior_costs({"method": "vbao", "preset": "low"}, 1920, 1080)
    half = prior_costs({"method": "vbao", "preset": "low", "resolution": 0.5}, 1920, 1080)
    assert [p.name for p in full] == ["vbao low", "vbao denoise"]
    assert [p.name for p in half] == ["prior downsample", "vbao low (half res)",
                                      "vbao denoise (half res)", "prior upsample"]
    ratio = sum(p.flops for p in half) / sum(p.flops for p in full)
    assert 0.25 < ratio < 0.3
    # a prior with fewer march steps than its preset's: fewer taps, named by its steps
    four = prior_costs({"method": "vbao", "preset": "low", "steps": 4}, 1920, 1080)
    assert four[0].name == "vbao low, 4 steps" and four[1:] == full[1:]
    assert four[0].flops < full[0].flops
    # a wider separable denoise: 2r + 1 taps an axis, the same AO pass
    sep = {"method": "vbao", "preset": "low", "denoise_filter": "separable"}
    r2, r3 = (prior_costs(dict(sep, denoise_radius=r), 1920, 1080) for r in (2, 3))
    assert r3[0] == r2[0] and all(b.flops > a.flops for a, b in zip(r2[1:], r3[1:]))
    tap = {r: prior_costs(dict(sep, denoise_radius=r), 64, 64)[1].flops for r in (2, 3, 4)}
    assert tap[4] - tap[3] == pytest.approx(tap[3] - tap[2])     # linear in the taps
    assert main(["bench", "inference", "--gpu-model", "--res", "640x360"]) == 0
    out = capsys.readouterr().out
    assert "t = Σ_passes max(FLOPs / peak, bytes / bandwidth)" in out and "640x360" in out
    # both shipped presets' frames; the high one marches its own prior
    assert "| **deepao (shipped)** |" in out and "| **deepao high (shipped)** |" in out
    assert "| deepao high (shipped) | vbao medium, 12 steps |" in out
    # another model is named by its file, not called the shipped one
    from deepao.engine.inference.model_file import SHIPPED, SHIPPED_DIR
    assert main(["bench", "inference", "--gpu-model", "--model",
                 str(SHIPPED_DIR / SHIPPED["high"])]) == 0
    out = capsys.readouterr().out
    assert "| **deepao (high.deepao)** |" in out and "shipped" not in out.split("\n| ssao")[0]


def test_a_variant_label_names_its_prior_settings(tmp_path):
    """bench accuracy's network label names a prior's optional settings (two priors of one
    preset are two different inputs): steps, a tap spread, taps on the slice, half resolution,
    a separable denoise."""
    import torch

    from deepao.bench_accuracy import _network
    from deepao.engine import format as fmt
    from deepao.model_export.freeze import freeze
    from deepao.training.model import DeepAO, UNetConfig
    torch.manual_seed(0)
    spec = {"method": "vbao", "preset": "low", "steps": 4, "denoise_filter": "separable",
            "step_power": 1.5, "tap_plane": True}
    path = tmp_path / "s4" / "model.deepao"
    path.parent.mkdir()
    fmt.save(path, freeze(DeepAO(UNetConfig(prior=spec)).eval()))
    net = _network(path)
    assert net["architecture"] == "widths 4-8-16-32 + vbao low prior (4 steps, taps spread " \
                                  "^1.5, taps on the slice, separable denoise)"
    assert net["label"].startswith("[s4: ")


def test_accuracy_figure_spreads_views_over_scenes_and_labels_tiles():
    """6 rows from 3 scenes (two each, strided), GT + each method present; tiles are labelled
    (their top-left corner is the label box, not the image)."""
    from deepao.bench_accuracy import figure
    rng = np.random.default_rng(0)
    views = []
    for s, scene in enumerate("abc"):
        for k in range(4):
            d = rng.uniform(1, 2, (48, 64)).astype(np.float32)
            gt = rng.uniform(0.3, 1, (48, 64)).astype(np.float32)
            gt[-1, -1] = (10 * s + k) / 255          # which view a row shows
            views.append(({"scene": scene, "frame": k}, d, None, gt))
    preds = {m: [np.clip(v[3] + 0.05, 0, 1) for v in views]
             for m in ("deepao compute fp32", "gtao high")}
    img = figure({}, views, preds)
    assert img.shape == (6 * 48, 3 * 64, 3)            # hbao high is not in the run: left out
    shown = [int(img[48 * r + 47, 63, 0]) for r in range(6)]
    assert shown == [0, 10, 20, 2, 12, 22]              # round robin, strided in each scene
    one_tile = figure({}, views, preds, methods=("gtao high",), n_views=3)
    assert one_tile.shape == (3 * 48, 2 * 64, 3)
    assert np.all(img[2, 2] == 0)                        # the label box


def test_frame_ratios_pair_the_shipped_frame_with_each_yardstick_per_repeat():
    """The ratio is taken per repeat, then summarised: a repeat where the machine ran slow
    moves both frames, so a 2× slower repeat leaves that repeat's ratio unchanged."""
    from deepao.bench import frame_ratios

    def row(name, w, runs):
        return {"backend": f"frame: {name}", "frame": True, "width": w, "height": w,
                "wall_ms_runs": runs}
    rows = [row("deepao (shipped: prior + network)", 8, [10.0, 40.0, 12.0]),
            row("gtao medium", 8, [10.0, 20.0, 24.0]),
            row("gtao high", 8, [20.0, 80.0, 24.0]),
            row("gtao medium", 16, [1.0, 1.0, 1.0]),      # no shipped frame at this size
            {"backend": "torch-cpu", "width": 8, "height": 8, "wall_ms": 1.0}]
    got = {(q["size"], q["over"]): q for q in frame_ratios(rows)}
    assert set(got) == {("8x8", "gtao medium"), ("8x8", "gtao high")}
    med = got[("8x8", "gtao medium")]
    assert (med["median"], med["min"], med["max"], med["repeats"]) == (1.0, 0.5, 2.0, 3)
    assert got[("8x8", "gtao high")]["median"] == 0.5
    # the ratio of the medians would say 12 / 20 = 0.6 here: the pairing is what differs
    assert frame_ratios([r for r in rows if "high" not in r["backend"]])[0]["median"] == 1.0


def test_fma_ceiling_runs_the_shader_it_times():
    """`deepao bench fma`: the FMA shader's first invocation matches its NumPy reference (8
    chains a_j ← a_j·m + 0.5 from a_j = j, summed), and the report names the ceiling (and, on
    a CPU rasteriser, the CPU peak it is compared with); bad sizes are one-line errors."""
    from deepao.bench import FMA_CHAINS, FMA_MULTIPLIER, bench_fma, format_fma
    from deepao.engine.errors import InputError
    r = bench_fma(invocations=256, iterations=16, repeats=1)
    a = np.arange(FMA_CHAINS, dtype=np.float64)
    for _ in range(16):
        a = a * np.float32(FMA_MULTIPLIER) + 0.5
    np.testing.assert_allclose(r["first_output"], np.full(4, a.sum()), rtol=1e-5)
    assert r["gflops"] > 0 and r["gflop"] == pytest.approx(256 * 16 * FMA_CHAINS * 8 / 1e9)
    text = format_fma(r)
    assert "fp32 FMA ceiling" in text
    # the CPU's peak is the yardstick on a CPU rasteriser only (llvmpipe here), not on a GPU
    assert ("% of it" in text) == bool(r["rasteriser_threads"])
    assert "CPU fp32 peak" not in format_fma(dict(r, rasteriser_threads=None))
    with pytest.raises(InputError, match="--iterations must be an integer >= 1"):
        bench_fma(iterations=0)
