"""Shared test setup: strict NumPy errors, fixed seeds."""

from __future__ import annotations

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
