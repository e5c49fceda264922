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
        raise MissingDependency(
            f"{what} needs the Python package {PIP_NAME.get(top, top)!r}, which is not "
            f"installed: pip install 'deepao-gl[{EXTRA}]'") from None
