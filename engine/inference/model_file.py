"""Which frozen network the runtime runs: the shipped ``.deepao``, a ``.deepao`` file, or a
:class:`~deepao.engine.format.FrozenModel` already in memory; and which GLSL backend.

The engine reads frozen models only. A PyTorch model file is frozen by the layer that owns
torch (:func:`deepao.model_export.export.frozen_from_torch`; the CLI does it for you).
"""

from __future__ import annotations

from pathlib import Path

from deepao.engine import format as fmt
from deepao.engine.errors import InputError

# package data of deepao.model_export, found by path (no import of the layer above): the same
# relative place in the source tree (engine/ beside model_export/) and in an installed wheel
# (deepao/engine/ beside deepao/model_export/)
SHIPPED_FROZEN = Path(__file__).resolve().parents[2] / "model_export" / "models" / \
    "default.deepao"


def shipped_frozen_path() -> Path:
    if not SHIPPED_FROZEN.is_file():
        raise InputError(f"the shipped model is missing ({SHIPPED_FROZEN}); pass --model")
    return SHIPPED_FROZEN


def load_frozen(model) -> fmt.FrozenModel:
    """A FrozenModel from None (the shipped model), a ``.deepao`` path or a FrozenModel."""
    if isinstance(model, fmt.FrozenModel):
        return model
    if model is None:
        return fmt.load(shipped_frozen_path())
    p = Path(model)
    if p.suffix == ".deepao":
        return fmt.load(p)
    raise InputError(f"model {p}: the GL runtime reads .deepao files; freeze a PyTorch model "
                     "with `deepao export` (or deepao.model_export.export.frozen_from_torch)")


def pick_backend(ctx, backend: str) -> str:
    """``auto``: compute where GL >= 4.3, else fragment; any other name as given."""
    if backend == "auto":
        return "compute" if ctx.version_code >= 430 else "fragment"
    return backend
