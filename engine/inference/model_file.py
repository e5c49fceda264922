"""Which frozen network the runtime runs: a shipped ``.deepao`` (one per deepao quality
preset, :data:`SHIPPED`), a ``.deepao`` file, or a :class:`~deepao.engine.format.FrozenModel`
already in memory; and which GLSL backend.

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
SHIPPED_DIR = Path(__file__).resolve().parents[2] / "model_export" / "models"
# deepao's quality presets (AOSettings.preset with method "deepao") -> their shipped model:
# medium, the default, costs about a GTAO medium frame; high reads a richer classical prior
# (VBAO with more slices and steps) for about 0.6× a GTAO high frame
SHIPPED = {"medium": "default.deepao", "high": "high.deepao"}
SHIPPED_FROZEN = SHIPPED_DIR / SHIPPED["medium"]


def check_preset(preset, where: str = "preset") -> None:
    """InputError unless ``preset`` names one of deepao's shipped models (:data:`SHIPPED`)."""
    if not isinstance(preset, str) or preset not in SHIPPED:
        raise InputError(f"{where}={preset!r}: deepao's presets are "
                         f"{' and '.join(SHIPPED)} (medium: the default)")


def installed(preset: str) -> bool:
    """Whether the shipped model of deepao quality ``preset`` is here (a source checkout or
    a wheel without it runs the presets it has)."""
    check_preset(preset)
    return (SHIPPED_DIR / SHIPPED[preset]).is_file()


def shipped_frozen_path(preset: str = "medium") -> Path:
    if not installed(preset):
        raise InputError(f"the shipped {preset} model is missing "
                         f"({SHIPPED_DIR / SHIPPED[preset]}); pass --model")
    return SHIPPED_DIR / SHIPPED[preset]


def load_frozen(model, preset: str = "medium") -> fmt.FrozenModel:
    """A FrozenModel from None (the shipped model of deepao quality ``preset``), a
    ``.deepao`` path or a FrozenModel."""
    if isinstance(model, fmt.FrozenModel):
        return model
    if model is None:
        return fmt.load(shipped_frozen_path(preset))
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
