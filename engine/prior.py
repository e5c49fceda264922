"""A classical AO prior for the network: a model can take one classical method's AO (e.g.
calibrated GTAO ``low``) as a fifth input and add it at its head (a learned residual), so the
network learns the corrections to a cheap classical estimate instead of AO from scratch.

A prior is described by a *spec*, a dict of the classical method's settings (the fields of
:data:`SPEC_KEYS`; ``resolution: 0.5`` renders it at half the network's resolution on a 2×2
downsample and upsamples it depth-aware, as the AO pass does for a classical method: a
quarter of the prior's cost; ``denoise_filter: "separable"`` denoises in an x and a y pass of 5
taps instead of one of 5×5; ``steps: 4`` marches that many steps per direction instead of the
preset's, for GTAO, VBAO and HBAO; ``step_power: 1.5`` spreads a GTAO or VBAO prior's taps
as ((s − 1 + jitter) / steps)^1.5 of the radius, denser near the centre, instead of
uniformly; ``tap_plane: true`` moves them from their texels' centres back onto the slice's
line; ``denoise_normals: 8`` weighs the denoise's taps by their normals' cosine to the pixel's
to the 8th power as well as by depth, so that it does not blur across creases;
``denoise_radius: 3`` widens the separable denoise to 7 taps an axis, σ 2 px, from 5 and 1.5).
:func:`resolve` fills in every field — the calibrated radius scale and power of
that method and preset included, and then the taps they were fitted with — so a model
records the exact prior it was trained with and later calibration or preset changes cannot
alter it. Every path computes the
prior with the same GL pass (:class:`deepao.engine.prior_pass.PriorRenderer` for arrays, the AO
pass itself for textures), from the world radius R as given (the footprint rule scales only the
network's own radius input). This module is the spec only (plain data, no GL), so the runtime,
the model graph and the trainer can read it without importing the AO pass.
"""

from __future__ import annotations

import math

from .ao_settings import (DENOISE_FILTERS, DENOISE_NORMAL_POWERS, DENOISE_RADII, PRESETS,
                          AOSettings, calibration, check_denoise_radius, check_step_power,
                          check_steps, check_tap_plane)
from .errors import InputError

CLASSICAL = ("gtao", "hbao", "ssao", "crytek", "vbao")
# spec field -> type; "radius_scale"/"power" default to the calibrated values
SPEC_KEYS = {"method": str, "preset": str, "radius_scale": float, "power": float,
             "bias": float, "angle_bias": float, "falloff": float, "denoise": bool,
             "denoise_sharpness": float, "denoise_filter": str, "thickness": float,
             "resolution": float, "steps": int, "step_power": float, "tap_plane": bool,
             "denoise_normals": int, "denoise_radius": int}
# fields only some methods have (others' specs stay as they were before these existed)
METHOD_KEYS = {"thickness": ("vbao",)}
POSITIVE = ("radius_scale", "power", "thickness")
# optional fields -> (default, allowed values): recorded only where they differ from the default,
# so a spec written before the field existed resolves to what it was
OPTIONAL = {"resolution": (1.0, (1.0, 0.5)), "denoise_filter": ("5x5", DENOISE_FILTERS),
            "denoise_normals": (0, DENOISE_NORMAL_POWERS), "denoise_radius": (2, DENOISE_RADII)}
# "steps": march steps per direction for a method that marches (ao_settings.STEPPED), recorded
# only where it differs from its preset's (None: the preset's)
# "step_power": the spread of a GTAO or VBAO prior's taps (ao_settings.SPREAD), recorded only
# where it is not 1 (uniform taps). A spec that takes its radius scale and power from the
# calibration takes the spread they were fitted with too (calibration.json's "step_power",
# uniform where it has none); a spec with either of its own and no step_power (every resolved
# spec from before the field existed) has uniform taps, not the presets' spread. "tap_plane"
# (taps moved onto the slice's line, ao_settings.AOSettings.tap_plane) likewise: recorded only
# where on; the calibrated preset's (calibration.json's "tap_plane") where the scale and power
# are, else off


def with_defaults(spec: dict) -> dict:
    """A resolved spec with its :data:`OPTIONAL` fields, ``steps``, ``step_power`` and
    ``tap_plane`` filled in: every setting of the prior's pass as :class:`AOSettings` fields, so none is taken
    from the settings it is applied over (the AO pass's own) or from the presets."""
    return {**{k: d for k, (d, _) in OPTIONAL.items()}, "steps": None, "step_power": 1.0,
            "tap_plane": False, **spec}


def resolve(spec, where: str = "prior") -> dict:
    """Every field of a prior spec (``{"method": "gtao", "preset": "low"}`` at least), with the
    calibrated radius scale and power where the spec leaves them out. Raises InputError naming
    ``where`` and the field at fault."""
    if not isinstance(spec, dict):
        raise InputError(f"{where}: expected a dict like {{\"method\": \"gtao\", \"preset\": "
                         f"\"low\"}}, got {type(spec).__name__}")
    unknown = set(spec) - set(SPEC_KEYS)
    if unknown:
        raise InputError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}; expected "
                         f"{', '.join(SPEC_KEYS)}")
    method = spec.get("method")
    if method not in CLASSICAL:
        raise InputError(f"{where}: method={method!r}: expected one of {', '.join(CLASSICAL)}")
    preset = spec.get("preset", "medium")
    if preset not in PRESETS[method]:
        raise InputError(f"{where}: preset={preset!r}: expected one of "
                         f"{', '.join(PRESETS[method])}")
    defaults = AOSettings()
    cal = calibration().get(method, {}).get(preset, {})
    out = {"method": method, "preset": preset}
    for key, kind in SPEC_KEYS.items():
        if key in out:
            continue
        if key == "steps":
            v = spec.get(key)
            check_steps(method, v, f"{where}: steps")
            if v is not None and v != PRESETS[method][preset].get("STEPS"):
                out[key] = int(v)
            continue
        if key in ("step_power", "tap_plane"):
            v = spec.get(key)
            if v is None and "radius_scale" not in spec and "power" not in spec:
                v = cal.get(key)       # the calibrated preset's, as its scale and power
            if key == "step_power":
                check_step_power(method, v, f"{where}: step_power")
                if v is not None and v != 1.0:
                    out[key] = float(v)
            else:
                check_tap_plane(method, v, f"{where}: tap_plane")
                if v:
                    out[key] = True
            continue
        if key in OPTIONAL:
            default, allowed = OPTIONAL[key]
            v = spec.get(key, default)
            if isinstance(v, bool) or isinstance(v, str) != isinstance(default, str) \
                    or v not in allowed:
                raise InputError(f"{where}: {key} must be one of "
                                 f"{', '.join(map(str, allowed))}, got {v!r}")
            if v != default:
                out[key] = kind(v)
            continue
        if method not in METHOD_KEYS.get(key, (method,)):
            if key in spec:
                raise InputError(f"{where}: {key} applies to {', '.join(METHOD_KEYS[key])} "
                                 f"only, not {method}")
            continue
        if key in spec:
            v = spec[key]
        elif key in ("radius_scale", "power"):
            v = cal.get(key, 1.0)
        else:
            v = getattr(defaults, key)
        if kind is bool:
            if not isinstance(v, bool):
                raise InputError(f"{where}: {key} must be true or false, got {v!r}")
        elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v < 0 or (key in POSITIVE and v <= 0):
            raise InputError(f"{where}: {key} must be a finite number "
                             f"{'> 0' if key in POSITIVE else '>= 0'}, got {v!r}")
        out[key] = kind(v)
    check_denoise_radius(out.get("denoise_radius", 2), out.get("denoise_filter", "5x5"),
                         f"{where}: denoise_radius")
    return out


def options(spec: dict, half: str = "at half resolution") -> list:
    """A resolved spec's settings beyond its method, preset, scale and power, in words, where
    set: two priors of one preset that differ in these are two different inputs."""
    out = []
    if spec.get("steps") is not None:
        out.append(f"{spec['steps']} steps")
    if spec.get("step_power") is not None:
        out.append(f"taps spread ^{spec['step_power']:g}")
    if spec.get("tap_plane"):
        out.append("taps on the slice")
    if spec.get("resolution", 1.0) != 1.0:
        out.append(half)
    if spec.get("denoise_filter", "5x5") != "5x5":
        out.append("separable denoise")
    if spec.get("denoise_normals", 0):
        out.append(f"denoise weighing normals ^{spec['denoise_normals']}")
    if spec.get("denoise_radius", 2) != 2:
        out.append(f"denoise radius {spec['denoise_radius']}")
    return out


def describe(spec: dict) -> str:
    return f"{spec['method']} {spec['preset']} (radius scale {spec['radius_scale']:.3g}, " \
           f"power {spec['power']:.3g}{''.join(', ' + o for o in options(spec))})"


def check_given(spec: dict | None, given: bool, hint: str = "pass prior=") -> None:
    """InputError unless a prior is given exactly when the model takes one (``spec``)."""
    if spec is not None and not given:
        raise InputError(f"this model takes a classical AO prior ({spec['method']} "
                         f"{spec['preset']}): {hint}")
    if spec is None and given:
        raise InputError("this model takes no prior, but one was passed")
