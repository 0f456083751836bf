"""Fixtures shared by the test modules.

The suite runs in parallel (``scripts/test.sh`` gives pytest ``-n auto``: pytest-xdist, one worker
process per core). Each worker is a fresh interpreter started by execnet, not a fork of the
controller, and the controller collects and runs nothing: only the workers import MuJoCo and make
OpenGL contexts (EGL and OSMesa contexts belong to the process that made them). So a renderer is
never created before a fork: the library's pools are spawn pools, and subprocesses exec at once.
What a test writes goes under its own ``tmp_path`` (per worker under xdist); nothing in the
checkout is written, no fixed port is bound, and what a fixture shares within a worker it never
mutates.
"""

from __future__ import annotations

import pytest

from visionsync.errors import RenderError


@pytest.fixture(scope="session")
def gl() -> str:
    """The OpenGL backend in use (chosen once per process: under xdist, once per worker); skips
    the test where none works."""
    from visionsync.rendering.render import ensure_gl_backend

    try:
        return ensure_gl_backend()
    except RenderError as exc:
        pytest.skip(f"no OpenGL backend: {exc}")
