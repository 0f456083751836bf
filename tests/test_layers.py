"""The codebase keeps its layers (README "Design"): imports point down only, and no cycles.

1. errors, messages, measurements, gains, config, presets, paths, atomic, video, signals, inputs,
   environment;
2. dynamics, trajectories, geometry (camera model, lens);
3. sim | rendering | perception | calibration | control | estimation (siblings: none imports
   another; control and estimation import neither mujoco nor cv2; perception never reads MjData);
4. sensors (joint sensors, cameras), plots;
5. kinds (each sensor and estimator kind, one registered object apiece; the config's registry finds
   them by name, the one reference of the config layer that points up);
6. experiment (setup, runner, recorder, metrics, results), calibrate, vision_check;
7. reproduction, sweep, comparison (applications of the loop: the loop never imports them);
8. commands, cli.

And the plant seam: sensors see the plant only as a read-only ``PlantView``, the control tick
never imports MuJoCo or the scene, and no function of the package is longer than 80 lines.
"""

from __future__ import annotations

import ast
import functools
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
    **dict.fromkeys(("kinds",), 5),
    **dict.fromkeys(("experiment", "calibrate", "vision_check"), 6),
    **dict.fromkeys(("reproduction", "sweep", "comparison"), 7),
    **dict.fromkeys(("commands", "cli"), 8),
}
#: Layer-3 siblings that must not import each other.
SIBLINGS = {"sim", "rendering", "perception", "calibration", "control", "estimation"}
#: Groups that must stay free of the simulator and of OpenCV (what a controller sees is a value).
PURE = {"control", "estimation"}


@functools.cache
def _tree(path: Path) -> ast.Module:
    """The module's syntax tree, parsed once per session (many tests walk every module)."""
    return ast.parse(path.read_text())


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py"))


def _group(path: Path) -> str:
    rel = path.relative_to(PACKAGE)
    return rel.parts[0].removesuffix(".py")


def _imports(path: Path) -> set[str]:
    tree = _tree(path)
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


def test_the_loop_never_imports_the_comparison() -> None:
    """The comparison is an application beside the loop: it imports ``experiment``, never the
    other way round."""
    for path in sorted((PACKAGE / "experiment").rglob("*.py")):
        bad = sorted(m for m in _imports(path) if m.split(".")[:2] == ["visionsync", "comparison"])
        assert not bad, f"{path.name} imports the comparison: {', '.join(bad)}"


def test_the_registry_finds_the_kinds_by_name_in_their_folder_only() -> None:
    """The config layer reaches the kinds only through its registry, which imports the modules of
    ``visionsync/kinds`` by name on first use (a folder of plugins): no module of the config layer
    imports a kind, and the registry names no other package."""
    from visionsync.config import kinds as registry

    assert registry.KINDS_PACKAGE == "visionsync.kinds"
    for path in sorted((PACKAGE / "config").rglob("*.py")):
        bad = sorted(m for m in _imports(path) if m.split(".")[:2] == ["visionsync", "kinds"])
        assert not bad, f"{path.name} imports a kind: {', '.join(bad)}"
    source = (PACKAGE / "config" / "kinds.py").read_text()
    assert source.count("importlib.import_module(") == 2  # the folder, and each module of it


def test_the_kinds_never_import_the_loop_or_its_applications() -> None:
    """A kind is built by the loop's set-up; it imports the parts it builds, never the loop."""
    for path in sorted((PACKAGE / "kinds").rglob("*.py")):
        bad = sorted(m for m in _imports(path)
                     if m.split(".")[:2] in (["visionsync", "experiment"], ["visionsync", "comparison"]))
        assert not bad, f"{path.name} imports {', '.join(bad)}"


def test_sensors_never_import_estimation() -> None:
    """A sensor measures; what is made of its measurements is the estimators' (the whiteboard's
    rule): no sensor module imports ``visionsync.estimation``."""
    for path in sorted((PACKAGE / "sensors").rglob("*.py")):
        bad = sorted(m for m in _imports(path) if m.split(".")[:2] == ["visionsync", "estimation"])
        assert not bad, f"{path.name} imports estimation: {', '.join(bad)}"


#: The scene's marker description: read once from the compiled scene at its initial state (what a
#: real cell knows of its markers from its drawings); its truth helpers serve scoring only.
SCENE_DESCRIPTION = {"markers.py"}


def test_perception_never_reads_the_simulator_state() -> None:
    """Perception sees images and a camera model; MjData (the true state) never reaches it."""
    for path in sorted((PACKAGE / "perception").rglob("*.py")):
        if path.name not in SCENE_DESCRIPTION:
            assert "MjData" not in path.read_text(), f"{path.name} reads MjData"


def test_no_import_cycle() -> None:
    """Imports between visionsync modules form no cycle: every import counts, at module level, in a
    function, or for the type checker alone (``TYPE_CHECKING``: how a command module names the
    heavy types it imports only where it runs, so the parser is built without them), so no edge is
    hidden from the check."""
    graph: dict[str, set[str]] = {}
    for path in _modules():
        rel = path.relative_to(PACKAGE).with_suffix("")
        name = ".".join(("visionsync", *rel.parts)).removesuffix(".__init__")
        graph[name] = {m for m in _imports(path) if m.startswith("visionsync.")}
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
    # the walk saw the whole package (its modules and their edges), each module finished
    assert len(graph) >= 100 and sum(map(len, graph.values())) >= len(graph)
    assert set(state) == set(graph) and set(state.values()) == {2}


# ------------------------------------------------------------------ the plant seam
SENSORS = PACKAGE / "sensors"


def _functions(path: Path) -> list[ast.FunctionDef | ast.AsyncFunctionDef]:
    tree = _tree(path)
    return [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def test_sensors_see_the_plant_only_through_its_read_only_view() -> None:
    """A sensor is handed the plant's read-only ``PlantView``: no sensor module imports the MuJoCo
    scene (``visionsync.sim.scene``) or names the concrete ``SimView``, and every ``sample`` and
    ``expose`` takes ``view: PlantView`` (a recorded run played back, or hardware, fits the seam)."""
    checked = 0
    for path in sorted(SENSORS.rglob("*.py")):
        assert "visionsync.sim.scene" not in _imports(path), f"{path.name} imports the MuJoCo scene"
        assert "SimView" not in path.read_text(), f"{path.name} names SimView, not the PlantView seam"
        for fn in _functions(path):
            if fn.name in ("sample", "expose"):
                view = [a for a in fn.args.args if a.arg == "view"]
                assert view and ast.unparse(view[0].annotation or ast.Constant(None)) == "PlantView", (
                    f"{path.name}: {fn.name} must take view: PlantView"
                )
                checked += 1
    assert checked >= 7  # Sensor, IdealSensor, EncoderSensor, two cameras' sample and expose


def test_the_plant_view_offers_what_a_hardware_plant_could() -> None:
    """``PlantView`` names no MuJoCo type (time, joint state, named sites' positions, the state
    handed to a simulated sensor's own renderer); the compiled scene is ``SimulatedPlantView``'s,
    which only the simulated cameras' constructors take."""
    tree = ast.parse((PACKAGE / "sim" / "view.py").read_text())
    plant_view = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "PlantView")
    assert "mujoco" not in ast.unparse(plant_view)
    takers = sorted(str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py")
                    if "SimulatedPlantView" in p.read_text())
    assert takers == ["sensors/camera.py", "sensors/fast_camera.py", "sim/view.py"], takers


def test_the_tick_sees_the_physics_only_through_the_plant_seam() -> None:
    """The control tick imports neither MuJoCo nor the MuJoCo scene: it sees the ``Plant`` seam."""
    imports = _imports(PACKAGE / "experiment" / "tick.py")
    assert not {m for m in imports if m.split(".")[0] == "mujoco" or m == "visionsync.sim.scene"}


#: The longest a function of the package may be (the loop is a tick over its parts, a paragraph
#: a template filled from its numbers, a command its phases).
MAX_FUNCTION_LINES = 80


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_function_is_longer_than_80_lines(path: Path) -> None:
    long = [f"{fn.name} ({fn.end_lineno - fn.lineno + 1} lines)" for fn in _functions(path)
            if fn.end_lineno is not None and fn.end_lineno - fn.lineno + 1 > MAX_FUNCTION_LINES]
    assert not long, f"{path.name}: {', '.join(long)} > {MAX_FUNCTION_LINES} lines"


#: The loop's own package: the loop, its C twin, the recorder and metrics; applications sit beside it.
EXPERIMENT_BUDGET = 15


def test_experiment_holds_at_most_its_budget_of_modules() -> None:
    mods = sorted(p.stem for p in (PACKAGE / "experiment").glob("*.py") if p.stem != "__init__")
    assert len(mods) <= EXPERIMENT_BUDGET, f"{len(mods)} experiment modules: {', '.join(mods)}"


#: The package's top level holds the value types and small shared helpers; applications (commands,
#: benchmarks, studies) live in subpackages. Budget of issue 17: at most 15 modules besides __init__.
TOP_LEVEL_BUDGET = 15


def test_top_level_holds_at_most_its_budget_of_modules() -> None:
    top = sorted(p.stem for p in PACKAGE.glob("*.py") if p.stem != "__init__")
    assert len(top) <= TOP_LEVEL_BUDGET, f"{len(top)} top-level modules: {', '.join(top)}"
    assert "bench" not in top  # an application: its parts sit with what they measure


#: The feedback modes by name: presets of a comparison's columns (``comparison/rows.py``'s PRESETS).
MODE_NAMES = frozenset({"ideal", "encoder", "vision", "vision_only", "fused"})
#: Where a mode may be named: the presets' own table, the kinds, and the reader of old files.
MODE_HOMES = ("kinds/", "config/legacy.py", "comparison/rows.py")


def _strings(node: ast.AST) -> set[str]:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return {node.value}
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return set().union(*(_strings(e) for e in node.elts))
    return set()


def _is_mode(node: ast.AST) -> bool:
    return (isinstance(node, ast.Name) and node.id == "mode") or (isinstance(node, ast.Attribute)
                                                                   and node.attr == "mode")


def mode_checks(tree: ast.AST) -> list[str]:
    """What decides by a feedback mode's name: ``mode`` compared or used as an index, a literal of a
    camera mode's name compared (``"encoder"`` and ``"ideal"`` are sensor kinds too), a table keyed
    by three or more mode names."""
    out = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Compare):
            sides = [n.left, *n.comparators]
            named = set().union(*(_strings(s) for s in sides))
            if any(_is_mode(s) for s in sides) or named & (MODE_NAMES - {"encoder", "ideal"}):
                out.append(f"{n.lineno}: {ast.unparse(n)}")
        elif isinstance(n, ast.Subscript) and _is_mode(n.slice):
            out.append(f"{n.lineno}: {ast.unparse(n)}")
        elif isinstance(n, ast.Dict):
            keys: set[str] = set().union(*map(_strings, filter(None, n.keys)))
            if len(keys & MODE_NAMES) >= 3:
                out.append(f"{n.lineno}: a table keyed by modes")
    return out


def test_mode_checks_catches_each_form() -> None:
    src = ("if row.mode == 'x': pass\nif 'fused' in names: pass\nt = PRESETS[mode]\n"
           "c = {'ideal': 1, 'vision': 2, 'fused': 3}\nif kind == 'encoder': pass\n")
    assert [c.split(":")[0] for c in mode_checks(ast.parse(src))] == ["1", "2", "3", "4"]


def test_no_module_decides_by_a_feedback_modes_name_outside_the_presets_and_the_kinds() -> None:
    """Runs are assembled by what their sensor list holds (the kinds), a comparison's columns by
    their preset's data (:class:`~visionsync.comparison.rows.Preset`): no other module asks which
    of the five modes it is given."""
    found = {str(p.relative_to(PACKAGE)): checks for p in sorted(PACKAGE.rglob("*.py"))
             if not str(p.relative_to(PACKAGE)).startswith(MODE_HOMES)
             and (checks := mode_checks(_tree(p)))}
    assert not found, found


def test_building_an_experiment_climbs_only_where_the_config_asks_its_kinds() -> None:
    """``scripts/walk.py``: a call of ``build_experiment`` goes down the layers but where the
    config's registry asks a kind of its entries (the schedule's ticks: the one reference of the
    config layer that points up); the estimators build from their own layer (no callback of a
    kind's closure from estimation)."""
    import importlib.util

    from visionsync.presets import load_preset

    spec = importlib.util.spec_from_file_location("walk", PACKAGE.parent / "scripts" / "walk.py")
    assert spec is not None and spec.loader is not None
    walk = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(walk)
    rooms, climbs = walk.walk(load_preset("pot_carry_vision"), LAYER)
    assert {"experiment", "config", "kinds", "sensors", "estimation", "control", "sim"} <= set(rooms)
    assert climbs and all(a.startswith("config.") and b.startswith("kinds.") for a, b in climbs), climbs
