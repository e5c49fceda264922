"""The package's one error hierarchy; each message names the file or argument at fault.

``DeepAOError`` is what a user can cause and fix: the ``deepao`` CLI prints it as one line
without a traceback. Its kinds:

* :class:`InputError` — a file, argument or texture is not what was expected (also a
  ``ValueError``);
* :class:`ShaderError` — GLSL failed to compile or link (the message names file and line);
* :class:`ContextError` — no headless OpenGL context of the version needed could be made (EGL,
  OSMesa, a window) (also a ``RuntimeError``);
* :class:`MissingDependency` — a command needs an optional package that is not installed
  (also an ``ImportError``); the message names the extra to install.
"""


class DeepAOError(Exception):
    """Base class for errors the package raises on bad input or an unusable environment."""


class InputError(DeepAOError, ValueError):
    """A file, argument or texture is not what was expected."""


class ShaderError(DeepAOError):
    """A shader failed to compile or link; the message names the file and line."""


class ContextError(DeepAOError, RuntimeError):
    """No OpenGL context of the required version could be created."""


class MissingDependency(DeepAOError, ImportError):
    """An optional package a command needs is not installed (message: what to pip install)."""
