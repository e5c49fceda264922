"""Where the public test models live: ``$DEEPAO_ASSETS``, else ``../shared/assets`` beside
the source checkout, else ``./shared/assets``. Assets are referenced by path, never copied."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import InputError


def assets_dir(explicit=None, required: bool = True) -> Path | None:
    candidates = []
    if explicit:
        candidates.append(Path(explicit))
    elif os.environ.get("DEEPAO_ASSETS"):
        candidates.append(Path(os.environ["DEEPAO_ASSETS"]))
    else:
        repo = Path(__file__).resolve().parents[1]
        candidates += [repo.parent / "shared" / "assets", Path.cwd() / "shared" / "assets",
                       Path.cwd().parent / "shared" / "assets"]
    for c in candidates:
        if c.is_dir():
            return c
    if required:
        raise InputError("assets folder not found (tried " + ", ".join(map(str, candidates))
                         + "); pass --assets DIR or set DEEPAO_ASSETS")
    return None
