"""The codebase keeps its layers (README "Design"): imports point down only, and no cycles.

1. errors, messages, measurements, gains, config, presets, paths, atomic, video, signals, inputs,
   environment;
2. dynamics, trajectories, geometry (camera model, lens);
3. sim | rendering | perception | calibration | control | estimation (siblings: none imports
   another; control and estimation import neither mujoco nor cv2; perception never reads MjData);
4. sensors (joint sensors, cameras), plots;
5. experiment (setup, runner, recorder, metrics, results), calibrate, vision_check;
6. reproduction;  7. commands, cli.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "visionsync"

LAYER = {
    **dict.fromkeys(
        ("errors", "messages", "measurements", "gains", "config", "presets", "paths", "atomic", "video",
         "delay", "schedule", "signals", "inputs", "environment"),
        1,
    ),
    **dict.fromkeys(("dynamics", "trajectories", "geometry"), 2),
    **dict.fromkeys(("sim", "rendering", "perception", "calibration", "control", "estimation"), 3),
    **dict.fromkeys(("sensors", "plots"), 4),
    **dict.fromkeys(("experiment", "calibrate", "vision_check"), 5),
    **dict.fromkeys(("reproduction", "sweep"), 6),
    **dict.fromkeys(("commands", "cli"), 7),
}
#: Layer-3 siblings that must not import each other.
SIBLINGS = {"sim", "rendering", "perception", "calibration", "control", "estimation"}
#: Groups that must stay free of the simulator and of OpenCV (what a controller sees is a value).
PURE = {"control", "estimation"}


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
        if parts[0] in ("mujoco", "cv2") and group in PURE:
            pytest.fail(f"{path.name}: {group} must not import {parts[0]} (it sees only measurements)")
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


#: The scene's marker description: read once from the compiled scene at its initial state (what a
#: real cell knows of its markers from its drawings); its truth helpers serve scoring only.
SCENE_DESCRIPTION = {"markers.py"}


def test_perception_never_reads_the_simulator_state() -> None:
    """Perception sees images and a camera model; MjData (the true state) never reaches it."""
    for path in sorted((PACKAGE / "perception").rglob("*.py")):
        if path.name not in SCENE_DESCRIPTION:
            assert "MjData" not in path.read_text(), f"{path.name} reads MjData"


def test_no_import_cycle() -> None:
    """Module-level imports between visionsync modules form no cycle (none hidden by TYPE_CHECKING)."""
    graph: dict[str, set[str]] = {}
    for path in _modules():
        rel = path.relative_to(PACKAGE).with_suffix("")
        name = ".".join(("visionsync", *rel.parts)).removesuffix(".__init__")
        graph[name] = {m for m in _imports(path) if m.startswith("visionsync.")}
        text = path.read_text()
        hidden = any(f"if TYPE_CHECKING:\n    {kw} visionsync" in text for kw in ("from", "import"))
        assert not hidden, f"{path.name}: an import of visionsync kept quiet by TYPE_CHECKING"
    state: dict[str, int] = {}

    def visit(n: str, stack: list[str]) -> None:
        state[n] = 1
        for m in graph.get(n, ()):
            if m not in graph:
                continue
            if state.get(m) == 1:
                pytest.fail("import cycle: " + " -> ".join(stack[stack.index(m):] + [m]) if m in stack else m)
            if m not in state:
                visit(m, stack + [m])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])


#: The package's top level holds the value types and small shared helpers; applications (commands,
#: benchmarks, studies) live in subpackages. Budget of issue 17: at most 15 modules besides __init__.
TOP_LEVEL_BUDGET = 15


def test_top_level_holds_at_most_its_budget_of_modules() -> None:
    top = sorted(p.stem for p in PACKAGE.glob("*.py") if p.stem != "__init__")
    assert len(top) <= TOP_LEVEL_BUDGET, f"{len(top)} top-level modules: {', '.join(top)}"
    assert "bench" not in top  # an application: its parts sit with what they measure
