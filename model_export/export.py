"""``deepao export``: a run folder or .pt file → a ``.deepao`` frozen model (needs torch)."""

from __future__ import annotations

import json
from pathlib import Path

from deepao.engine.errors import InputError

from deepao.engine import format as fmt
from .freeze import freeze


def resolve_model_file(path) -> Path:
    p = Path(path)
    if p.is_dir():
        for name in ("best.pt", "model.pt"):
            if (p / name).is_file():
                return p / name
        raise InputError(f"{p}: run folder holds no best.pt or model.pt")
    if not p.is_file():
        raise InputError(f"{p}: no such model file or run folder")
    return p


def frozen_from_torch(path) -> fmt.FrozenModel:
    import torch

    from deepao.training.model import load_model

    p = resolve_model_file(path)
    model = load_model(p)
    extra = {}
    try:
        blob = torch.load(p, map_location="cpu", weights_only=True)
        extra = blob.get("extra", {}) if isinstance(blob, dict) else {}
    except Exception:  # noqa: BLE001 - metadata is optional
        pass
    meta = {"source": p.name, "training": extra.get("train_config"),
            "dataset_recipe": (extra.get("dataset_recipe") or {}).get("name"),
            "val": extra.get("val"), "epoch": extra.get("epoch"),
            "train_focal_px": model.train_focal_px}
    return freeze(model, json.loads(json.dumps(meta, default=str)))
