"""Camera: JSON description, view/projection matrices and pixel-centre rays.

Perspective (the default: ``fov_y`` degrees) or orthographic (``"projection":
"orthographic"`` with ``"ortho_height"``, the view's height in world units; ``fov_y`` is then
unused). OpenGL view space: the camera looks down −Z, +Y is up, +X right. Pixel row 0 is the
top of the image; pixel (row i, column j) has its centre at NDC x = (2j + 1)/W − 1,
y = 1 − (2i + 1)/H. Depth is linear view depth (−z) under both projections: an orthographic
camera's geometry must lie in front of its eye plane (depth > 0; 0 means background).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError

# the largest image side a camera may have (pixels)
MAX_PIXELS = 16384


def check_pixels(v, what: str) -> int:
    """An image side as an int: a whole number (an integral float too) in 1..MAX_PIXELS,
    else InputError naming ``what``."""
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) and not (
            isinstance(v, float) and v.is_integer()):
        raise InputError(f"{what} must be a whole number of pixels, got {v!r}")
    if not 1 <= int(v) <= MAX_PIXELS:
        raise InputError(f"{what} must be in 1..{MAX_PIXELS}, got {v!r}")
    return int(v)

_FIELDS = ("eye", "target", "up", "fov_y", "width", "height", "near", "far", "projection",
           "ortho_height")
PROJECTIONS = ("perspective", "orthographic")


def focal_length_px(height: float, fov_y: float) -> float:
    """Vertical focal length in pixels of an image ``height`` pixels high with vertical field
    of view ``fov_y`` degrees: height / (2 tan(fov_y / 2))."""
    return height / (2.0 * math.tan(math.radians(fov_y) / 2.0))


@dataclass
class Camera:
    eye: tuple = (0.0, 0.0, 3.0)
    target: tuple = (0.0, 0.0, 0.0)
    up: tuple = (0.0, 1.0, 0.0)
    fov_y: float = 50.0
    width: int = 512
    height: int = 512
    near: float = 0.05
    far: float = 1000.0
    projection: str = "perspective"
    ortho_height: float | None = None     # orthographic: the view's height in world units
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        self.validate("camera")

    # ------------------------------------------------------------------ validation and JSON
    def validate(self, where: str) -> None:
        def vec3(name):
            v = getattr(self, name)
            try:
                arr = np.asarray(v, dtype=np.float64)
            except (TypeError, ValueError):
                raise InputError(f"{where}: '{name}' must be 3 numbers, got {v!r}") from None
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise InputError(f"{where}: '{name}' must be 3 finite numbers, got {v!r}")
            setattr(self, name, tuple(float(x) for x in arr))

        for n in ("eye", "target", "up"):
            vec3(n)
        for n in ("width", "height"):
            setattr(self, n, check_pixels(getattr(self, n), f"{where}: '{n}'"))
        for n in ("fov_y", "near", "far"):
            v = getattr(self, n)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(v):
                raise InputError(f"{where}: '{n}' must be a finite number, got {v!r}")
            setattr(self, n, float(v))
        if self.projection not in PROJECTIONS:
            raise InputError(f"{where}: 'projection' must be one of {', '.join(PROJECTIONS)}, "
                             f"got {self.projection!r}")
        if self.projection == "orthographic":
            v = self.ortho_height
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(v) or v <= 0:
                raise InputError(f"{where}: an orthographic camera needs 'ortho_height' (the "
                                 f"view's height in world units), a finite number > 0, got "
                                 f"{v!r}")
            self.ortho_height = float(v)
        elif self.ortho_height is not None:
            raise InputError(f"{where}: 'ortho_height' is for \"projection\": \"orthographic\"; "
                             "this camera is perspective")
        if not 0.0 < self.fov_y < 180.0:
            raise InputError(f"{where}: 'fov_y' must be in (0, 180) degrees, got {self.fov_y}")
        if not 0.0 < self.near < self.far:
            raise InputError(f"{where}: need 0 < near < far, got near={self.near}, far={self.far}")
        fwd = np.subtract(self.target, self.eye)
        if np.linalg.norm(fwd) == 0.0:
            raise InputError(f"{where}: 'eye' and 'target' are the same point")
        if np.linalg.norm(np.cross(fwd, self.up)) <= 1e-9 * np.linalg.norm(fwd) * np.linalg.norm(
                self.up):
            raise InputError(f"{where}: 'up' is parallel to the view direction (or zero)")

    @classmethod
    def from_dict(cls, d: dict, where: str = "camera") -> "Camera":
        if not isinstance(d, dict):
            raise InputError(f"{where}: expected a JSON object with {', '.join(_FIELDS)}")
        unknown = sorted(set(d) - set(_FIELDS) - {"extra"})
        if unknown:
            raise InputError(f"{where}: unknown camera field(s) {', '.join(unknown)}; "
                             f"expected {', '.join(_FIELDS)}")
        missing = [k for k in ("eye", "target") if k not in d]
        if missing:
            raise InputError(f"{where}: missing required field(s) {', '.join(missing)}")
        kw = {k: d[k] for k in _FIELDS if k in d}
        cam = cls.__new__(cls)
        defaults = cls.__dataclass_fields__
        for k in _FIELDS:
            setattr(cam, k, kw.get(k, defaults[k].default))
        cam.extra = dict(d.get("extra", {}))
        cam.validate(where)
        return cam

    @classmethod
    def load(cls, path) -> "Camera":
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise InputError(f"{path}: cannot read camera file ({exc.strerror})") from None
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
        return cls.from_dict(d, where=str(path))

    @classmethod
    def of_pair(cls, pair: dict) -> "Camera":
        """The camera of a dataset pair (its manifest ``view``; the ``roll_degrees`` note of a
        rotated pair is dropped: rotations are exact image rotations of a square view)."""
        view = {k: v for k, v in pair["view"].items() if k != "roll_degrees"}
        return cls.from_dict(view, where=f"pair {pair.get('path', '?')}")

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in _FIELDS}
        if not self.orthographic:       # perspective files stay as they were
            del d["projection"], d["ortho_height"]
        d["eye"], d["target"], d["up"] = list(self.eye), list(self.target), list(self.up)
        return d

    def save(self, path) -> None:
        from .atomic import atomic_write_text
        atomic_write_text(path, json.dumps(self.to_dict(), indent=1))

    @classmethod
    def from_glm(cls, view, projection, width: int, height: int) -> "Camera":
        """The camera of a host's view and projection matrices (PyGLM ``mat4``, numpy 4×4, or
        16 numbers in OpenGL order; :mod:`deepao.engine.projection`)."""
        return camera_from_matrices(projection, width, height, view)

    def resized(self, width: int, height: int) -> "Camera":
        d = self.to_dict()
        d.update(width=width, height=height)
        return Camera.from_dict(d)

    # --------------------------------------------------------------------------- matrices
    @property
    def orthographic(self) -> bool:
        return self.projection == "orthographic"

    @property
    def focal_px(self) -> float | None:
        """Vertical focal length in pixels: height / (2 tan(fov_y / 2)); None for an
        orthographic camera (it has none: a world length spans the same pixels at any depth)."""
        return None if self.orthographic else focal_length_px(self.height, self.fov_y)

    @property
    def pixel_size(self) -> float | None:
        """An orthographic camera's pixel spacing in world units (ortho_height / height);
        None for a perspective one."""
        return self.ortho_height / self.height if self.orthographic else None

    def projection_uniforms(self) -> dict:
        """The projection uniforms every classical pass reads (``glsl/ao_common.glsl``):
        ``u_tan_half_fov`` (perspective) and ``u_ortho_half_height`` (0 for perspective)."""
        if self.orthographic:
            return {"u_tan_half_fov": 0.0, "u_ortho_half_height": 0.5 * self.ortho_height}
        return {"u_tan_half_fov": math.tan(math.radians(self.fov_y) / 2.0),
                "u_ortho_half_height": 0.0}

    @property
    def aspect(self) -> float:
        return self.width / self.height

    def basis(self) -> np.ndarray:
        """3×3 matrix whose rows are the camera's right, up and back (+Z) axes in world space."""
        f = np.subtract(self.target, self.eye)
        f = f / np.linalg.norm(f)
        r = np.cross(f, self.up)
        r /= np.linalg.norm(r)
        u = np.cross(r, f)
        return np.stack([r, u, -f])

    def view_matrix(self) -> np.ndarray:
        """World → view, 4×4 float64 (column vectors: p_view = V @ p_world)."""
        b = self.basis()
        m = np.eye(4)
        m[:3, :3] = b
        m[:3, 3] = -b @ np.asarray(self.eye)
        return m

    def projection_matrix(self) -> np.ndarray:
        """OpenGL perspective (or orthographic) projection, 4×4 float64."""
        n, f = self.near, self.far
        if self.orthographic:
            m = np.eye(4)
            m[0, 0] = 2.0 / (self.ortho_height * self.aspect)
            m[1, 1] = 2.0 / self.ortho_height
            m[2, 2] = -2.0 / (f - n)
            m[2, 3] = -(f + n) / (f - n)
            return m
        t = 1.0 / math.tan(math.radians(self.fov_y) / 2.0)
        m = np.zeros((4, 4))
        m[0, 0] = t / self.aspect
        m[1, 1] = t
        m[2, 2] = (f + n) / (n - f)
        m[2, 3] = 2.0 * f * n / (n - f)
        m[3, 2] = -1.0
        return m

    def _pixel_xy(self, scale: float) -> np.ndarray:
        """H×W×3: pixel centres' NDC × (scale·aspect, scale), z = −1."""
        x = ((2.0 * np.arange(self.width) + 1.0) / self.width - 1.0) * scale * self.aspect
        y = (1.0 - (2.0 * np.arange(self.height) + 1.0) / self.height) * scale
        d = np.empty((self.height, self.width, 3))
        d[..., 0] = x[None, :]
        d[..., 1] = y[:, None]
        d[..., 2] = -1.0
        return d

    def view_rays(self) -> np.ndarray:
        """H×W×3 float64 view-space directions through pixel centres, with z = −1 (all
        (0, 0, −1) for an orthographic camera). A point of linear depth d lies at
        ``view_origins() + d · view_rays()``."""
        if self.orthographic:
            d = np.zeros((self.height, self.width, 3))
            d[..., 2] = -1.0
            return d
        return self._pixel_xy(math.tan(math.radians(self.fov_y) / 2.0))

    def view_origins(self) -> np.ndarray:
        """H×W×3 view-space ray origins: 0 for a perspective camera, the pixel centres on the
        eye plane (z = 0) for an orthographic one."""
        if not self.orthographic:
            return np.zeros((self.height, self.width, 3))
        o = self._pixel_xy(0.5 * self.ortho_height)
        o[..., 2] = 0.0
        return o

    def view_positions(self, depth: np.ndarray) -> np.ndarray:
        """H×W×3 view-space positions of an H×W linear-depth image."""
        return self.view_origins() + self.view_rays() * np.asarray(depth)[..., None]

    def world_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """(origins, H×W×3 unit world-space directions) through pixel centres: the origin is
        the eye (3,) for a perspective camera, H×W×3 points on the eye plane for an
        orthographic one."""
        b = self.basis()
        d = self.view_rays() @ b  # rows are r,u,back: v_world = v_view @ basis
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        eye = np.asarray(self.eye, np.float64)
        if self.orthographic:
            return eye + self.view_origins() @ b, d
        return eye, d


def demo_camera(scene, size: int) -> Camera:
    """The built-in demo view of a scene: from a high corner towards the far low side."""
    lo, hi = scene.bounds()
    ext = hi - lo
    eye = lo + ext * np.array([0.2, 0.42, 0.82])
    target = lo + ext * np.array([0.62, 0.12, 0.3])
    return Camera(eye=tuple(eye), target=tuple(target), width=size, height=size,
                  near=0.01 * float(np.linalg.norm(ext)) / 10, far=10 * float(np.linalg.norm(ext)))


def camera_from_matrices(projection, width: int, height: int, view=None) -> Camera:
    """A :class:`Camera` for a host's projection (and optional view) matrix
    (:mod:`.projection` reads them)."""
    from .projection import as_matrix4, projection_params, view_rotation

    params = projection_params(projection, width, height)
    if view is None:
        return Camera(width=int(width), height=int(height), **params)
    v = as_matrix4(view, "view")
    r = view_rotation(v)
    eye = -r.T @ v[:3, 3]
    forward, up = -r[2], r[1]
    return Camera(eye=tuple(eye), target=tuple(eye + forward), up=tuple(up),
                  width=int(width), height=int(height), **params)
