"""Exception types shared across the package; each message names the file or argument at fault."""


class DeepAOError(Exception):
    """Base class for errors the package raises on bad input."""


class InputError(DeepAOError, ValueError):
    """A file, argument or texture is not what was expected."""
