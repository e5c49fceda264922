"""Packages only some commands need (the ``tools`` extra): the ground-truth tracer (embreex),
scene files and procedural scenes (trimesh), EXR files (OpenEXR), image metrics (scipy), PNG
output (pillow) and progress bars (tqdm). The AO pass and the network's GL runtime need none
of them; what needs one asks for it here and, when it is missing, says which extra to install
in one line (a :class:`~deepao.engine.errors.MissingDependency`)."""

from __future__ import annotations

import importlib

from .errors import MissingDependency

EXTRA = "tools"
PIP_NAME = {"trimesh": "trimesh", "embreex": "embreex", "OpenEXR": "OpenEXR", "scipy": "scipy",
            "PIL": "pillow", "tqdm": "tqdm"}


def require(module: str, what: str):
    """The imported ``module`` (dotted names too), or MissingDependency naming ``what`` needs
    it and the pip command that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        top = module.split(".")[0]
        raise MissingDependency(f"{what} {_advice(PIP_NAME.get(top, top), EXTRA)}") from None


def _advice(pip: str, extra: str) -> str:
    return f"needs the Python package {pip!r}, which is not installed: " \
           f"pip install 'deepao-gl[{extra}]'"


# the ``train`` extra's packages (training, export, evaluation): their commands import them
# directly; :func:`missing_extra` turns such an ImportError into the one-line advice
TRAIN_PIP_NAME = {"torch": "torch==2.13.0", "matplotlib": "matplotlib", "dask": "dask[distributed]"}


def missing_extra(exc: ImportError) -> str | None:
    """The one-line advice for an ImportError of an optional package (which package, which
    extra installs it), or None when the missing module is none of them (a real bug)."""
    top = (getattr(exc, "name", None) or "").split(".")[0]
    if top in TRAIN_PIP_NAME:
        return _advice(TRAIN_PIP_NAME[top], "train")
    if top in PIP_NAME:
        return _advice(PIP_NAME[top], EXTRA)
    return None
