"""Shared test setup: strict NumPy errors, fixed seeds."""

from __future__ import annotations

import os

import numpy as np
import pytest


@pytest.fixture(autouse=True)
def _strict_numpy():
    old = np.seterr(all="raise")
    yield
    np.seterr(**old)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def renderer():
    """One headless Renderer for the session. No context is a failure, never a skip."""
    from elasticgl.renderer import Renderer

    try:
        r = Renderer()
    except RuntimeError as exc:  # pragma: no cover - only when EGL is missing
        pytest.fail(f"cannot create the EGL context the GL tests need: {exc}")
    yield r
    r.close()


@pytest.fixture
def gl(renderer):
    """The session renderer, with GL errors checked before and after the test."""
    renderer._check_open()  # makes its context current (another test may have made one)
    assert renderer.ctx.error == "GL_NO_ERROR", "a GL error was pending before the test"
    yield renderer
    assert renderer.ctx.error == "GL_NO_ERROR", "the test left a GL error"


_MISSING_EXTRA = ("could not import", "not installed", "No module named", "extra is absent")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """With ELASTICGL_REQUIRE_EXTRAS set (CI installs '.[all]'), a test skipped because an
    optional extra (dlib, PyAV, OpenCV, imgui-bundle) is missing fails instead."""
    outcome = yield
    report = outcome.get_result()
    if report.skipped and os.environ.get("ELASTICGL_REQUIRE_EXTRAS"):
        reason = str(report.longrepr[-1]) if isinstance(report.longrepr, tuple) else ""
        if any(words in reason for words in _MISSING_EXTRA):
            report.outcome = "failed"
            report.longrepr = f"ELASTICGL_REQUIRE_EXTRAS is set but: {reason}"


@pytest.fixture
def gl_objects_made(monkeypatch) -> list[object]:
    """Every texture, buffer, framebuffer, program and vertex array made during the test;
    after the owner's ``close()``, each must be released (an ``InvalidObject``)."""
    import moderngl

    made: list[object] = []
    for name in ("texture", "buffer", "framebuffer", "program", "vertex_array"):
        original = getattr(moderngl.Context, name)

        def recording(self, *args, _original=original, **kwargs):
            obj = _original(self, *args, **kwargs)
            made.append(obj)
            return obj

        monkeypatch.setattr(moderngl.Context, name, recording)
    return made
