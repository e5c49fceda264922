"""What a host already holds — a 4×4 projection (and view) matrix — turned into the few camera
numbers the AO passes read: field of view (or an orthographic view's height), aspect, near and
far (and, for world-space normals, the view rotation). :func:`deepao.engine.camera.camera_from_matrices` builds the Camera.

Matrices are taken as PyGLM ``mat4`` (``numpy.array(m)`` is the mathematical row-major
layout), as a 4×4 numpy array or nested sequence in the mathematical layout (``m[3][2] = -1``
for an OpenGL perspective), or as a flat sequence of 16 numbers in OpenGL's column-major order
(what ``glUniformMatrix4fv(..., GL_FALSE, ...)`` takes). Supported: symmetric OpenGL
perspective projections with square pixels, finite or infinite far plane, and symmetric
orthographic ones (``glm.ortho(-w/2, w/2, -h/2, h/2, near, far)``) with 0 < near < far.
Anything else is refused with a one-line reason (an off-centre frustum or box, non-square
pixels, an orthographic near plane at or behind the eye) rather than read wrongly.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError

TOL = 1e-4          # relative tolerance of the structural checks


def as_matrix4(m, what: str = "projection") -> np.ndarray:
    """A 4×4 float64 array in the mathematical layout (column vectors: p' = M @ p)."""
    if m is None:
        raise InputError(f"{what}: expected a 4×4 matrix, got None")
    if type(m).__module__ == "glm":                    # PyGLM: its buffer is row-major maths
        a = np.array(m, dtype=np.float64)
    else:
        try:
            a = np.asarray(m, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"{what}: expected a 4×4 matrix (PyGLM mat4, numpy, or 16 numbers),"
                             f" got {type(m).__name__}") from None
        if a.shape == (16,):
            a = a.reshape(4, 4).T                      # OpenGL column-major order
    if a.shape != (4, 4):
        raise InputError(f"{what}: expected a 4×4 matrix (PyGLM mat4, numpy, or 16 numbers), "
                         f"got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{what}: has non-finite entries")
    return a


def projection_params(projection, width: int, height: int) -> dict:
    """The Camera fields of a host's projection for a ``width``×``height`` image: fov_y
    (degrees), near and far of a perspective one; projection, ortho_height, near and far of an
    orthographic one. InputError naming what is not supported otherwise."""
    p = as_matrix4(projection)
    if abs(p[3, 3] - 1.0) < TOL and abs(p[3, 2]) < TOL and abs(p[3, 0]) < TOL \
            and abs(p[3, 1]) < TOL:
        return orthographic_params(p, width, height)
    return perspective_params(p, width, height)


def _check_aspect(sx: float, sy: float, width: int, height: int) -> None:
    aspect = sy / sx
    if abs(aspect - width / height) > 1e-3 * width / height:
        raise InputError(f"projection: its aspect {aspect:.5g} is not the image's "
                         f"{width}x{height} = {width / height:.5g} (non-square pixels are not "
                         "supported)")


def orthographic_params(projection, width: int, height: int) -> dict:
    """projection, ortho_height (world units), near and far of a symmetric OpenGL
    orthographic projection; InputError naming what is not supported otherwise."""
    p = as_matrix4(projection)
    if abs(p[0, 3]) > 1e-3 or abs(p[1, 3]) > 1e-3 or abs(p[0, 1]) > TOL or abs(p[1, 0]) > TOL \
            or abs(p[0, 2]) > TOL or abs(p[1, 2]) > TOL:
        raise InputError("projection: an off-centre or skewed orthographic box (entries "
                         f"[0][3], [1][3] = {p[0, 3]:.4g}, {p[1, 3]:.4g}); only symmetric ones "
                         "are supported")
    if not (p[1, 1] > 0 and p[0, 0] > 0):
        raise InputError("projection: [0][0] and [1][1] must be > 0 (2 / the view's width "
                         "and height)")
    _check_aspect(p[0, 0], p[1, 1], width, height)
    a, b = p[2, 2], p[2, 3]
    if not a < 0:
        raise InputError(f"projection: orthographic [2][2] = {a:.4g} must be < 0 (-2 / (far - "
                         "near)); a reversed-Z or Direct3D-style matrix? pass a Camera instead")
    near, far = (b + 1.0) / a, (b - 1.0) / a
    if not near > 0:
        raise InputError(f"projection: orthographic near plane {near:.4g} is not > 0: linear "
                         "view depth 0 means background, so every surface must lie in front of "
                         "the eye; move the eye back by more than the near plane")
    return {"projection": "orthographic", "ortho_height": float(2.0 / p[1, 1]),
            "near": float(near), "far": float(far)}


def perspective_params(projection, width: int, height: int) -> dict:
    """fov_y (degrees), near and far of a symmetric OpenGL perspective projection for a
    ``width``×``height`` image; InputError naming what is not supported otherwise."""
    p = as_matrix4(projection)
    if abs(p[3, 3] - 1.0) < TOL and abs(p[3, 2]) < TOL:
        raise InputError("projection: an orthographic projection where a perspective one is "
                         "needed (projection_params reads both)")
    if not (abs(p[3, 2] + 1.0) < TOL and abs(p[3, 3]) < TOL and abs(p[3, 0]) < TOL
            and abs(p[3, 1]) < TOL):
        raise InputError("projection: not an OpenGL perspective projection (its last row "
                         f"is {p[3].round(6).tolist()}, expected [0, 0, -1, 0])")
    if abs(p[0, 2]) > 1e-3 or abs(p[1, 2]) > 1e-3 or abs(p[0, 1]) > TOL or abs(p[1, 0]) > TOL:
        raise InputError("projection: an off-centre or skewed frustum (entries [0][2], [1][2] "
                         f"= {p[0, 2]:.4g}, {p[1, 2]:.4g}); only symmetric ones are supported")
    if not (p[1, 1] > 0 and p[0, 0] > 0):
        raise InputError("projection: [0][0] and [1][1] must be > 0 (1 / tan of the half FOV)")
    _check_aspect(p[0, 0], p[1, 1], width, height)
    a, b = p[2, 2], p[2, 3]
    near = b / (a - 1.0)
    far = math.inf if abs(a + 1.0) < 1e-9 else b / (a + 1.0)
    if not (near > 0 and far > near):
        raise InputError(f"projection: near {near:.4g}, far {far:.4g} are not 0 < near < far "
                         "(a reversed-Z or Direct3D-style matrix? pass a Camera instead)")
    if math.isinf(far):
        far = near * 1e9            # an infinite far plane: far enough for every pass
    return {"fov_y": math.degrees(2.0 * math.atan(1.0 / p[1, 1])), "near": float(near),
            "far": float(far)}


def view_rotation(view) -> np.ndarray:
    """The 3×3 world → view rotation of a view matrix (checked orthonormal)."""
    v = as_matrix4(view, "view")
    r = v[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-4):
        raise InputError("view: its upper 3×3 is not a rotation (scaled or sheared view "
                         "matrices are not supported)")
    return r
