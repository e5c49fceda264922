"""Reference inference with PyTorch on a G-buffer folder (``depth.exr`` + ``normal.exr``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from deepao.engine.errors import InputError
from deepao.engine.footprint import FOOTPRINT_EXPONENT, net_radius, shift_depth

from .model import DeepAO

MODELS = Path(__file__).resolve().parent / "models"


def _trained(preset: str) -> Path:
    """The trained model a preset's shipped ``.deepao`` is frozen from: models/<its stem>/."""
    from deepao.engine.inference.model_file import SHIPPED, check_preset
    check_preset(preset)
    return MODELS / Path(SHIPPED[preset]).stem / "model.pt"


SHIPPED = _trained("medium")


def shipped_model_path(preset: str = "medium") -> Path:
    """The trained (PyTorch) model of deepao quality ``preset``."""
    path = _trained(preset)
    if not path.is_file():
        raise InputError(f"the shipped {preset} model is missing ({path}); pass --model")
    return path


def run_torch(model: DeepAO, depth: np.ndarray, normal: np.ndarray, radius: float,
              focal_px: float | None = None,
              footprint_exponent: float = FOOTPRINT_EXPONENT,
              prior: np.ndarray | None = None, depth_offset: float = 0.0,
              turns: int = 1) -> np.ndarray:
    """H×W AO from H×W depth and H×W×3 normal; with ``focal_px`` (the image's focal length in
    pixels) the radius is scaled for the model's training focal length, as on the GLSL
    backends (:mod:`deepao.engine.footprint`). ``prior``: the H×W classical AO a prior model
    takes (``deepao.engine.prior.PriorRenderer`` renders it from R as given).
    ``depth_offset``: added to geometry depths, as the GLSL passes' ``u_depth_offset`` (an
    orthographic view's, :func:`~deepao.engine.footprint.network_view`). ``turns``: 2 for
    the mean of the AO and the mirrored view's (``DeepAO.forward``)."""
    if not radius > 0:
        raise InputError(f"--radius must be > 0, got {radius}")
    radius = net_radius(radius, focal_px, getattr(model, "train_focal_px", None),
                        footprint_exponent)
    d = torch.from_numpy(np.ascontiguousarray(shift_depth(depth, depth_offset)))[None, None]
    n = torch.from_numpy(np.ascontiguousarray(normal.transpose(2, 0, 1), np.float32))[None]
    p = None if prior is None else \
        torch.from_numpy(np.ascontiguousarray(prior, np.float32))[None, None]
    with torch.no_grad():     # the model checks the prior against its config
        return model(d, n, torch.tensor([float(radius)]), p, turns=turns)[0, 0].numpy()
