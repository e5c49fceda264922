"""Reference inference with PyTorch on a G-buffer folder (``depth.exr`` + ``normal.exr``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from deepao.engine import exr
from deepao.engine.errors import InputError

from .model import DeepAO, load_model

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


def infer_command(model_path, gbuffer, radius, camera, backend, out) -> None:
    from deepao.engine.camera import Camera
    from deepao.engine import images

    if backend != "torch":
        raise InputError(f"--backend {backend!r}: only 'torch' is available in this version")
    model = load_model(model_path or shipped_model_path())
    depth, normal = exr.read_gbuffer(gbuffer)
    if camera:
        cam = Camera.load(camera)
        if (cam.height, cam.width) != depth.shape:
            raise InputError(f"--camera {camera}: {cam.width}x{cam.height} does not match the "
                             f"G-buffer's {depth.shape[1]}x{depth.shape[0]}")
    ao = run_torch(model, depth, normal, radius)
    out = Path(out)
    exr.write_ao(out, ao)
    images.write_png(out.with_suffix(".png"), ao)
    print(f"wrote {out} and {out.with_suffix('.png')} ({depth.shape[1]}x{depth.shape[0]}, "
          f"backend torch)")
