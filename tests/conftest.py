"""Fixtures shared by the test modules."""

from __future__ import annotations

import pytest

from visionsync.errors import RenderError


@pytest.fixture(scope="module")
def gl() -> str:
    """The OpenGL backend in use; skips the test where none works."""
    from visionsync.rendering.render import ensure_gl_backend

    try:
        return ensure_gl_backend()
    except RenderError as exc:
        pytest.skip(f"no OpenGL backend: {exc}")
