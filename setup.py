"""Package discovery that cannot forget a subpackage or a data file.

setup.cfg maps the project's top-level folders into the one ``deepao`` namespace
(``package_dir``). Here every folder below each of them becomes a package (with or without an
``__init__.py``: ``engine/c`` ships the C host's sources) and every file in them that is not
Python source becomes package data (shaders, models, calibration, the C host), so adding a
folder or a file needs no edit here; only ``SKIP_PATHS`` (the training runs) stays out.
"""

import configparser
import os

from setuptools import setup

SKIP_DIRS = {"__pycache__"}
# folders (from the repository root) that stay in the repository: the trials' resumable runs
# (checkpoints with optimiser state, tens of MB); the models users run are training/models
SKIP_PATHS = {os.path.join("training", "runs")}
SKIP_SUFFIXES = (".py", ".pyc", ".pyo", ".o", ".so")


def _built(path):
    """A compiled binary (the C host built in place by its tests): not source, not data."""
    with open(path, "rb") as f:
        return f.read(4) == b"\x7fELF"


def _layout():
    cfg = configparser.ConfigParser()
    cfg.read(os.path.join(os.path.dirname(os.path.abspath(__file__)), "setup.cfg"))
    mapping = {}
    for line in cfg["options"]["package_dir"].strip().splitlines():
        name, folder = (x.strip() for x in line.split("="))
        mapping[name] = folder
    packages, package_dir, package_data = [], dict(mapping), {}
    for name, folder in mapping.items():
        for dirpath, dirnames, filenames in os.walk(folder):
            dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS
                                 and not d.startswith(".")
                                 and os.path.normpath(os.path.join(dirpath, d))
                                 not in SKIP_PATHS)
            rel = os.path.relpath(dirpath, folder)
            pkg = name if rel == "." else name + "." + rel.replace(os.sep, ".")
            packages.append(pkg)
            data = sorted(f for f in filenames if not f.endswith(SKIP_SUFFIXES)
                          and not f.startswith(".") and not _built(os.path.join(dirpath, f)))
            if data:
                package_data[pkg] = data
    return packages, package_dir, package_data


PACKAGES, PACKAGE_DIR, PACKAGE_DATA = _layout()
setup(packages=PACKAGES, package_dir=PACKAGE_DIR, package_data=PACKAGE_DATA)
