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

Orthographic views have no focal length: a world length spans the same pixels at every depth,
``1 / pixel_size`` per unit (pixel_size = ortho_height / H). The network, trained on perspective
images, is shown the perspective view closest to it: a camera with the training focal length
placed where its pixel spacing equals the orthographic one, at depth z0 = f_train · pixel_size.
It gets R as given and every geometry depth shifted by one offset (depth differences, the
shape, stay exact), so that the view's reference depth — the median geometry depth — lands at
z0, and no surface nearer than z0 / 4 (:func:`ortho_depth_offset`). Models with no recorded
training focal length take the default recipe's (256² at 50°: 274.5 px).
"""

from __future__ import annotations

import math

from .camera import focal_length_px
from .errors import InputError

FOOTPRINT_EXPONENT = 0.625


# the focal length orthographic views assume for models that record none: 256² at 50°
ORTHO_FALLBACK_FOCAL_PX = focal_length_px(256, 50.0)


def ortho_depth_offset(depth, pixel_size: float, trained_focal_px: float | None) -> float:
    """The depth offset the network gets under an orthographic view of ``pixel_size`` world
    units per pixel, from that view's linear depth image (any shape; 0 or non-finite =
    background): z0 − median, raised so that the nearest surface lands at ≥ z0 / 4, where
    z0 = f_train · pixel_size. 0 for an image with no geometry."""
    import numpy as np

    if not (isinstance(pixel_size, (int, float)) and math.isfinite(pixel_size)
            and pixel_size > 0):
        raise InputError(f"pixel_size must be a finite number > 0, got {pixel_size!r}")
    d = np.asarray(depth, np.float32).ravel()
    d = d[np.isfinite(d) & (d >= np.finfo(np.float32).tiny)]
    if d.size == 0:
        return 0.0
    z0 = float(trained_focal_px or ORTHO_FALLBACK_FOCAL_PX) * float(pixel_size)
    return float(max(z0 - float(np.median(d)), 0.25 * z0 - float(d.min())))


def shift_depth(depth, offset: float):
    """H×W float32 depth with ``offset`` added to its geometry pixels (what the network passes
    do with ``u_depth_offset``; background stays background): the torch and numpy references'
    input under an orthographic view."""
    import numpy as np

    d = np.asarray(depth, np.float32)
    if not offset:
        return d
    geo = np.isfinite(d) & (d >= np.finfo(np.float32).tiny)
    return np.where(geo, d + np.float32(offset), d).astype(np.float32)


def network_view(camera, depth, trained_focal_px: float | None, height: int | None = None):
    """(focal_px, depth_offset) the network runs with for ``camera`` (None: unknown) on an
    image ``height`` pixels high (default the camera's; half of it at half resolution): the
    focal length and offset 0 for a perspective camera, None and :func:`ortho_depth_offset`
    of the H×W linear ``depth`` for an orthographic one. ``depth`` may be a callable that
    returns it, so a perspective frame reads nothing back."""
    if camera is None:
        return None, 0.0
    h = height or camera.height
    if getattr(camera, "orthographic", False):
        d = depth() if callable(depth) else depth
        return None, ortho_depth_offset(d, camera.ortho_height / h, trained_focal_px)
    return focal_length_px(h, camera.fov_y), 0.0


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
