"""Pixel-footprint compensation: the radius a network trained at one focal length is given.

A fully convolutional network sees a scene pixel by pixel. Trained on images of focal length
``f_train`` pixels (the default recipe's 256² at 50°: 274.5 px) it has learnt how many pixels
the AO radius R spans at a given depth / R. Run on images of another focal length ``f`` (512² at
50°: 549 px; 1920×1080 at 50°: 1158 px; a half-resolution pass halves it), the radius spans
``f / f_train`` times as many pixels as the network expects. No single rescaling of its input
is exact: giving it R·s matches the pixel spacing for s = f / f_train but shrinks depth
differences by s, so the compromise is s = (f / f_train)^e with 0 < e < 1. Every backend
applies e = ``FOOTPRINT_EXPONENT`` = 0.625 by default (0 turns it off): of e = 0, 0.25, 0.5,
0.625, 0.75, 1 it scored the best mean SSIM − mean RMSE (the classical baselines' calibration
objective) over f / f_train = 0.5, 2 and 4.2 on 18 views of the training scenes
(``deepao bench footprint --split train``; docs/results/footprint_train). At f = f_train
nothing changes.

Models whose training focal length is not recorded (trained on mixed FOVs, or exported before
the field existed) are run with R as given.
"""

from __future__ import annotations

import math

from .camera import focal_length_px
from .errors import InputError

FOOTPRINT_EXPONENT = 0.625


def train_focal_px(recipe: dict | None) -> float | None:
    """Focal length in pixels of a dataset recipe's images, or None if it has no single one
    (a ``fov_range`` recipe, or no recipe)."""
    if not isinstance(recipe, dict) or recipe.get("fov_range") is not None:
        return None
    try:
        res, fov = float(recipe["resolution"]), float(recipe["fov_y"])
    except (KeyError, TypeError, ValueError):
        return None
    if not (res > 0 and 0 < fov < 180):
        return None
    return focal_length_px(res, fov)


def recorded_focal_px(value) -> float | None:
    """A training focal length as a model file records it: a number > 0, else None."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0
    return float(value) if ok else None


def check_exponent(exponent, where: str = "footprint_exponent") -> float:
    if isinstance(exponent, bool) or not isinstance(exponent, (int, float)) \
            or not math.isfinite(exponent) or not 0 <= exponent <= 2:
        raise InputError(f"{where} must be a number in [0, 2] (0: off; default "
                         f"{FOOTPRINT_EXPONENT}), got {exponent!r}")
    return float(exponent)


def net_radius(radius: float, focal_px: float | None, trained_focal_px: float | None,
               exponent: float = FOOTPRINT_EXPONENT) -> float:
    """The radius to give a network trained at ``trained_focal_px`` for an image of
    ``focal_px``: R · (focal_px / trained_focal_px)^exponent; R when either is None. A
    ``focal_px`` that is not a finite number > 0, or an exponent outside [0, 2], is an
    InputError."""
    check_exponent(exponent)
    if focal_px is not None and not (isinstance(focal_px, (int, float)) and
                                     math.isfinite(focal_px) and focal_px > 0):
        raise InputError(f"focal_px must be a finite number > 0 or None, got {focal_px!r}")
    if focal_px is None or not trained_focal_px or not exponent:
        return float(radius)
    return float(radius) * (float(focal_px) / float(trained_focal_px)) ** float(exponent)
