"""The CPU peak the inference benchmark compares against: FMA width by microarchitecture."""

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
    for passes in frames.values():
        t = {g: sum(p.ms(g) for p in passes) for g in GPUS}
        assert 0 < t["H100 PCIe"] < t["RTX 2060"]
        assert all(p.ms(g, worst=True) >= p.ms(g) for p in passes for g in GPUS)
    lo, hi = (classical_costs("gtao", k, 64, 64)[0].flops for k in ("low", "high"))
    assert hi > 4 * lo                                     # 8×12 vs 2×6 taps per side
    assert main(["bench", "inference", "--gpu-model", "--res", "640x360"]) == 0
    out = capsys.readouterr().out
    assert "t = Σ_passes max(FLOPs / peak, bytes / bandwidth)" in out and "640x360" in out
