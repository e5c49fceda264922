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
