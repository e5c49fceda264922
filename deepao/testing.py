"""A pytest plugin for hosts that test their own AO integration headless in CI (registered as
the ``pytest11`` entry point ``deepao``, so installing the package enables it).

Fixtures:

* ``deepao_ctx`` — a headless moderngl context (EGL, then OSMesa; ``DEEPAO_GL`` forces one),
  made once per test session and entered for the test; the test fails when it leaves a GL
  error pending (or finds one pending before it starts);
* ``deepao_ctx_any`` — the same, parametrised over every headless backend this machine has.

Assertions:

* :func:`assert_ao_matches` — an AO image against a golden EXR with a minimum SSIM and a
  maximum absolute difference; on failure it writes a labelled ``golden | got | |diff|`` PNG
  beside the golden file (or to ``diff_png``) and names it in the message.

A host's test, in three lines::

    def test_my_ao(deepao_ctx):
        ao = my_renderer.render_ao(deepao_ctx)        # an H×W array, row 0 at the top
        assert_ao_matches(ao, "tests/golden/ao.exr", min_ssim=0.98, max_abs=0.05)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from deepao.engine.context import BACKENDS, ContextError, create_context

_CONTEXTS: dict = {}


def gl_context(backend: str | None = None, require: int = 330):
    """One context per backend (None: automatic) for the whole test session."""
    key = (backend, require)
    if key not in _CONTEXTS:
        _CONTEXTS[key] = create_context(backend, require=require)
    return _CONTEXTS[key]


def checked(ctx):
    """Enter ``ctx`` for a fixture; fail on a GL error pending before or after the test."""
    with ctx:
        err = ctx.error
        assert err == "GL_NO_ERROR", f"GL error pending before the test: {err}"
        yield ctx
        err = ctx.error
        assert err == "GL_NO_ERROR", f"GL error pending after the test: {err}"


@pytest.fixture
def deepao_ctx():
    """A headless GL context (EGL, else OSMesa) that fails the test on a pending GL error."""
    try:
        ctx = gl_context()
    except ContextError as exc:
        pytest.fail(f"no headless OpenGL context: {exc}")
    yield from checked(ctx)


@pytest.fixture(params=BACKENDS)
def deepao_ctx_any(request):
    """``deepao_ctx`` on each headless backend in turn (skipped where one is missing)."""
    try:
        ctx = gl_context(request.param)
    except ContextError as exc:
        pytest.skip(f"{request.param} unavailable: {exc}")
    yield from checked(ctx)


def assert_ao_matches(ao, golden, min_ssim: float = 0.98, max_abs: float = 0.05,
                      diff_png=None) -> dict:
    """Assert that the H×W AO image ``ao`` matches the golden EXR ``golden`` (single channel,
    row 0 at the top): SSIM ≥ ``min_ssim`` and max |ao − golden| ≤ ``max_abs``. Returns the
    metrics; on failure writes a diff PNG (default: ``<golden>.diff.png``) and raises
    AssertionError naming it."""
    from deepao.engine import exr, images
    from deepao.engine.metrics import ssim

    golden = Path(golden)
    want = exr.read_ao(golden, allow_nan=True)
    got = np.asarray(ao, np.float64)
    if got.shape != want.shape:
        raise AssertionError(f"AO is {got.shape[1]}x{got.shape[0]}, golden {golden} is "
                             f"{want.shape[1]}x{want.shape[0]}")
    diff = np.abs(got - want)
    worst = float(np.nanmax(diff)) if diff.size else 0.0
    s = ssim(np.nan_to_num(got, nan=-1.0), np.nan_to_num(want, nan=-1.0))
    bad_nan = bool(np.any(np.isnan(got) != np.isnan(want)))
    ok = s >= min_ssim and worst <= max_abs and not bad_nan
    result = {"ssim": s, "max_abs": worst}
    if not ok:
        out = Path(diff_png) if diff_png else golden.with_name(golden.stem + ".diff.png")
        where = np.unravel_index(int(np.nanargmax(diff)), diff.shape)
        tiles = [images.label(want, ["golden"]), images.label(got, ["got"]),
                 images.label(np.clip(diff / max(max_abs, 1e-12), 0, 1),
                              ["|diff| / max_abs"])]
        images.write_png(out, np.concatenate(tiles, axis=1))
        raise AssertionError(
            f"AO does not match {golden}: SSIM {s:.4f} (min {min_ssim}), max |diff| "
            f"{worst:.4g} (max {max_abs}) at row {where[0]}, column {where[1]}"
            + ("; NaNs differ" if bad_nan else "") + f"; diff image: {out}")
    return result
