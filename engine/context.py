"""Headless OpenGL contexts: the one module in the package that creates them.

Two platforms sit behind one switch, as pyrender's ``platforms/`` do:

* ``egl`` — EGL surfaceless/device context through glcontext (Mesa llvmpipe, or a GPU driver).
* ``osmesa`` — Mesa's off-screen renderer, loaded with ctypes and handed to
  ``moderngl.init_context(loader=...)`` through ``OSMesaGetProcAddress``.

``create_context()`` picks ``DEEPAO_GL`` (``egl`` | ``osmesa``) when it is set, else tries EGL
then OSMesa, and raises :class:`ContextError` naming every backend tried and why it failed.

This module must not compile shaders or know about AO; it only makes contexts.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from dataclasses import dataclass

import moderngl

from .errors import ContextError  # noqa: F401  (raised here; re-exported for callers)

BACKENDS = ("egl", "osmesa")
ENV_VAR = "DEEPAO_GL"


@dataclass(frozen=True)
class ContextInfo:
    backend: str
    renderer: str
    version: str
    vendor: str
    version_code: int

    def __str__(self) -> str:
        return f"{self.renderer} | GL {self.version} | {self.backend}"

    @property
    def cpu_rasteriser(self) -> bool:
        """True for Mesa's CPU rasterisers (llvmpipe, softpipe)."""
        r = self.renderer.lower()
        return "llvmpipe" in r or "softpipe" in r

    @property
    def rasteriser_threads(self) -> str | None:
        """llvmpipe's rasteriser threads, as a benchmark should print them beside its times
        (they set what a CPU frame costs), or None on another renderer: ``LP_NUM_THREADS``
        where set, else llvmpipe's default of one per CPU. Not part of ``str()``, which names
        the renderer (bit-exact results are recorded per renderer)."""
        if "llvmpipe" not in self.renderer.lower():
            return None
        env = os.environ.get("LP_NUM_THREADS")
        if env is not None:
            return f"{env} (LP_NUM_THREADS)"
        return f"{os.cpu_count() or 1} (llvmpipe's default: one per CPU; LP_NUM_THREADS unset)"


def info(ctx: moderngl.Context) -> ContextInfo:
    """GL_RENDERER / GL_VERSION / GL_VENDOR of ``ctx`` and the backend that made it."""
    i = ctx.info
    return ContextInfo(
        backend=getattr(ctx, "extra", None) and ctx.extra.get("deepao_backend", "?") or "external",
        renderer=i["GL_RENDERER"],
        version=i["GL_VERSION"],
        vendor=i["GL_VENDOR"],
        version_code=ctx.version_code,
    )


# --------------------------------------------------------------------------------------- EGL
def _create_egl(require: int) -> moderngl.Context:
    return moderngl.create_standalone_context(backend="egl", require=require)


# ------------------------------------------------------------------------------------ OSMesa
_OSMESA_FORMAT_RGBA = 0x1908
_GL_UNSIGNED_BYTE = 0x1401
_OSMESA_DEPTH_BITS = 0x30
_OSMESA_STENCIL_BITS = 0x31
_OSMESA_ACCUM_BITS = 0x32
_OSMESA_PROFILE = 0x33
_OSMESA_CORE_PROFILE = 0x34
_OSMESA_CONTEXT_MAJOR_VERSION = 0x36
_OSMESA_CONTEXT_MINOR_VERSION = 0x37
_OSMESA_FORMAT = 0x22


class _OSMesaLoader:
    """The loader protocol moderngl expects (``load_opengl_function``, enter/exit, release)."""

    def __init__(self, require: int):
        name = ctypes.util.find_library("OSMesa") or "libOSMesa.so.8"
        try:
            lib = ctypes.CDLL(name)
        except OSError as exc:
            raise ContextError(f"libOSMesa not found ({name}): {exc}; "
                               "install it with `apt-get install libosmesa6`") from exc
        lib.OSMesaCreateContextAttribs.restype = ctypes.c_void_p
        lib.OSMesaCreateContextAttribs.argtypes = [ctypes.POINTER(ctypes.c_int), ctypes.c_void_p]
        lib.OSMesaMakeCurrent.restype = ctypes.c_ubyte
        lib.OSMesaMakeCurrent.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint,
                                          ctypes.c_int, ctypes.c_int]
        lib.OSMesaGetProcAddress.restype = ctypes.c_void_p
        lib.OSMesaGetProcAddress.argtypes = [ctypes.c_char_p]
        lib.OSMesaDestroyContext.argtypes = [ctypes.c_void_p]
        lib.OSMesaGetCurrentContext.restype = ctypes.c_void_p
        self._lib = lib
        self._ctx = None
        # Ask for the highest core profile first; Mesa caps it at what it supports.
        for major, minor in ((4, 5), (4, 3), (3, 3), (3, 1)):
            if major * 100 + minor * 10 < require:
                break
            attribs = (ctypes.c_int * 15)(
                _OSMESA_FORMAT, _OSMESA_FORMAT_RGBA, _OSMESA_DEPTH_BITS, 24,
                _OSMESA_STENCIL_BITS, 8, _OSMESA_ACCUM_BITS, 0,
                _OSMESA_PROFILE, _OSMESA_CORE_PROFILE,
                _OSMESA_CONTEXT_MAJOR_VERSION, major, _OSMESA_CONTEXT_MINOR_VERSION, minor, 0)
            self._ctx = lib.OSMesaCreateContextAttribs(attribs, None)
            if self._ctx:
                break
        if not self._ctx:
            raise ContextError(f"OSMesaCreateContextAttribs failed for a core profile >= {require}")
        # A 1x1 default framebuffer; all our rendering goes to FBOs.
        self._buf = (ctypes.c_ubyte * 4)()
        self._make_current()
        self.load_opengl_function = self._load

    def _make_current(self) -> None:
        if not self._lib.OSMesaMakeCurrent(self._ctx, self._buf, _GL_UNSIGNED_BYTE, 1, 1):
            raise ContextError("OSMesaMakeCurrent failed")

    def _load(self, name: str) -> int:
        return self._lib.OSMesaGetProcAddress(name.encode()) or 0

    def __enter__(self):
        self._make_current()

    def __exit__(self, *args):
        pass

    def release(self):
        if self._ctx:
            self._lib.OSMesaDestroyContext(self._ctx)
            self._ctx = None


def _create_osmesa(require: int) -> moderngl.Context:
    loader = _OSMesaLoader(require)
    previous = moderngl._store.default_context
    try:
        moderngl.init_context(loader=loader)
        ctx = moderngl.get_context()
    finally:
        # init_context installs a process-wide default; we hand the context out explicitly.
        moderngl._store.default_context = previous
    if ctx.version_code < require:
        ctx.release()
        raise ContextError(f"OSMesa gave GL {ctx.version_code}, need {require}")
    return ctx


_CREATORS = {"egl": _create_egl, "osmesa": _create_osmesa}


def requested_backend() -> str | None:
    """The backend named by ``DEEPAO_GL``, or None for automatic choice."""
    value = os.environ.get(ENV_VAR, "").strip().lower()
    if not value or value == "auto":
        return None
    if value not in _CREATORS:
        raise ContextError(f"{ENV_VAR}={value!r}: expected one of {', '.join(BACKENDS)} or auto")
    return value


def create_context(backend: str | None = None, require: int = 330) -> moderngl.Context:
    """Create a headless moderngl context.

    Args:
        backend: ``"egl"``, ``"osmesa"`` or None (``DEEPAO_GL``, else EGL then OSMesa).
        require: minimum GL version code, e.g. 430 for compute shaders.

    Returns:
        A moderngl context; ``ctx.extra["deepao_backend"]`` names the backend used.

    Raises:
        ContextError: naming each backend that was tried and why it failed.
    """
    if backend is not None and backend not in _CREATORS:
        raise ContextError(f"backend={backend!r}: expected one of {', '.join(BACKENDS)}")
    chosen = backend or requested_backend()
    order = [chosen] if chosen else list(BACKENDS)
    failures = []
    for name in order:
        try:
            ctx = _CREATORS[name](require)
        except Exception as exc:  # noqa: BLE001 - reported below, with every backend tried
            failures.append(f"{name}: {type(exc).__name__}: {exc}")
            continue
        ctx.extra = {"deepao_backend": name}
        return ctx
    raise ContextError(f"could not create a headless OpenGL >= {require} context; tried "
                       + "; ".join(failures))


def release_framebuffers(ctx: moderngl.Context, *objects) -> None:
    """Release framebuffers (and their attachments) without leaving a dangling binding.

    moderngl re-binds the last-used framebuffer after creating a new one; if that one was
    released, the re-bind raises GL_INVALID_OPERATION (seen on Mesa EGL and OSMesa). So a
    1×1 "parking" framebuffer, kept per context, is bound first.
    """
    park = ctx.extra.get("deepao_park_fbo") if isinstance(ctx.extra, dict) else None
    if park is None:
        tex = ctx.renderbuffer((1, 1), 4)
        park = ctx.framebuffer([tex])
        if not isinstance(ctx.extra, dict):
            ctx.extra = {}
        ctx.extra["deepao_park_fbo"] = park
    park.use()
    for o in objects:
        if o is not None:
            o.release()


# Context state a full-screen pass must not inherit from its host: a blend mixes its output
# into the target's old contents, a depth test or face culling can drop its triangle. The AO
# pass and the network's fragment passes disable them (and leave them so: moderngl cannot read
# a host's state back to restore it).
FIXED_FUNCTION_OFF = moderngl.BLEND | moderngl.DEPTH_TEST | moderngl.CULL_FACE


def make_current(ctx: moderngl.Context) -> None:
    """Make ``ctx`` current on this thread and leave it current.

    Library code calls this instead of ``with ctx:``: exiting a ``with`` block un-currents the
    context (glcontext restores no previous context), which would pull the GL context out from
    under a host renderer — or from an enclosing ``with`` in the caller.
    """
    ctx.__enter__()


class _CurrentOSMesaLoader(_OSMesaLoader):
    """Loader over an OSMesa context someone else made current (e.g. pyrender's)."""

    def __init__(self):  # noqa: D107 - no context of our own
        name = ctypes.util.find_library("OSMesa") or "libOSMesa.so.8"
        lib = ctypes.CDLL(name)
        lib.OSMesaGetProcAddress.restype = ctypes.c_void_p
        lib.OSMesaGetProcAddress.argtypes = [ctypes.c_char_p]
        lib.OSMesaGetCurrentContext.restype = ctypes.c_void_p
        if not lib.OSMesaGetCurrentContext():
            raise ContextError("no OSMesa context is current on this thread")
        self._lib = lib
        self._ctx = None
        self.load_opengl_function = self._load

    def __enter__(self):
        pass

    def release(self):
        pass


def wrap_current_context(platform: str = "egl") -> moderngl.Context:
    """A moderngl context over the GL context a host already made current.

    This is how a PyOpenGL/pyrender host shares its context with the AO pass: its raw texture
    ids are then wrapped with ``ctx.external_texture``. ``platform`` is the host's: ``egl``
    (or GLX, through moderngl's detection) or ``osmesa``.
    """
    if platform == "osmesa":
        previous = moderngl._store.default_context
        try:
            moderngl.init_context(loader=_CurrentOSMesaLoader())
            ctx = moderngl.get_context()
        finally:
            moderngl._store.default_context = previous
    else:
        ctx = moderngl.create_context(require=310)
    ctx.extra = {"deepao_backend": f"host-{platform}"}
    return ctx
