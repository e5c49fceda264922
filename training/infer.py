"""Reference inference with PyTorch on a G-buffer folder (``depth.exr`` + ``normal.exr``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from deepao.engine.errors import InputError

from .model import DeepAO

SHIPPED = Path(__file__).resolve().parent / "models" / "default" / "model.pt"


def shipped_model_path() -> Path:
    if not SHIPPED.is_file():
        raise InputError(f"the shipped model is missing ({SHIPPED}); pass --model")
    return SHIPPED


def run_torch(model: DeepAO, depth: np.ndarray, normal: np.ndarray, radius: float) -> np.ndarray:
    """H×W AO from H×W depth and H×W×3 normal."""
    if not radius > 0:
        raise InputError(f"--radius must be > 0, got {radius}")
    d = torch.from_numpy(np.ascontiguousarray(depth, np.float32))[None, None]
    n = torch.from_numpy(np.ascontiguousarray(normal.transpose(2, 0, 1), np.float32))[None]
    with torch.no_grad():
        return model(d, n, torch.tensor([float(radius)]))[0, 0].numpy()
