"""The compiled hot path (``visionsync.experiment._hotloop``), an optional C extension.

It is compiled against the headers of the MuJoCo wheel installed beside it (``mujoco/include``;
``scripts/install.sh`` builds without isolation, so that is the locked MuJoCo) and calls that
wheel's own ``libmujoco`` at run time. Where no C compiler or no MuJoCo headers are found, the
package installs without it and ``timing.hot_path = "auto"`` runs the Python loop (``"compiled"``
says why it cannot). Everything else is in ``pyproject.toml``.
"""

from __future__ import annotations

import importlib.util
import os
import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


def _mujoco_include() -> str | None:
    spec = importlib.util.find_spec("mujoco")
    if spec is None or not spec.submodule_search_locations:
        return None
    for root in spec.submodule_search_locations:
        inc = os.path.join(root, "include")
        if os.path.isfile(os.path.join(inc, "mujoco", "mujoco.h")):
            return inc
    return None


class OptionalBuildExt(build_ext):
    """Build the extension if possible; otherwise say why, once, and install without it."""

    def run(self) -> None:
        try:
            super().run()
        except Exception as exc:  # noqa: BLE001 - any build failure leaves the Python path
            self._skip(exc)

    def build_extension(self, ext: Extension) -> None:
        try:
            super().build_extension(ext)
        except Exception as exc:  # noqa: BLE001
            self._skip(exc)

    @staticmethod
    def _skip(exc: object) -> None:
        print(f"visionsync: the compiled hot path was not built ({exc}); the Python loop is used "
              "(install a C compiler, e.g. apt-get install gcc, and reinstall)", file=sys.stderr)


include = _mujoco_include()
ext_modules = []
if include is None:
    print("visionsync: no MuJoCo headers found (mujoco is not installed in the build environment): "
          "the compiled hot path is not built; the Python loop is used", file=sys.stderr)
else:
    ext_modules.append(
        Extension(
            "visionsync.experiment._hotloop",
            sources=["visionsync/experiment/hotloop.c"],
            include_dirs=[include],
            # Bit for bit with the Python loop: no contraction into FMA, no fast-math reordering.
            extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math"],
            libraries=["dl", "m"],
        )
    )

setup(ext_modules=ext_modules, cmdclass={"build_ext": OptionalBuildExt})
