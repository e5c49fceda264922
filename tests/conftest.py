"""Test fixtures. This is the only place the tests create GL contexts.

``ctx`` is parametrised over both headless backends (EGL and OSMesa), and fails a test when a GL
error is pending before or after it.
"""

import os
from pathlib import Path

import numpy as np
import pytest

from deepao.engine.context import create_context

ASSETS = Path(os.environ.get("DEEPAO_ASSETS", Path(__file__).resolve().parents[1].parent
                             / "shared" / "assets"))

_CONTEXTS = {}


def _context(backend):
    if backend not in _CONTEXTS:
        _CONTEXTS[backend] = create_context(backend, require=330)
    return _CONTEXTS[backend]


@pytest.fixture(params=["egl", "osmesa"])
def ctx(request):
    c = _context(request.param)
    with c:
        err = c.error
        assert err == "GL_NO_ERROR", f"GL error pending before the test: {err}"
        yield c
        err = c.error
        assert err == "GL_NO_ERROR", f"GL error pending after the test: {err}"


@pytest.fixture
def egl_ctx():
    c = _context("egl")
    with c:
        assert c.error == "GL_NO_ERROR"
        yield c
        assert c.error == "GL_NO_ERROR"


@pytest.fixture
def assets():
    if not ASSETS.is_dir():
        pytest.skip(f"shared assets not found at {ASSETS}")
    return ASSETS


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
