"""The AO pass's settings: the methods, their quality presets, the calibration file and the
:class:`AOSettings` dataclass — plain data shared by the pass (:mod:`.ao_pass`), the classical
prior spec (:mod:`.prior`) and the calibration tool, with no GL code.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from .errors import InputError
from .footprint import FOOTPRINT_EXPONENT

METHODS = ("deepao", "gtao", "hbao", "ssao", "crytek", "vbao")
PRESETS = {
    "ssao": {"low": {"SAMPLES": 8}, "medium": {"SAMPLES": 16}, "high": {"SAMPLES": 32}},
    "crytek": {"low": {"SAMPLES": 8}, "medium": {"SAMPLES": 16}, "high": {"SAMPLES": 32}},
    "hbao": {"low": {"DIRECTIONS": 4, "STEPS": 4}, "medium": {"DIRECTIONS": 8, "STEPS": 6},
             "high": {"DIRECTIONS": 16, "STEPS": 8}},
    "gtao": {"low": {"SLICES": 2, "STEPS": 6}, "medium": {"SLICES": 4, "STEPS": 8},
             "high": {"SLICES": 8, "STEPS": 12}},
    # visibility bitmasks (Therrien et al. 2023): GTAO's slices, 32 sectors per slice
    "vbao": {"low": {"SLICES": 2, "STEPS": 6}, "medium": {"SLICES": 3, "STEPS": 8},
             "high": {"SLICES": 6, "STEPS": 12}},
}
DENOISED = ("gtao", "vbao")        # methods followed by the depth-aware spatial denoise
# methods that march STEPS taps per direction: ``AOSettings.steps`` can set another count
STEPPED = tuple(m for m, p in PRESETS.items() if all("STEPS" in v for v in p.values()))
MAX_STEPS = 64
# methods that march their taps through glsl/ao_common.glsl's march_texel: ``AOSettings.step_power``
# spreads those taps (GTAO's horizon search and VBAO's)
SPREAD = ("gtao", "vbao")
MAX_STEP_POWER = 4.0
# their presets' spread: XeGTAO's default sample distribution power (its taps at f² of the
# radius); ``step_power=1.0`` gives the uniform taps presets had before
PRESET_STEP_POWER = 2.0
# (their presets also move each tap back onto the slice's line, glsl/ao_common.glsl's
# TAP_PLANE, so an open plane reads 1: AOSettings.tap_plane, False as before)
# the denoise's filters: "5x5" (one pass, 25 taps) or "separable" (an x pass and a y pass of
# 5 taps each: ~half the time on llvmpipe, within ~1e-4 of the 5×5 on average)
DENOISE_FILTERS = ("5x5", "separable")
# the denoise's normal weight: each tap's weight × max(n·n', 0)^k, n and n' the pixel's and the
# tap's view-space normals (AOSettings.denoise_normals = k; 0: off, the depth weight alone, as
# XeGTAO's denoise). A power of two, taken by squarings (glsl/ao_denoise.glsl)
DENOISE_NORMAL_POWERS = (0, 1, 2, 4, 8, 16, 32, 64)
# the separable denoise's reach: 2r + 1 taps an axis, the Gaussian's σ = (r + 1) / 2 px
# (AOSettings.denoise_radius = r; 2: 5 taps and σ 1.5, XeGTAO's). A wider one averages more of
# a cheap method's noise; with the normal weight it still keeps to one surface
DENOISE_RADII = (2, 3, 4, 5)
CALIBRATION_FILE = Path(__file__).resolve().parent / "calibration.json"


@functools.lru_cache(maxsize=1)
def calibration() -> dict:
    """Calibrated (radius_scale, power) per method and preset; 1.0 where not calibrated.

    Read once per process (it is consulted every frame)."""
    if CALIBRATION_FILE.is_file():
        return json.loads(CALIBRATION_FILE.read_text())
    return {}


@dataclass
class AOSettings:
    method: str = "deepao"
    radius: float = 1.0
    preset: str = "medium"
    steps: int | None = None            # gtao/vbao/hbao: march steps per direction (None: preset's)
    # gtao/vbao: tap s of STEPS at ((s − 1 + jitter) / STEPS)^step_power of the way from one
    # texel out to R, denser near the centre (XeGTAO's distribution); None: the presets'
    # (PRESET_STEP_POWER); 1.0: uniform taps, (s − 1 + jitter) · R / STEPS
    step_power: float | None = None
    # gtao/vbao: each tap moved from its texel's centre back onto the slice's line, along the
    # plane through it parallel to the shading point's (an open plane then reads 1, not 2-5 %
    # occluded); None: the presets' (on), False: off
    tap_plane: bool | None = None
    radius_scale: float | None = None   # None: calibrated default
    power: float | None = None          # None: calibrated default
    bias: float = 0.02                  # ssao depth bias, fraction of R
    angle_bias: float = 0.1             # hbao: sin of the angle bias above the tangent plane
    falloff: float = 0.3                # gtao/vbao fade range, fraction of R
    thickness: float = 0.5              # vbao: assumed surface thickness, fraction of R
    denoise: bool = True                # gtao/vbao spatial denoise
    denoise_sharpness: float = 0.05
    denoise_filter: str = "5x5"         # gtao/vbao: "5x5" or "separable" (DENOISE_FILTERS)
    denoise_normals: int = 0            # gtao/vbao: the denoise's normal weight power k (0: off)
    denoise_radius: int = 2             # gtao/vbao separable denoise: 2r + 1 taps an axis
    backend: str = "auto"               # deepao: auto | compute | fragment
    fp16: bool = False
    fused: bool = True                  # deepao: False runs the unfused reference chain
    kernel: str = "auto"                # deepao compute: 3×3 conv kernel (auto = lerp)
    # texture | image | auto: how passes read their inputs (NeuralAO's compute passes; the
    # classical passes' depth and denoise input with GL >= 4.2); auto: images on CPU
    # rasterisers, textures on GPUs. The same values either way
    reads: str = "auto"
    resolution: float = 1.0             # 1.0, or 0.5: AO at half size, depth-aware upsampled
    footprint_exponent: float = FOOTPRINT_EXPONENT  # deepao: R·(f/f_train)^this (0: off)
    # deepao: 2 also runs the network on the view mirrored left to right and returns the mean
    # of the two AOs (more accurate on every metric, the network's cost twice); 1: once
    turns: int = 1
    depth_mode: str = "linear"          # linear | hardware
    reversed_z: bool = False
    flip_y: bool = True                 # host textures in GL layout (row 0 at the bottom)
    normal_space: str = "view"          # view | world (rotated into view space: render(view=V))


def calibrated(s: AOSettings, key: str) -> float:
    """``s.radius_scale`` or ``s.power``: as set, else the calibrated value of its method and
    preset (1.0 where not calibrated)."""
    v = getattr(s, key)
    if v is not None:
        return float(v)
    return float(calibration().get(s.method, {}).get(s.preset, {}).get(key, 1.0))


def classical_uniforms(s: AOSettings) -> dict:
    """The constant uniforms of a classical method's AO pass (``glsl/ao_<method>.glsl``) for
    settings ``s``: one definition for the AO pass and the shader packs. ``u_radius`` is
    R × :func:`calibrated` radius scale, set per frame."""
    return {"u_power": calibrated(s, "power"), "u_bias": s.bias, "u_falloff": s.falloff,
            "u_angle_bias": s.angle_bias, "u_thickness": s.thickness}


@dataclass(frozen=True)
class ClassicalPass:
    """One pass of a classical method: its shader file, defines and constant uniforms. The AO
    pass reads depth and normals and has ``radius_scale`` (``u_radius`` = R × it); the
    denoise (``radius_scale`` None) reads the pass before it (``u_ao``): its AO and depth,
    packed in an RG texture (that pass is :attr:`packed`)."""
    shader: str
    defines: dict = field(default_factory=dict)
    uniforms: dict = field(default_factory=dict)
    radius_scale: float | None = None

    @property
    def denoise(self) -> bool:
        return self.radius_scale is None

    @property
    def packed(self) -> bool:
        """Whether the pass writes (AO, depth) into an RG target (``PACK_DEPTH``: a denoise
        reads it) rather than AO alone; with ``PACK_NORMAL`` (a denoise with a normal weight
        reads it) (AO, depth, the octahedral view-space normal) into an RGBA target."""
        return "PACK_DEPTH" in self.defines

    @property
    def components(self) -> int:
        """The channels of the pass's target: 4 with ``PACK_NORMAL``, 2 with ``PACK_DEPTH``,
        else 1 (AO)."""
        return 4 if "PACK_NORMAL" in self.defines else 2 if self.packed else 1

    @property
    def tag(self) -> str:
        """What the pass is, for target and pack pass names: ``"denoise"``, ``"denoise_x"``
        / ``"denoise_y"`` (a separable denoise's passes) or ``"ao"``."""
        if not self.denoise:
            return "ao"
        axis = self.defines.get("DENOISE_AXIS")
        return "denoise" if axis is None else f"denoise_{'xy'[axis]}"


def check_steps(method: str, steps, where: str = "steps") -> None:
    """InputError unless ``steps`` is None or a march step count for ``method`` (one of
    :data:`STEPPED`), an int in 1 … :data:`MAX_STEPS`."""
    if steps is None:
        return
    if method not in STEPPED:
        raise InputError(f"{where}={steps!r}: applies to {', '.join(STEPPED)} only, not "
                         f"{method} (leave it None)")
    if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= MAX_STEPS:
        raise InputError(f"{where} must be an integer in 1..{MAX_STEPS} (None: the preset's), "
                         f"got {steps!r}")


def check_step_power(method: str, power, where: str = "step_power") -> None:
    """InputError unless ``power`` is None or a tap spread for ``method`` (one of
    :data:`SPREAD`): a finite number in (0, :data:`MAX_STEP_POWER`]."""
    if power is None:
        return
    if method not in SPREAD:
        raise InputError(f"{where}={power!r}: applies to {', '.join(SPREAD)} only, not "
                         f"{method} (leave it None)")
    if isinstance(power, bool) or not isinstance(power, (int, float)) or \
            not math.isfinite(power) or not 0 < power <= MAX_STEP_POWER:
        raise InputError(f"{where} must be a number in (0, {MAX_STEP_POWER:g}] (1: uniform "
                         f"taps), got {power!r}")


def check_denoise_normals(k, where: str = "denoise_normals") -> None:
    """InputError unless ``k`` is one of :data:`DENOISE_NORMAL_POWERS`."""
    if isinstance(k, bool) or k not in DENOISE_NORMAL_POWERS or int(k) != k:
        raise InputError(f"{where} must be one of {', '.join(map(str, DENOISE_NORMAL_POWERS))} "
                         f"(the power of the normals' cosine in the denoise's weight; 0: off), "
                         f"got {k!r}")


TURNS = (1, 2)


def check_turns(turns, where: str = "turns") -> None:
    """InputError unless ``turns`` is one of :data:`TURNS` (how many ways the network sees a
    view: as it is, and 2: also mirrored left to right, the mean of both)."""
    if isinstance(turns, bool) or turns not in TURNS:
        raise InputError(f"{where} must be 1 or 2 (2: the network also on the mirror image, "
                         f"the mean of both), got {turns!r}")


def check_denoise_radius(r, denoise_filter: str = "separable",
                         where: str = "denoise_radius") -> None:
    """InputError unless ``r`` is one of :data:`DENOISE_RADII`, and 2 unless the denoise is
    the separable one (the 5×5 filter is what its name says)."""
    if isinstance(r, bool) or r not in DENOISE_RADII or int(r) != r:
        raise InputError(f"{where} must be one of {', '.join(map(str, DENOISE_RADII))} (2r + 1 "
                         f"taps an axis of the separable denoise), got {r!r}")
    if r != 2 and denoise_filter != "separable":
        raise InputError(f"{where}={r}: needs denoise_filter \"separable\" (the "
                         f"{denoise_filter!r} filter has radius 2)")


def check_tap_plane(method: str, on, where: str = "tap_plane") -> None:
    """InputError unless ``on`` is None or a bool, and False (or None) for a method that does
    not march its taps through ``march_point`` (:data:`SPREAD`)."""
    if on is None:
        return
    if not isinstance(on, bool):
        raise InputError(f"{where} must be true or false (None: the presets'), got {on!r}")
    if on and method not in SPREAD:
        raise InputError(f"{where}=True: applies to {', '.join(SPREAD)} only, not {method}")


def tap_plane(s: AOSettings) -> bool:
    """Whether settings ``s`` move their taps onto the slice's line: ``s.tap_plane``, else
    on for a method that marches slices (:data:`SPREAD`), as the presets do."""
    if s.tap_plane is not None:
        return bool(s.tap_plane)
    return s.method in SPREAD


def step_power(s: AOSettings) -> float:
    """The tap spread settings ``s`` march with: ``s.step_power``, else the presets'
    (:data:`PRESET_STEP_POWER`) for a method that spreads its taps (:data:`SPREAD`); 1.0
    (uniform taps) for the others."""
    if s.step_power is not None:
        return float(s.step_power)
    return PRESET_STEP_POWER if s.method in SPREAD else 1.0


def classical_passes(s: AOSettings) -> list:
    """The passes of classical method ``s.method`` with settings ``s``, in order: one
    description for the AO pass (:mod:`.ao_pass`) and the shader packs' prior passes. Each
    denoise pass reads the pass before it."""
    defines = dict(PRESETS[s.method][s.preset])
    if s.steps is not None:
        defines["STEPS"] = int(s.steps)
    spread = step_power(s)
    if spread != 1.0:                            # 1.0: the uniform taps, no define
        defines["STEP_POWER"] = spread
        halves = 2.0 * spread
        if halves == round(halves):             # 0.5, 1, 1.5 … 4: no pow (ao_common.glsl)
            defines["STEP_POWER_HALVES"] = int(halves)
    if tap_plane(s):
        defines["TAP_PLANE"] = 1
    denoised = s.method in DENOISED and s.denoise
    # the denoise reads each tap's AO and depth in one fetch (PACK_DEPTH), and its normal
    # too where it weighs normals (PACK_NORMAL)
    pack = {"PACK_DEPTH": 1}
    dn = {}
    if s.denoise_normals:
        pack["PACK_NORMAL"] = 1
        dn = {"DENOISE_NORMAL_SQUARINGS": int(s.denoise_normals).bit_length() - 1}
    if s.denoise_radius != 2:
        dn["DENOISE_RADIUS"] = int(s.denoise_radius)
    if denoised:
        defines.update(pack)
    first = ClassicalPass(f"ao_{s.method}.glsl", defines, classical_uniforms(s),
                          calibrated(s, "radius_scale"))
    if not denoised:
        return [first]
    u = {"u_sharpness": float(s.denoise_sharpness)}
    if s.denoise_filter == "separable":     # the x pass hands (AO, depth) on to the y pass
        return [first] + [ClassicalPass("ao_denoise.glsl", dict(
            {"DENOISE_AXIS": a}, **dn, **(pack if a == 0 else {})), u) for a in (0, 1)]
    return [first, ClassicalPass("ao_denoise.glsl", dn, u)]
