"""The command line as a user meets it: exit codes, one-line errors, nothing overwritten."""

from __future__ import annotations

import dataclasses
import json
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from task_texts import SHORT_TASK

from visionsync.cli import main
from visionsync.config import load_config, loads_config
from visionsync.environment import RECORDED_DISTRIBUTIONS, versions
from visionsync.presets import load_preset, preset_names, preset_text


def _write(tmp_path: Path, text: str, name: str = "cfg.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if "error:" in line]
    assert len(errors) == 1, err
    return errors[0]


def test_presets_list_and_show_round_trip(capsys: pytest.CaptureFixture[str]) -> None:
    """``presets show`` prints the resolved config: it reads back to the preset, and every
    top-level field with a value (TOML has no null: an absent occluder or object stays absent)
    is there, each section with all its defaults."""
    assert main(["presets"]) == 0
    listed = capsys.readouterr().out
    for name in preset_names():
        assert name in listed
        assert main(["presets", "show", name]) == 0
        out = capsys.readouterr().out
        cfg = load_preset(name)
        assert loads_config(out, name) == cfg
        shown = tomllib.loads(out)
        expected = {f.name for f in dataclasses.fields(cfg) if getattr(cfg, f.name) is not None}
        assert set(shown) == expected
        for section in ("timing", "controller", "estimator", "link"):
            obj = getattr(cfg, section)
            n_set = sum(getattr(obj, f.name) is not None for f in dataclasses.fields(obj))
            assert len(shown[section]) == n_set, section  # every default written out
        assert [len(s) for s in shown["sensors"]] == [len(dataclasses.fields(s)) for s in cfg.sensors]
        assert [next(iter(s)) for s in shown["sensors"]] == ["kind"] * len(cfg.sensors)  # the kind first
        assert {"adaptation", "robust", "coupling"} <= set(shown["controller"])
        assert out != preset_text(name)  # not the shipped file, which leaves defaults out
    assert main(["presets", "show", "nope"]) == 2
    assert "available: " in _one_line_error(capsys)


def test_run_writes_a_complete_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["run", str(_write(tmp_path, SHORT_TASK)), "--out", str(out), "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "channels.json",
        "config.toml",
        "control.csv",
        "figures",
        "metrics.json",
        "timeseries.npz",
    ]
    assert load_config(out / "config.toml") == load_config(tmp_path / "cfg.toml")
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["message"] == ""
    assert metrics["versions"] == json.loads(json.dumps(versions()))
    with np.load(out / "timeseries.npz", allow_pickle=False) as z:
        t = z["t"]
        assert t.shape == (201,) and np.allclose(np.diff(t), 1e-3)
        assert z["arm/error"].shape == (201, 2)
    # started on the trajectory, the arm stays within a micrometre of it (horizontal plane)
    assert metrics["metrics"]["rmse_x1_m_all"] < 1e-6
    assert len(list((out / "figures").glob("*.png"))) == 4
    assert not list(tmp_path.glob(".run.*"))  # no partial folder left behind


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("bogus = 1\n" + SHORT_TASK, "unknown key 'bogus'; valid keys: arms, controller, description"),
        (SHORT_TASK.replace('"single_arm"', '"no_such_scene"'), "unknown scene 'no_such_scene'; available: "),
        (
            SHORT_TASK.replace("[0.246, 0.472]", "[3.0, 0.0]").replace("t_f = 10.0", "t_f = 0.2"),
            "arm 'arm' at t = .* (out of reach|singularity margin)",
        ),
        (
            SHORT_TASK.replace("[[arms]]", "[timing]\nphysics_dt = 0.0003\ncontrol_dt = 0.001\n[[arms]]"),
            "integer multiple",
        ),
        (SHORT_TASK.replace("[[arms]]", "[controller]\nk_d = [800.0, -1.0]\n[[arms]]"), "positive definite"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, match: str
) -> None:
    out = tmp_path / "run"
    assert main(["run", str(_write(tmp_path, text)), "--out", str(out), "--quiet"]) == 2
    assert re.search(match, _one_line_error(capsys))
    assert not out.exists()


def test_existing_output_is_never_overwritten(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "precious.txt").write_text("keep me")
    assert main(["run", str(_write(tmp_path, SHORT_TASK)), "--out", str(out), "--quiet"]) == 2
    assert "already exists" in _one_line_error(capsys)
    assert [p.name for p in out.iterdir()] == ["precious.txt"]
    assert (out / "precious.txt").read_text() == "keep me"


def test_diverging_run_reports_and_keeps_what_it_computed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The joint-space gains of eq. (3.26) at a 5 ms control period: the digital loop is unstable
    # (K_d T / lambda_min(D) >> 2), the torque runs away within a few periods.
    text = (
        preset_text("joint_space")
        .replace("control_dt = 0.0001", "control_dt = 0.005")
        .replace("physics_dt = 0.0001", "physics_dt = 0.0005")
        .replace("record_dt = 0.001", "record_dt = 0.005")
    )
    out = tmp_path / "run"
    assert main(["run", str(_write(tmp_path, text)), "--out", str(out), "--quiet"]) == 3
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "diverged"
    assert "stopped at t = " in metrics["message"]
    stop = float(metrics["message"].split("t = ")[1].split(" s")[0])
    with np.load(out / "timeseries.npz", allow_pickle=False) as z:
        assert 0 < z["t"].size and z["t"][-1] <= stop + 1e-12
    assert "visionsync run: stopped at t = " in capsys.readouterr().err


@pytest.mark.slow
def test_reproduce_writes_summary_and_every_figure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary.pop("versions") == json.loads(json.dumps(versions()))
    assert set(summary) == {"joint_space", "task_space", "dual_arm", "pot_carry"}
    for study in summary.values():
        assert all(v == "ok" for v in study["status"].values())
        for entry in study["metrics"].values():
            assert set(entry) == {"thesis", "ours"}
            assert isinstance(entry["ours"], float)
    # every number of Tables 3.2, 3.3 and 4.2 is there
    assert len([k for k in summary["joint_space"]["metrics"] if k.startswith("rmse")]) == 6
    assert len([k for k in summary["task_space"]["metrics"] if k.startswith("rmse")]) == 6
    assert len([k for k in summary["dual_arm"]["metrics"] if k.startswith("rmse")]) == 16
    pot = summary["pot_carry"]["metrics"]
    # the point of ch. 5: synchronization cuts the synchronization error (here by > 10x)
    assert pot["max_abs_sync_error_m_sync"]["ours"] < 0.1 * pot["max_abs_sync_error_m_nosync"]["ours"]
    figures = sorted(p.stem for p in (out / "figures").glob("fig_*.png"))
    expected = (
        [f"fig_3_{i}" for i in range(3, 11)]
        + [f"fig_4_{i}" for i in range(3, 13)]
        + [f"fig_5_{i}" for i in range(5, 9)]
    )
    assert sorted(figures) == sorted(expected)
    table = capsys.readouterr().out
    assert "rmse_q1_deg_all" in table and "thesis" in table


def test_every_preset_is_valid_for_its_scene() -> None:
    from visionsync.experiment.setup import build_experiment

    for name in preset_names():
        cfg = load_preset(name)
        exp = build_experiment(cfg)
        assert [a.config.name for a in exp.arms] == [a.name for a in cfg.arms]
        assert exp.scene.timestep == cfg.timing.physics_dt


@pytest.mark.render
def test_run_video_replays_the_recorded_states(tmp_path: Path, gl: str) -> None:
    out = tmp_path / "run"
    cfg = _write(tmp_path, SHORT_TASK)
    assert main(["run", str(cfg), "--out", str(out), "--quiet", "--no-figures", "--video"]) == 0
    import cv2

    cap = cv2.VideoCapture(str(out / "video.mp4"))
    frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, frame = cap.read()
    cap.release()
    # 0.2 s at 30 frames/s, both ends included
    assert ok and frame.shape == (480, 640, 3) and frames == 7
    assert not list(out.glob(".*partial*"))


def test_run_video_with_an_unknown_camera_fails_before_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    args = ["run", str(_write(tmp_path, SHORT_TASK)), "--out", str(out), "--video", "--camera", "nope"]
    assert main(args) == 2
    assert "unknown camera 'nope'; available cameras: overhead" in _one_line_error(capsys)
    assert not out.exists()


def test_run_accepts_a_preset_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "no_such_preset", "--out", str(tmp_path / "r")]) == 2
    assert "presets: dual_arm, joint_space" in _one_line_error(capsys)


def test_version_verbose_prints_what_results_record(capsys: pytest.CaptureFixture[str]) -> None:
    from importlib import metadata

    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"visionsync {versions()['visionsync']}\n"
    for argv in (["--version", "--verbose"], ["-v", "--version"]):
        assert main(argv) == 0
        lines = dict(line.split(None, 1) for line in capsys.readouterr().out.splitlines())
        assert lines["python"] == ".".join(map(str, sys.version_info[:3]))
        for key, dist in RECORDED_DISTRIBUTIONS.items():
            assert lines[key] == metadata.version(dist)
        commit = versions()["git_commit"]
        assert lines["git_commit"] == (commit if commit else "none")
    if versions()["git_commit"] is not None:
        assert re.fullmatch(r"[0-9a-f]{40}", str(versions()["git_commit"]))


# ------------------------------------------------------------------ commands that answer at once
#: What the commands that answer at once must not import (the heavy stack: MuJoCo, OpenCV,
#: SciPy, filterpy, Matplotlib and the compiled loop).
HEAVY = ("mujoco", "cv2", "scipy", "filterpy", "matplotlib", "visionsync.experiment._hotloop")
_PROBE = """
import contextlib, io, json, sys
from visionsync.cli import main
out = io.StringIO()
try:
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        status = main(sys.argv[1:])
except SystemExit as exc:
    status = exc.code
print(json.dumps({"status": status, "printed": len(out.getvalue()),
                  "heavy": sorted(m for m in HEAVY if m in sys.modules),
                  "stack": sorted(m for m in ("numpy", "visionsync.config") if m in sys.modules)}))
""".replace("HEAVY", repr(HEAVY))


@pytest.mark.parametrize(("argv", "status"), [
    (["presets"], 0), (["scenes"], 0), (["--help"], 0), (["--version"], 0), (["run", "--help"], 0),
    (["run"], 2),  # argparse's refusal: a missing argument
    (["consistency", "x.toml", "--seeds", "1000000000"], 2),  # a count beyond its bound
    (["sweep", "--out", "o"], 2),  # a refusal of the command's own, before anything is read
    # a config or spec file that is not there, refused before the command's stack is imported
    (["run", "missing.toml", "--out", "o"], 2), (["consistency", "missing.toml"], 2),
    (["camera-error", "missing.toml", "--camera", "side"], 2), (["sweep", "missing.toml", "--out", "o"], 2),
    (["vision-check", "--config", "missing.toml"], 2), (["tune", "missing.toml"], 2),
    (["compare", "missing.toml", "--out", "o"], 2),
    (["calibrate", "--scene", "missing", "--camera", "side"], 2),  # a scene that is not there
    (["presets", "show", "missing"], 2),  # a preset that is not there
])
def test_the_commands_that_answer_at_once_import_nothing_heavy(argv: list[str], status: int,
                                                               tmp_path: Path) -> None:
    """In a fresh interpreter (nothing imported before), the listing commands, the help, the
    version and a bad input's refusal answer without MuJoCo, OpenCV, SciPy, filterpy, Matplotlib or
    the compiled loop; their wall time is measured in the closing note of issue 24, not here (a
    busy machine would make any bound flaky)."""
    import subprocess

    done = subprocess.run([sys.executable, "-c", _PROBE, *argv], capture_output=True, text=True,
                          cwd=tmp_path, check=True, timeout=600)
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["heavy"] == [], report
    if any(a.startswith("missing") for a in argv):  # not there: refused before NumPy and the config
        assert report["stack"] == [], report
    assert report["status"] == status
    assert report["printed"] > 0 or status != 0


def test_presets_and_scenes_list_what_their_configs_and_scenes_say(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The lists, read from the TOML and the scene files' headers alone, are what the configs and
    the scene definitions hold (a scene rebuilt from changed code without --build would differ)."""
    from visionsync.commands.scenes import scene_description
    from visionsync.paths import SCENE_DIR
    from visionsync.sim.scenes import SCENES

    assert main(["presets"]) == 0
    listed = dict(line.split(None, 1) for line in capsys.readouterr().out.splitlines())
    assert listed == {n: load_preset(n).description for n in preset_names()}
    assert main(["scenes"]) == 0
    shown = dict(line.split(None, 1) for line in capsys.readouterr().out.splitlines())
    for path in SCENE_DIR.glob("*.xml"):
        made = SCENES.get(path.stem)
        assert shown[path.stem] == (made.description if made is not None else "(hand-written)")
        assert scene_description(path) == shown[path.stem]


#: Which commands take which shared flag (where it makes sense: --out and --force where a command
#: writes a result, --workers where runs go to a pool, --quiet where it prints a report or a bar,
#: --max-cases where it counts runs).
SHARED = {
    "--out": {"run", "compare", "sweep", "tune", "consistency", "reproduce", "vision-check", "calibrate",
              "scenes", "camera-error", "validate-fast"},
    "--force": {"run", "compare", "sweep", "tune", "consistency", "reproduce", "vision-check", "calibrate",
                "camera-error", "validate-fast"},
    "--workers": {"compare", "sweep", "tune", "consistency", "reproduce", "validate-fast"},
    "--quiet": {"run", "compare", "sweep", "tune", "consistency", "reproduce", "vision-check", "calibrate",
                "camera-error", "validate-fast"},
    "--max-cases": {"sweep", "tune", "consistency"},
}


def _subcommands() -> dict[str, Any]:
    import argparse

    from visionsync.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_the_shared_flags_mean_the_same_thing_on_every_command() -> None:
    """One definition each (commands.args): the same type (bounds included), action and help
    wording on every command that takes it, and every command that should take it does."""
    from visionsync.commands.args import SHARED_FLAGS

    assert set(SHARED) == set(SHARED_FLAGS)
    commands = _subcommands()
    for flag, users in SHARED.items():
        have = {name for name, p in commands.items() if flag in p._option_string_actions}
        assert have == users, f"{flag}: taken by {sorted(have)}, meant for {sorted(users)}"
        actions = [commands[n]._option_string_actions[flag] for n in sorted(users)]
        kinds = {(type(a).__name__, getattr(a.type, "__name__", a.type), getattr(a.type, "maximum", None),
                  a.dest) for a in actions}
        assert len(kinds) == 1, f"{flag}: {kinds}"
        stems = {a.help.split(" (here:")[0].split(" (default")[0] for a in actions}
        assert len(stems) == 1, f"{flag}: {stems}"


@pytest.mark.parametrize("command", sorted(SHARED["--quiet"]))
def test_quiet_is_accepted_by_every_command_that_reports(command: str) -> None:
    """``reproduce --quiet`` was refused; every command that prints a report or a progress bar takes it."""
    p = _subcommands()[command]
    assert p._option_string_actions["--quiet"].help.startswith("print nothing but errors")


def test_the_parsers_constants_are_the_modules_they_stand_for() -> None:
    """What a command's parser states without importing its heavy module is that module's value."""
    from visionsync.commands.compare import ESTIMATORS
    from visionsync.comparison.compare import ESTIMATORS as COMPARED
    from visionsync.sweep import tune, tune_box
    from visionsync.sweep.tune_defaults import BOX_FACTOR, DEFAULT_PRESET, DEFAULT_TORQUE_MAX

    assert ESTIMATORS == COMPARED
    assert (tune.DEFAULT_PRESET, tune.DEFAULT_TORQUE_MAX, tune_box.BOX_FACTOR) == (
        DEFAULT_PRESET, DEFAULT_TORQUE_MAX, BOX_FACTOR)
