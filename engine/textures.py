"""Which host texture formats the passes read correctly (the pass and the network runtime
check the same lists): integer and 8-bit normalised textures would be read as other numbers,
silently."""

from __future__ import annotations

from .errors import InputError

LINEAR_DEPTH_DTYPES = ("f2", "f4")
HARDWARE_DEPTH_DTYPES = LINEAR_DEPTH_DTYPES + ("nu2", "nu4")
NORMAL_DTYPES = ("f2", "f4", "ni1", "ni2")

LINEAR_DEPTH_HINT = ("linear view depth must be a float texture (R32F or R16F), or pass the "
                     "depth buffer with depth_mode='hardware'")
HARDWARE_DEPTH_HINT = "a hardware depth buffer is a depth texture (float or normalised 16/24/32-bit)"
NORMAL_HINT = ("expected signed view-space normals in a float (RGB(A)16F/32F) or "
               "signed-normalised texture (an RGBA8 texture holding n*0.5+0.5 must be decoded "
               "first)")


def check_dtype(tex, what: str, allowed: tuple, hint: str) -> None:
    """InputError naming the texture and its dtype when it is not one of ``allowed``."""
    dt = getattr(tex, "dtype", "f4")
    if dt not in allowed:
        raise InputError(f"{what} texture has dtype {dt!r}; {hint}")


def loads_as_r32f_image(tex) -> bool:
    """A texture that loads as an ``r32f`` image (``imageLoad``): one float32 channel, not a
    depth texture (duck-typed textures without these attributes count as R32F, as in
    :func:`check_dtype`)."""
    return getattr(tex, "dtype", "f4") == "f4" and getattr(tex, "components", 1) == 1 \
        and not getattr(tex, "depth", False)
