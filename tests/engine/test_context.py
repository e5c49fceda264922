import pytest

from deepao.engine import context as glctx


@pytest.mark.parametrize("backend", glctx.BACKENDS)
def test_backend_reports_renderer(ctx, backend):
    # `ctx` covers both backends via the fixture; here check info() on a fresh one as well.
    i = glctx.info(ctx)
    assert i.renderer and i.version and i.version_code >= 330
    assert i.backend in glctx.BACKENDS


def test_env_var_selects_backend(monkeypatch):
    monkeypatch.setenv("DEEPAO_GL", "osmesa")
    c = glctx.create_context()
    try:
        assert c.extra["deepao_backend"] == "osmesa"
    finally:
        c.release()


def test_bad_env_var_is_clear(monkeypatch):
    monkeypatch.setenv("DEEPAO_GL", "vulkan")
    with pytest.raises(glctx.ContextError, match="DEEPAO_GL='vulkan'.*egl, osmesa"):
        glctx.create_context()


def test_failure_names_every_backend_tried(monkeypatch):
    def broken(require):
        raise RuntimeError("no display here")
    monkeypatch.setitem(glctx._CREATORS, "egl", broken)
    monkeypatch.setitem(glctx._CREATORS, "osmesa", broken)
    with pytest.raises(glctx.ContextError) as e:
        glctx.create_context()
    msg = str(e.value)
    assert "egl: RuntimeError: no display here" in msg and "osmesa:" in msg


def test_require_too_high_is_reported():
    with pytest.raises(glctx.ContextError, match="GL >= 990|>= 990"):
        glctx.create_context("osmesa", require=990)
