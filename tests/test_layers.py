"""The codebase keeps its layers (README "Design"): imports point down only.

1. errors, messages, gains, config;  2. dynamics, trajectories;
3. sim | sensing | control (not each other; control imports neither mujoco nor cv2);
4. experiment;  5. commands, cli.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "visionsync"

LAYER = {
    "errors": 1,
    "messages": 1,
    "gains": 1,
    "config": 1,
    "presets": 1, "paths": 1, "atomic": 1,
    "dynamics": 2,
    "trajectories": 2,
    "sim": 3,
    "sensing": 3,
    "control": 3,
    "experiment": 4,
    "commands": 5,
    "cli": 5,
}
#: Layer-3 siblings that must not import each other.
SIBLINGS = {"sim", "sensing", "control"}


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py"))


def _group(path: Path) -> str:
    rel = path.relative_to(PACKAGE)
    return rel.parts[0].removesuffix(".py")


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_point_down(path: Path) -> None:
    group = _group(path)
    if group == "__init__":
        return
    assert group in LAYER, f"{path}: module group {group!r} has no layer; add it to LAYER"
    for name in _imports(path):
        parts = name.split(".")
        if parts[0] in ("mujoco", "cv2") and group == "control":
            pytest.fail(
                f"{path.name}: control must not import {parts[0]} (a controller sees only its observations)"
            )
        if parts[0] != "visionsync" or len(parts) < 2:
            continue
        target = parts[1]
        assert target in LAYER, f"{path}: imports unknown group {target!r}"
        if target == group:
            continue
        assert LAYER[target] <= LAYER[group], (
            f"{path}: layer {LAYER[group]} ({group}) imports {name} (layer {LAYER[target]})"
        )
        assert not (group in SIBLINGS and target in SIBLINGS), f"{path}: {group} must not import {name}"
