"""Faults a user meets at the edges (issue 10), each provoked, with its one line and exit status.

Classes: 1 outputs checked before the work; 2 signals; 3 no traceback for an expected fault;
4 environment (MUJOCO_GL); 5 negative comma lists on the command line; 6 no silent fallback.
(Class 8, the singularity pre-check, is in test_trajectories.py.) docs/faults.md is the table of
what the user sees. Faults root also meets are preferred: a path under a regular file, a file
where a folder must be, an existing result, /sys (read-only even for root), /dev/full.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import math
import os
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from task_texts import SHORT_TASK

from visionsync.atomic import OutputTarget, atomic_dir, atomic_files, unit_targets, write_text
from visionsync.calibration.files import (
    CALIBRATION_DIR,
    CameraCalibration,
    lens_mismatch,
    load_camera_model,
    read_calibration,
    write_calibration,
)
from visionsync.cli import NEGATIVE_VALUES, build_parser, main
from visionsync.config import CameraConfig, VisionConfig
from visionsync.errors import ConfigError, OutputError, OutputExistsError, WriteError
from visionsync.geometry.camera import CameraModel
from visionsync.presets import preset_text
from visionsync.signals import Terminated, deferred, handle_signals

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "calibration" / "pot_carry_overhead.yaml"


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if "error:" in line]
    assert len(errors) == 1, err
    assert not any("Traceback" in line for line in err), err
    return errors[0]


def _leftovers(folder: Path) -> list[str]:
    """Temporary files and folders left anywhere under ``folder``."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")
                  if ".partial" in p.name or p.name.endswith(".tmp.yaml") or "visionsync-probe" in p.name)


@pytest.fixture
def cfg(tmp_path: Path) -> Path:
    p = tmp_path / "cfg.toml"
    p.write_text(SHORT_TASK)
    return p


@pytest.fixture
def a_file(tmp_path: Path) -> Path:
    p = tmp_path / "a_file"
    p.write_text("not a folder")
    return p


# ------------------------------------------------------------- 1. outputs checked before the work
def _writing_commands(cfg: Path, out: Path) -> dict[str, list[str]]:
    """Every command that writes, with ``out`` as its output (each fails before any work)."""
    return {
        "run": ["run", str(cfg), "--out", str(out), "--quiet"],
        "reproduce": ["reproduce", "--out", str(out)],
        "reproduce --sensitivity": ["reproduce", "--sensitivity", "--out", str(out)],
        "vision-check": ["vision-check", "--out", str(out)],
        "calibrate": ["calibrate", "--scene", "pot_carry", "--camera", "overhead", "--out",
                      str(out / "c.yaml" if out.suffix != ".yaml" else out), "--quiet"],
        "scenes --build": ["scenes", "--build", "--out", str(out)],
    }


COMMANDS = list(_writing_commands(Path("c.toml"), Path("o")))


@pytest.mark.parametrize("command", COMMANDS)
def test_an_output_under_a_regular_file_is_refused_before_the_work(
    command: str, cfg: Path, a_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    t0 = time.process_time()  # CPU seconds: a busy machine does not stretch them
    assert main(_writing_commands(cfg, a_file / "out")[command]) == 2
    line = _one_line_error(capsys)
    assert f"'{a_file}' is a file, not a folder" in line, line
    assert time.process_time() - t0 < 5.0  # nothing simulated, rendered or calibrated
    assert a_file.read_text() == "not a folder"
    assert _leftovers(a_file.parent) == []


@pytest.mark.parametrize("command", ["run", "reproduce", "vision-check"])
def test_a_file_where_the_result_folder_must_be(
    command: str, cfg: Path, a_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(_writing_commands(cfg, a_file)[command]) == 2
    assert f"--out '{a_file}' is a file; a folder is needed here" in _one_line_error(capsys)
    assert a_file.read_text() == "not a folder"


def test_a_folder_where_the_calibration_file_must_be(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "c.yaml"
    folder.mkdir()
    args = ["calibrate", "--scene", "pot_carry", "--camera", "overhead", "--out", str(folder)]
    assert main(args) == 2
    assert f"--out '{folder}' is a folder; a file is needed here" in _one_line_error(capsys)


@pytest.mark.parametrize("command", ["run", "reproduce", "vision-check", "calibrate", "scenes --build"])
def test_a_folder_nothing_can_be_written_in(
    command: str, cfg: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """/sys is read-only for root too: the probe file cannot be created there."""
    probe = Path("/sys/visionsync-test")
    if not Path("/sys").is_dir() or _can_create(Path("/sys")):
        pytest.skip("no read-only /sys here")
    assert main(_writing_commands(cfg, probe / "out")[command]) == 2
    line = _one_line_error(capsys)
    assert "cannot be written: no file can be created in '/sys'" in line, line


def _can_create(folder: Path) -> bool:
    try:
        OutputTarget(folder / "x", "file").check()
    except OutputError:
        return False
    return True


def test_vision_check_never_overwrites_an_earlier_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "vc"
    out.mkdir()
    (out / "report.json").write_text('{"earlier": true}')
    assert main(["vision-check", "--out", str(out)]) == 2
    assert "already exists and is not empty; choose another, or use --force" in _one_line_error(capsys)
    assert (out / "report.json").read_text() == '{"earlier": true}'


@pytest.mark.parametrize("explicit", [True, False])
def test_calibrate_never_overwrites_a_calibration_file(
    explicit: bool, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Not a file given with --out, and (in a checkout) not the shipped default either."""
    if explicit:
        target = tmp_path / "mine.yaml"
        target.write_text("precious\n")
    else:
        if CALIBRATION_DIR != SHIPPED.parent or not SHIPPED.is_file():
            pytest.skip("not running from a checkout with the shipped calibration")
        target = SHIPPED
    before = (target.read_bytes(), target.stat().st_mtime_ns)
    args = ["calibrate", "--scene", "pot_carry", "--camera", "overhead", "--quiet"]
    assert main(args + (["--out", str(target)] if explicit else [])) == 2
    line = _one_line_error(capsys)
    assert f"'{target}' already exists; choose another, or use --force to replace it" in line
    assert (target.read_bytes(), target.stat().st_mtime_ns) == before
    assert _leftovers(target.parent) == []


def test_calibration_files_are_written_atomically(tmp_path: Path) -> None:
    cam = CameraModel("overhead", 640, 480, np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]),
                      np.zeros(5), np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 1.3]))
    paths = write_calibration(CameraCalibration(cam, True, {"applied_distortion": [0.0] * 5}),
                              tmp_path / "c.yaml")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.ros.yaml", "c.yaml"]
    assert paths[0].read_text().startswith("%YAML")  # YAML, though written under a .partial name
    assert np.array_equal(read_calibration(paths[0]).camera.K, cam.K)


def test_a_device_is_never_an_output_file(capsys: pytest.CaptureFixture[str]) -> None:
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    args = ["calibrate", "--scene", "pot_carry", "--camera", "overhead", "--out", "/dev/full", "--force"]
    assert main(args) == 2
    assert "--out '/dev/full' exists and is not a regular file" in _one_line_error(capsys)


def test_force_replaces_a_previous_result_only(
    cfg: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert main(["run", str(cfg), "--out", str(out), "--quiet", "--no-figures"]) == 0
    first = (out / "metrics.json").stat().st_mtime_ns
    assert main(["run", str(cfg), "--out", str(out), "--quiet", "--no-figures", "--force"]) == 0
    assert (out / "metrics.json").stat().st_mtime_ns != first
    assert _leftovers(tmp_path) == []
    capsys.readouterr()
    (out / "notes.txt").write_text("mine")  # no longer only a run folder: --force refuses
    assert main(["run", str(cfg), "--out", str(out), "--quiet", "--force"]) == 2
    assert "--force replaces only a previous result, and this folder also holds notes.txt" in (
        _one_line_error(capsys))
    assert (out / "notes.txt").read_text() == "mine"


def test_a_write_that_fails_during_the_work_leaves_nothing(
    cfg: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Disk full while the arrays are written: exit 4, one line naming the file, no folder."""

    def full(*args: Any, **kwargs: Any) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(np, "savez_compressed", full)
    out = tmp_path / "run"
    assert main(["run", str(cfg), "--out", str(out), "--quiet", "--no-figures"]) == 4
    line = _one_line_error(capsys)
    assert line == f"visionsync run: error: cannot write '{out / 'timeseries.npz'}': No space left on device"
    assert not out.exists() and _leftovers(tmp_path) == []


def test_atomic_dir_publishes_only_complete_folders(tmp_path: Path) -> None:
    out = tmp_path / "res"
    with pytest.raises(RuntimeError), atomic_dir(out) as tmp:
        write_text(tmp / "a.txt", "a")
        raise RuntimeError("the work failed")
    assert not out.exists() and _leftovers(tmp_path) == []
    with atomic_dir(out) as tmp:
        write_text(tmp / "a.txt", "a")
    with pytest.raises(OutputExistsError):
        OutputTarget(out, "dir").check()
    with atomic_dir(OutputTarget(out, "dir", force=True, owns=frozenset({"a.txt", "b.txt"}))) as tmp:
        write_text(tmp / "b.txt", "b")
    assert sorted(p.name for p in out.iterdir()) == ["b.txt"] and _leftovers(tmp_path) == []


# ------------------------------------------------------------------------------------ 2. signals
def test_sigterm_is_raised_like_ctrl_c_and_deferred_over_a_publish() -> None:
    with handle_signals():
        with pytest.raises(Terminated) as info:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)
        assert isinstance(info.value, KeyboardInterrupt) and info.value.signum == signal.SIGTERM
    with handle_signals():
        done = []
        with pytest.raises(KeyboardInterrupt):
            with deferred():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.2)
                done.append(True)  # the block finishes first
        assert done == [True]


@pytest.mark.parametrize(("exc", "status", "word"), [
    (KeyboardInterrupt(), 130, "interrupted (SIGINT)"),
    (Terminated(signal.SIGTERM), 143, "terminated (SIGTERM)"),
])
def test_an_interrupted_command_is_one_line(
    exc: BaseException, status: int, word: str, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch
) -> None:
    import visionsync.commands.presets as presets

    def stop(args: Any) -> int:
        raise exc

    monkeypatch.setattr(presets, "run", stop)
    assert main(["presets"]) == status
    assert capsys.readouterr().err.strip() == f"visionsync presets: {word}"


def _cli(*args: str, env: dict[str, str] | None = None, cwd: Path | None = None
         ) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "visionsync.cli", *args], cwd=cwd,
                            env={**os.environ, **(env or {})}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _proc_stat(pid: int) -> list[str] | None:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text.rsplit(")", 1)[1].split()


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            st = _proc_stat(int(d.name))
            if st is not None and int(st[1]) == pid:
                out.append(int(d.name))
    return out


def _cpu_seconds(pid: int) -> float:
    st = _proc_stat(pid)
    return (int(st[11]) + int(st[12])) / os.sysconf("SC_CLK_TCK") if st else 0.0


def _alive(pid: int) -> bool:
    st = _proc_stat(pid)
    return st is not None and st[0] not in ("Z", "X")


#: How long a test waits for a condition that a working command reaches [s]: generous, since a
#: busy machine only makes it later; a wait never assumes a speed.
PATIENCE_S = 600.0


def _wait_for(cond: Any, timeout: float = PATIENCE_S, what: str = "the condition") -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.05)


linux_only = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")


@linux_only
@pytest.mark.slow
@pytest.mark.parametrize(("hot_path", "duration"), [("python", 60.0), ("compiled", 600.0)])
def test_sigterm_during_a_run_leaves_nothing(tmp_path: Path, hot_path: str, duration: float) -> None:
    """On either loop (the C loop hands signals to Python every 1024 ticks; its run is longer, as
    it is ~10x faster)."""
    long = tmp_path / "long.toml"
    long.write_text(preset_text("pot_carry").replace("duration = 5.0", f"duration = {duration}"))
    out = tmp_path / "run"
    proc = _cli("run", str(long), "--out", str(out), "--quiet", "--hot-path", hot_path)
    _wait_for(lambda: _cpu_seconds(proc.pid) > 4.0, what="the run to simulate")  # imports, set-up done
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=PATIENCE_S)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "visionsync run: terminated (SIGTERM)"
    assert "Traceback" not in err
    assert not out.exists() and _leftovers(tmp_path) == []


@linux_only
@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM to the parent only", "SIGKILL of the parent"])
def test_reproduce_workers_end_with_their_parent(how: str, tmp_path: Path) -> None:
    out = tmp_path / "rep"
    proc = _cli("reproduce", "--out", str(out), "--no-figures", "--workers", "2")
    workers: list[int] = []

    def spawned() -> bool:
        workers[:] = [p for p in _children(proc.pid)
                      if "spawn_main" in Path(f"/proc/{p}/cmdline").read_text(errors="replace")]
        return len(workers) == 2

    _wait_for(spawned, what="two workers")
    _wait_for(lambda: all(_cpu_seconds(w) > 1.0 for w in workers), what="the workers to run studies")
    if how.startswith("SIGTERM"):
        os.kill(proc.pid, signal.SIGTERM)  # the parent only, not the process group
        _, err = proc.communicate(timeout=PATIENCE_S)
        assert proc.returncode == 143, err
        assert err.strip().splitlines()[-1] == "visionsync reproduce: terminated (SIGTERM)"
        assert "Traceback" not in err
        assert not out.exists() and _leftovers(tmp_path) == []
    else:  # no handler runs: the workers notice that their parent is gone
        os.kill(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=PATIENCE_S)
    _wait_for(lambda: not any(_alive(w) for w in workers), what="the workers to end")


def _kill_once_a_video_is_being_written(proc: subprocess.Popen[str], folder: Path) -> str:
    _wait_for(lambda: any(folder.rglob(".video.partial.mp4")) or proc.poll() is not None,
              what="a video being written")
    assert proc.poll() is None, "finished before the video was written"
    encoders = _children(proc.pid)  # the ffmpeg that writes the video
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=PATIENCE_S)
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    _wait_for(lambda: not any(_alive(p) for p in encoders), what="the encoder to end")
    return err.strip().splitlines()[-1]


@linux_only
@pytest.mark.slow
@pytest.mark.render
def test_run_video_is_written_before_the_folder_is_published(gl: str, tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(SHORT_TASK.replace("duration = 0.2", "duration = 8.0"))
    out = tmp_path / "run"
    proc = _cli("run", str(cfg), "--out", str(out), "--quiet", "--no-figures", "--video")
    assert _kill_once_a_video_is_being_written(proc, tmp_path) == "visionsync run: terminated (SIGTERM)"
    assert not out.exists() and _leftovers(tmp_path) == []


@linux_only
@pytest.mark.slow
@pytest.mark.render
def test_sigterm_during_vision_check_video_leaves_nothing(gl: str, tmp_path: Path) -> None:
    out = tmp_path / "vc"
    proc = _cli("vision-check", "--camera", "overhead", "--poses", "60", "--no-blobs", "--video",
                "--out", str(out))
    line = _kill_once_a_video_is_being_written(proc, tmp_path)
    assert line == "visionsync vision-check: terminated (SIGTERM)"
    assert not out.exists() and _leftovers(tmp_path) == []


# ---------------------------------------------------------- 3. no traceback for an expected fault
@pytest.mark.parametrize(("content", "match"), [
    (None, "config file '{p}' is a folder, not a file"),
    (b'name = "\xff"\n', "config file '{p}' is not UTF-8 text: byte 0xff on line 1"),
    ("missing", "config file '{p}' does not exist"),
])
def test_unreadable_config_files(
    content: bytes | str | None, match: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "cfg.toml"
    if content is None:
        p.mkdir()
    elif isinstance(content, bytes):
        p.write_bytes(content)
    assert main(["run", str(p), "--out", str(tmp_path / "out")]) == 2
    assert match.format(p=p) in _one_line_error(capsys)
    assert not (tmp_path / "out").exists()


def test_a_truncated_calibration_file_names_the_file_and_the_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cut = tmp_path / "cut.yaml"
    cut.write_text(SHIPPED.read_text()[:300])  # ends inside "distortion_coefficients"
    assert main(["vision-check", "--camera", "overhead", "--camera-model", str(cut),
                 "--out", str(tmp_path / "vc")]) == 2
    line = _one_line_error(capsys)
    assert f"calibration file '{cut}' is malformed: line 13: missing ':'" in line, line
    assert "exception set" not in line


@pytest.mark.parametrize(("args", "match"), [
    (["calibrate", "--views", "3"], "argument --views: must be an integer >= 8, got 3"),
    (["calibrate", "--max-tilt", "95"], "argument --max-tilt: must be a number in 0..60 deg, got 95"),
    (["calibrate", "--max-tilt", "nan"], "argument --max-tilt: must be a number in 0..60 deg"),
    (["calibrate", "--width", "0"], "argument --width: must be an integer >= 1, got 0"),
    (["calibrate", "--seed", "-1"], "argument --seed: must be an integer >= 0, got -1"),
    (["calibrate", "--check-poses", "-2"], "argument --check-poses: must be an integer >= 0"),
    (["calibrate", "--distortion", "inf"], "distortion must be finite numbers"),
    (["vision-check", "--poses", "0"], "argument --poses: must be an integer >= 1, got 0"),
    (["vision-check", "--seed", "x"], "argument --seed: expected an integer, got 'x'"),
    (["reproduce", "--workers", "0"], "argument --workers: must be an integer >= 1, got 0"),
    (["bench", "--ticks", "0"], "argument --ticks: must be an integer >= 1, got 0"),
    (["bench", "--repeats", "-3"], "argument --repeats: must be an integer >= 1, got -3"),
])
def test_numbers_are_range_checked_as_they_are_parsed(
    args: list[str], match: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    need = {"calibrate": ["--scene", "pot_carry", "--camera", "overhead", "--no-write"],
            "reproduce": ["--out", str(tmp_path / "r")]}.get(args[0], [])
    try:
        rc = main([args[0], *need, *args[1:]])
    except SystemExit as exc:  # argparse
        rc = int(exc.code or 0)
    assert rc == 2
    assert match in _one_line_error(capsys)


@pytest.mark.parametrize("command", ["vision-check", "calibrate"])
def test_a_resolution_beyond_the_offscreen_buffer_is_refused_before_any_map(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """16000 x 12000 px (within the bound of an image side, 16384: beyond it, T3): a distortion or
    rectification map would need ~2 GB."""
    args = {"vision-check": ["vision-check", "--camera", "overhead", "--resolution", "16000x12000",
                             "--distortion", "-0.2,0.05", "--out", str(tmp_path / "vc")],
            "calibrate": ["calibrate", "--scene", "pot_carry", "--camera", "overhead", "--width",
                          "16000", "--height", "12000", "--distortion", "-0.2", "--no-write"]}[command]
    t0 = time.process_time()  # CPU seconds: a busy machine does not stretch them
    assert main(args) == 2
    assert "resolution 16000x12000 exceeds the scene's offscreen buffer 1280x960" in _one_line_error(capsys)
    assert time.process_time() - t0 < 10.0


def test_debug_shows_the_traceback(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    missing = str(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="does not exist"):
        main(["--debug", "run", missing, "--out", str(tmp_path / "o")])
    with pytest.raises(ConfigError, match="does not exist"):
        main(["run", missing, "--out", str(tmp_path / "o"), "--debug"])
    monkeypatch.setenv("VISIONSYNC_DEBUG", "1")
    with pytest.raises(ConfigError, match="does not exist"):
        main(["run", missing, "--out", str(tmp_path / "o")])


def test_an_unforeseen_os_error_is_one_line_with_status_4(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import visionsync.commands.presets as presets

    def broken(args: Any) -> int:
        raise OSError(errno.EIO, os.strerror(errno.EIO), "/data/somewhere")

    monkeypatch.setattr(presets, "run", broken)
    assert main(["presets"]) == 4
    assert _one_line_error(capsys) == "visionsync presets: error: '/data/somewhere': Input/output error"


# ------------------------------------------------------------------------------ 4. environment
@pytest.mark.slow
def test_an_invalid_mujoco_gl_breaks_only_rendering(tmp_path: Path) -> None:
    env = {"MUJOCO_GL": "bogus"}
    version = _cli("--version", env=env)
    out, err = version.communicate(timeout=60)
    assert version.returncode == 0 and out.strip().startswith("visionsync ") and err == ""
    script = (
        "import sys; from visionsync.cli import main\n"
        "assert main(['presets']) == 0\n"
        "sys.exit(main(['vision-check', '--camera', 'overhead', '--poses', '1', '--out', "
        f"{str(tmp_path / 'v')!r}]))\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], env={**os.environ, **env},
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1
    assert ("visionsync vision-check: error: MUJOCO_GL='bogus' is not a valid value; use one of egl, "
            "osmesa, glfw, or unset it to try egl, then osmesa; installed here: ") in errors[0]
    assert not (tmp_path / "v").exists()


# ------------------------------------------------------------------ 5. negative comma lists
def _comma_options() -> list[tuple[str, str]]:
    """(command, option) of every option whose value is a comma list."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.choices and isinstance(a.choices, dict))
    found = []
    for name, p in sub.choices.items():  # type: ignore[union-attr]
        for action in p._actions:
            if isinstance(action.metavar, str) and "," in action.metavar:
                found.append((name, action.option_strings[-1]))
    return found


def test_every_comma_list_option_is_found() -> None:
    assert {("vision-check", "--distortion"), ("calibrate", "--distortion")} <= set(_comma_options())


@pytest.mark.parametrize(("command", "option"), _comma_options())
@pytest.mark.parametrize("value", ["-0.2,0.05,0,0,0", "-0.2", "-1e-3,2e-4", "-.5,-.1", "-0.2, 0.05"])
def test_a_comma_list_may_start_with_a_negative_number(command: str, option: str, value: str) -> None:
    need = {"calibrate": ["--scene", "s", "--camera", "c"]}.get(command, [])
    args = build_parser().parse_args([command, *need, option, value])
    assert getattr(args, option.lstrip("-").replace("-", "_")) == value


def test_options_are_still_options() -> None:
    for text in ("-v", "--out", "-x", "-0.2x"):
        assert not NEGATIVE_VALUES.match(text)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["vision-check", "--distortion", "--json"])


# ------------------------------------------------------------------------ 6. no silent fallback
@pytest.mark.parametrize("text", ["", "# only a comment\n", 'name = "x"\n'])
def test_a_config_without_scene_or_arms_is_refused(
    text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "c.toml"
    p.write_text(text)
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    line = _one_line_error(capsys)
    assert "missing required keys 'scene', 'arms'" in line
    assert ("(the config is empty)" in line) == ("name" not in text)


def test_a_file_with_a_preset_name_does_not_shadow_the_preset(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from visionsync.commands.run import config_from_argument

    monkeypatch.chdir(tmp_path)
    Path("joint_space").write_text(SHORT_TASK)
    assert main(["run", "joint_space", "--out", "o"]) == 2
    assert ("'joint_space' is both a preset and a file in the working directory; write ./joint_space "
            "for the file, or preset:joint_space for the preset") in _one_line_error(capsys)
    assert config_from_argument("./joint_space").name == "short"
    assert config_from_argument("preset:joint_space").name == "joint_space"
    Path("joint_space").unlink()
    Path("joint_space").mkdir()  # a folder of that name (an earlier run's) is no config
    assert config_from_argument("joint_space").name == "joint_space"


def test_a_video_camera_without_a_video_is_refused(
    cfg: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["run", str(cfg), "--out", str(tmp_path / "o"), "--camera", "overhead"]) == 2
    assert "--camera chooses the camera of the video: it needs --video" in _one_line_error(capsys)


def test_a_camera_table_needs_a_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "v.toml"
    p.write_text("[[cameras]]\nwidth = 320\n")
    assert main(["vision-check", "--config", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "missing required key 'name' in [cameras[0]]" in _one_line_error(capsys)


def _calibration(applied: list[float]) -> CameraCalibration:
    cam = CameraModel("overhead", 640, 480, np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]),
                      np.zeros(5), np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 1.3]))
    return CameraCalibration(cam, True, {"applied_distortion": applied})


def test_auto_never_measures_through_a_calibration_of_another_lens(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    barrel = (-0.2, 0.05, 0.0, 0.0, 0.0)
    calib = _calibration([0.0] * 5)
    assert lens_mismatch(calib, (0.0,) * 5) is None
    why = lens_mismatch(calib, barrel)
    assert why == ("it was made from frames through lens (0, 0, 0, 0, 0), these frames go through "
                   "(-0.2, 0.05, 0, 0, 0)")
    write_calibration(calib, tmp_path / "s_overhead.yaml", fmt="opencv")
    truth = CameraModel("overhead", 640, 480, calib.camera.K, np.asarray(barrel), calib.camera.R_world_cam,
                        calib.camera.p_world_cam)
    assert load_camera_model("auto", truth, calibration_dir=tmp_path, scene="s") is truth
    assert "not using" in caplog.text and "measuring with the ground-truth model" in caplog.text
    # Asked for by name, the file is used (the vision check warns of the lens).
    assert load_camera_model("calibration", truth, calibration_dir=tmp_path, scene="s") is not truth


def test_vision_check_auto_falls_back_to_the_truth_with_a_note(caplog: pytest.LogCaptureFixture) -> None:
    from visionsync.commands.vision_check import _auto_models

    if not SHIPPED.is_file():
        pytest.skip("no shipped calibration")
    barrel = (-0.2, 0.05, 0.0, 0.0, 0.0)
    cfg = VisionConfig(cameras=(CameraConfig(name="overhead", distortion=barrel),
                                CameraConfig(name="oblique", distortion=barrel)))
    fixed, notes = _auto_models(cfg)
    assert [c.model for c in fixed.cameras] == ["truth", "auto"]  # oblique has no calibration
    assert set(notes) == {"overhead"}
    assert "not used (it was made from frames through lens" in notes["overhead"]
    assert "measuring with the ground-truth model" in caplog.text
    same, none = _auto_models(VisionConfig(cameras=(CameraConfig(name="overhead"),)))
    assert none == {} and same.cameras[0].model == "auto"
    explicit = VisionConfig(cameras=(CameraConfig(name="overhead", distortion=barrel, model="calibration"),))
    assert _auto_models(explicit)[0] == explicit


def test_the_fault_table_is_linked_from_the_readme() -> None:
    assert (ROOT / "docs" / "faults.md").is_file()
    assert "docs/faults.md" in (ROOT / "README.md").read_text(encoding="utf-8")


# ================================================================================================
# The second round of fault trials (issue 14). Classes: R1 outputs that cannot eat data, R2 no
# corrupt result reported as success, R3 no work lost to a traceback, R4 no unbounded work, R5
# signals under every backend, R6 determinism, R7 messages that name the real cause.
# ================================================================================================
SPEC = "base = 'pot_carry_encoder'\n[grid]\n'link.delay' = [0.0, 0.01]\n"


@pytest.fixture
def old(tmp_path: Path) -> Path:
    """A folder of the user's that no command was asked to touch."""
    p = tmp_path / "old"
    p.mkdir()
    (p / "keep.txt").write_text("precious")
    return p


def _through_a_missing_folder(cfg: Path, spec: Path, old: Path) -> dict[str, list[str]]:
    """Every writing command with an output that resolves to ``old`` only once ``new`` exists."""
    out = str(old.parent / "new" / ".." / old.name)
    return {
        "run": ["run", str(cfg), "--out", out, "--quiet"],
        "compare": ["compare", "--out", out, "--quiet"],
        "tune": ["tune", "--budget", "1", "--out", out, "--quiet"],
        "reproduce": ["reproduce", "--out", out],
        "vision-check": ["vision-check", "--out", out],
        "sweep": ["sweep", str(spec), "--out", out, "--quiet"],
        "calibrate": ["calibrate", "--scene", "pot_carry", "--camera", "overhead", "--out",
                      out + "/keep.txt", "--quiet"],
    }


@pytest.mark.parametrize("command", list(_through_a_missing_folder(Path(), Path(), Path("o"))))
def test_r1_an_output_is_judged_by_its_real_path(
    command: str, cfg: Path, old: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--out new/../old`` is ``old`` (``new`` missing): refused, ``old`` intact, ``new`` never made."""
    spec = old.parent / "s.toml"
    spec.write_text(SPEC)
    t0 = time.process_time()  # CPU seconds: a busy machine does not stretch them
    assert main(_through_a_missing_folder(cfg, spec, old)[command]) == 2
    line = _one_line_error(capsys)
    assert f"(= '{old}" in line and "already exists" in line, line
    assert time.process_time() - t0 < 10.0  # before any work
    assert sorted(p.name for p in old.iterdir()) == ["keep.txt"]
    assert (old / "keep.txt").read_text() == "precious"
    assert not (old.parent / "new").exists() and _leftovers(old.parent) == []


def test_r1_a_symlinked_output_folder_is_the_folder_it_points_to(
    cfg: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    results = tmp_path / "results"
    results.symlink_to(scratch)  # results -> /scratch/...: empty
    assert main(["run", str(cfg), "--out", str(results), "--quiet", "--no-figures"]) == 0
    assert results.is_symlink() and (scratch / "metrics.json").is_file()
    assert main(["run", str(cfg), "--out", str(results / "run2"), "--quiet", "--no-figures"]) == 0
    assert (scratch / "run2" / "metrics.json").is_file() and _leftovers(tmp_path) == []
    capsys.readouterr()
    assert main(["run", str(cfg), "--out", str(results), "--quiet", "--no-figures"]) == 2
    assert f"--out '{results}' (= '{scratch}') already exists" in _one_line_error(capsys)


def test_r1_a_sweep_writes_only_into_its_own_real_folder(old: Path, tmp_path: Path) -> None:
    from visionsync.sweep import SerialBackend, loads_spec, run_sweep
    from visionsync.sweep.spec import Case

    def fake(job: Any) -> dict[str, Any]:
        return {"case": job.key, "status": "ok", "message": "", "metrics": {"max_abs_sync_error_m": 0.0}}

    spec = loads_spec(SPEC)
    with pytest.raises(OutputExistsError, match=r"\(= '.*old'\) already exists and is not empty"):
        run_sweep(spec, tmp_path / "new" / ".." / "old", backend=SerialBackend(1, fake), figures=False)
    assert sorted(p.name for p in old.iterdir()) == ["keep.txt"] and not (tmp_path / "new").exists()
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    (tmp_path / "results").symlink_to(scratch)
    res = run_sweep(spec, tmp_path / "results", backend=SerialBackend(1, fake), figures=False)
    assert res.path == scratch and len(list((scratch / "cases").glob("*.json"))) == 2
    assert isinstance(res.cases[0], Case) and (tmp_path / "results").is_symlink()


def test_r1_nothing_is_published_where_the_path_changed_since_the_check(tmp_path: Path) -> None:
    """Between the check and the publish: a result appears at a new path, or the link to the
    output folder is turned to another folder. Neither is replaced; nothing is left."""
    out = tmp_path / "res"
    with pytest.raises(WriteError, match="something was created there while the result was computed"):
        with atomic_dir(out) as tmp:
            write_text(tmp / "a.txt", "mine")
            out.mkdir()
            (out / "theirs.txt").write_text("theirs")
    assert [p.name for p in out.iterdir()] == ["theirs.txt"]
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (b / "data.txt").write_text("b's")
    link = tmp_path / "link"
    link.symlink_to(a)
    with pytest.raises(WriteError, match=rf"it led to '{a}' when checked and leads to '{b}' now"):
        with atomic_dir(OutputTarget(link, "dir", force=True)) as tmp:
            write_text(tmp / "a.txt", "mine")
            link.unlink()
            link.symlink_to(b)
    assert [p.name for p in b.iterdir()] == ["data.txt"] and list(a.iterdir()) == []
    assert _leftovers(tmp_path) == []
    target = OutputTarget(tmp_path / "f.txt", "file").check()
    (tmp_path / "f.txt").write_text("appeared")  # a file where none was: never linked over
    with pytest.raises(WriteError, match="something was created there"), atomic_files([target]) as tmps:
        tmps[0].write_text("mine")
    assert (tmp_path / "f.txt").read_text() == "appeared" and _leftovers(tmp_path) == []


def test_r1_a_unit_of_files_is_published_whole_with_its_manifest(tmp_path: Path) -> None:
    """Calibrate's files: all or none; a unit cut off while being published is replaced without
    --force, a complete one (or a file of the user's) never."""
    files = [tmp_path / "c.yaml", tmp_path / "c.ros.yaml", tmp_path / "c_coverage.png"]
    manifest = tmp_path / "c.manifest.json"
    with pytest.raises(WriteError, match="No space left on device"):
        with atomic_files(unit_targets(files, manifest), manifest={"produced_by": "test"}) as tmps:
            tmps[0].write_text("yaml")
            tmps[1].write_text("ros")
            raise WriteError(files[2], os.strerror(errno.ENOSPC))  # the figure: the disk is full
    assert list(tmp_path.iterdir()) == []  # nothing published, no temporary
    with atomic_files(unit_targets(files, manifest), manifest={"produced_by": "test"}) as tmps:
        for f, t in zip(files, tmps):
            t.write_text(f.name)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*(f.name for f in files), manifest.name])
    doc = json.loads(manifest.read_text())
    assert set(doc["files"]) == {f.name for f in files} and doc["produced_by"] == "test"
    with pytest.raises(OutputExistsError, match="c.yaml' already exists"):
        unit_targets(files, manifest)  # a complete calibration
    files[2].unlink()  # as a kill between two renames leaves it (the manifest is published first)
    assert len(unit_targets(files, manifest)) == 4  # an unfinished unit: replaced without --force
    files[0].write_text("edited by hand")
    with pytest.raises(OutputExistsError, match="c.yaml' already exists"):
        unit_targets(files, manifest)


def test_r1_a_failed_rename_puts_back_what_the_unit_replaced(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import visionsync.atomic as atomic

    files = [tmp_path / "c.yaml", tmp_path / "c.ros.yaml"]
    with atomic_files(unit_targets(files, tmp_path / "c.manifest.json"), manifest={}) as tmps:
        for t in tmps:
            t.write_text("previous")  # an earlier unit, its manifest listing it: --force replaces it
    previous = (tmp_path / "c.manifest.json").read_text()
    calls = []

    def failing(tmp: Path, dest: Path) -> None:
        calls.append(dest)
        if len(calls) == 3:
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        real_link(tmp, dest)

    real_link = atomic._link_into_place
    monkeypatch.setattr(atomic, "_link_into_place", failing)
    targets = unit_targets(files, tmp_path / "c.manifest.json", force=True)
    with pytest.raises(WriteError, match="Input/output error"):
        with atomic_files(targets, manifest={}) as tmps:
            for t in tmps:
                t.write_text("new")
    assert [f.read_text() for f in files] == ["previous", "previous"]
    assert (tmp_path / "c.manifest.json").read_text() == previous
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.manifest.json", "c.ros.yaml", "c.yaml"]


# ----------------------------------------------- R2. no corrupt result reported as success
def _full_disk_video(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every VideoFile's encoder writes to /dev/full (ENOSPC on every write), as on a full disk."""
    import visionsync.video as video

    init = video.VideoFile.__init__

    def on_full_disk(self: Any, path: Path, size: tuple[int, int], fps: float) -> None:
        Path(path).with_name(f".{Path(path).stem}.partial.mp4").symlink_to("/dev/full")
        init(self, path, size, fps)

    monkeypatch.setattr(video.VideoFile, "__init__", on_full_disk)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full")
def test_r2_a_video_the_encoder_could_not_finish_is_an_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from visionsync.video import VideoFile

    _full_disk_video(monkeypatch)
    frame = np.zeros((48, 64, 3), np.uint8)
    video = VideoFile(tmp_path / "v.mp4", (64, 48), 30.0)
    with pytest.raises(WriteError, match=r"cannot write '.*v.mp4': the video encoder failed.*No space left"):
        for _ in range(300):
            video.write(frame)
        video.close()
    assert list(tmp_path.iterdir()) == []  # no video, no temporary


@pytest.mark.render
@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full")
def test_r2_run_video_on_a_full_disk_says_so_and_publishes_nothing(
    gl: str, cfg: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    _full_disk_video(monkeypatch)
    out = tmp_path / "run"
    assert main(["run", str(cfg), "--out", str(out), "--quiet", "--no-figures", "--video"]) == 4
    captured = capsys.readouterr()
    assert "wrote" not in captured.out + captured.err and '"status"' not in captured.out
    errors = [ln for ln in captured.err.splitlines() if "error:" in ln]
    assert errors == [f"visionsync run: error: cannot write '{out / 'video.mp4'}': the video encoder "
                      "failed" + errors[0].split("failed", 1)[1]] and "No space left on device" in errors[0]
    assert not out.exists() and _leftovers(tmp_path) == []


@pytest.mark.slow
@pytest.mark.render
def test_r2_calibrate_publishes_all_its_files_or_none(
    gl: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The figure fails (disk full): no calibration without its figure; the rerun is not refused."""
    import visionsync.plots.calibration as plots

    def full(*args: Any, **kwargs: Any) -> None:
        raise WriteError(args[3], os.strerror(errno.ENOSPC))

    out = tmp_path / "c.yaml"
    args = ["calibrate", "--scene", "pot_carry", "--camera", "overhead", "--views", "8",
            "--check-poses", "0", "--out", str(out)]  # (no --quiet: its summary names the files)
    with monkeypatch.context() as m:
        m.setattr(plots, "coverage_figure", full)
        assert main(args) == 4
    assert "No space left on device" in _one_line_error(capsys)
    assert list(tmp_path.iterdir()) == []
    assert main(args) == 0
    names = ["c.manifest.json", "c.ros.yaml", "c.yaml", "c_coverage.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == names
    printed = capsys.readouterr().out
    assert all(f"wrote {tmp_path / n}" in printed for n in names)


# ------------------------------------------------------ R3. no work lost to a traceback
def _fast_vision(**changes: Any) -> dict[str, Any]:
    """The vision preset as a TOML mapping, fast sensing, 0.3 s, with ``changes`` (dotted keys)."""
    from visionsync.config import to_dict
    from visionsync.presets import load_preset
    from visionsync.sweep.keys import set_key

    data = to_dict(load_preset("pot_carry_vision"))
    set_key(data, "duration", 0.3)
    set_key(data, "object.t_f", 0.3)
    set_key(data, "sensors.side.sensing", "fast")
    for k, v in changes.items():
        set_key(data, k.replace("__", "."), v)
    return data


@pytest.mark.parametrize(("changes", "match"), [
    ({"link__delay": 0.3}, r"^link.delay = 0.3 s is not shorter than the run \(0.3 s\)$"),
    ({"link__delay": 0.2, "link__jitter": 0.1},
     r"^link.delay \+ jitter = 0.2 \+ 0.1 = 0.3 s is not shorter than the run \(0.3 s\): it would deliver"),
    ({"sensors__encoder__phase": 0.4}, r"^sensors\[encoder\].phase = 0.4 s is not shorter than the run"),
    ({"sensors__side__phase": 0.5},
     r"^sensors\[side\].phase \+ latency = 0.5 \+ 0.0166667 = 0.516667 s is not shorter than the run"),
    ({"sensors__side__latency": 0.1, "sensors__side__jitter": 0.25},
     r"^sensors\[side\].latency \+ jitter = 0.1 \+ 0.25 = 0.35 s is not shorter than the run"),
])
def test_r3_a_stream_that_would_deliver_nothing_is_refused_at_load(
    changes: dict[str, Any], match: str
) -> None:
    from visionsync.config import ExperimentConfig, from_dict

    with pytest.raises(ConfigError, match=match):
        from_dict(ExperimentConfig, _fast_vision(**changes))


def test_r3_a_stream_that_delivers_nothing_is_an_honest_result(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Every link message lost (loss = 1): the run is written, its link table has no row."""
    from visionsync.config import ExperimentConfig, dumps_config, from_dict

    p = tmp_path / "lost.toml"
    p.write_text(dumps_config(from_dict(ExperimentConfig, _fast_vision(link__loss=1.0))))
    out = tmp_path / "run"
    assert main(["run", str(p), "--out", str(out), "--quiet", "--no-figures"]) in (0, 3)
    assert (out / "link.csv").read_text().count("\n") == 1  # the header, no message
    assert json.loads((out / "metrics.json").read_text())["status"] in ("ok", "stopped", "diverged")


@pytest.mark.parametrize("command", ["run", "vision-check"])
def test_r3_config_values_pass_the_command_lines_range_checks(
    command: str, cfg: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from visionsync.config import ExperimentConfig, VisionConfig

    p = tmp_path / "seed.toml"
    if command == "run":
        p.write_text(cfg.read_text().replace("duration = 0.2", "duration = 0.2\nseed = -1"))
        args = ["run", str(p), "--out", str(tmp_path / "o")]
    else:
        p.write_text("seed = -1\n")
        args = ["vision-check", "--config", str(p), "--out", str(tmp_path / "o")]
    assert main(args) == 2
    assert _one_line_error(capsys).endswith("error: seed must be >= 0, got -1")
    for cls in (ExperimentConfig, VisionConfig):  # built in code, too
        with pytest.raises(ConfigError, match="seed must be >= 0, got -1"):
            cls(seed=-1)


_K_ROW = "camera_matrix: !!opencv-matrix\n   rows: 3"


@pytest.mark.parametrize(("edit", "match"), [
    ((_K_ROW, "camera_matrix: !!opencv-matrix\n   rows: 2"),
     r"camera_matrix says 2x3 \(6 values\) but its data holds 9; the header and the data disagree"),
    (("   cols: 5", "   cols: 4"), r"distortion_coefficients says 1x4 \(4 values\) but its data holds 5"),
    (("{fx}", ".nan"), r"camera_matrix holds a non-finite value \(nan at row 1, column 1\)"),
    (("{fx}", "-1.5"),
     r"camera_matrix fx \(row 1, column 1\) = -1.5 must be > 0 \(a focal length in pixels\)"),
    (("{cx}", "-3.5"), r"camera_matrix cx \(row 1, column 3\) = -3.5 must lie in the image"),
    (("image_width: 640", "image_width: 0"), "image_width and image_height must be > 0, got 0x480"),
])
def test_r3_a_calibration_file_is_checked_for_shape_finiteness_and_sign(
    edit: tuple[str, str], match: str, tmp_path: Path
) -> None:
    from visionsync.errors import CalibrationError

    if not SHIPPED.is_file():
        pytest.skip("no shipped calibration")
    text = SHIPPED.read_text()
    # fx and cx as the shipped file writes them (the first and third of camera_matrix's data)
    data = re.search(r"camera_matrix:.*?data: \[\s*([^,\s]+),\s*([^,\s]+),\s*([^,\s]+),", text, re.S)
    assert data is not None
    fx, _, cx = data.groups()
    edit = (edit[0].format(fx=fx, cx=cx), edit[1])
    assert edit[0] in text
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(CalibrationError, match=match):
        read_calibration(bad)


@pytest.mark.slow
@pytest.mark.render
def test_r3_compare_video_with_fast_sensing_replays_the_run(
    gl: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Fast sensing renders no pixels: the video is the recorded run rendered, not a crash."""
    from visionsync.config import ExperimentConfig, dumps_config, from_dict

    p = tmp_path / "fast.toml"
    p.write_text(dumps_config(from_dict(ExperimentConfig, _fast_vision(**{"estimator__base_bias": True}))))
    out = tmp_path / "cmp"
    assert main(["compare", str(p), "--out", str(out), "--video", "--quiet", "--allow-stopped"]) == 0
    videos = sorted((out / "videos").glob("*.mp4"))  # the best camera mode's sync run
    assert len(videos) == 1 and videos[0].stat().st_size > 1000, videos


# ------------------------------------------------------------- R4. no unbounded work
def _device_inputs(tmp_path: Path, cfg: Path) -> dict[str, tuple[list[str], str]]:
    """Each kind of input given a device or a pipe: (arguments, the input's name in the message)."""
    scene = tmp_path / "scene_zero.toml"
    scene.write_text(cfg.read_text().replace('scene = "single_arm"', 'scene = "/dev/zero"'))
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    out = str(tmp_path / "o")
    return {
        "config": (["run", "/dev/zero", "--out", out], "config file '/dev/zero' is a character device"),
        "config pipe": (["run", str(fifo), "--out", out], f"config file '{fifo}' is a named pipe"),
        "vision config": (["vision-check", "--config", "/dev/zero", "--out", out],
                          "config file '/dev/zero' is a character device"),
        "sweep spec": (["sweep", "/dev/zero", "--out", out], "sweep spec '/dev/zero' is a character device"),
        "scene": (["run", str(scene), "--out", out], "scene file '/dev/zero' is a character device"),
        "calibration": (["vision-check", "--camera", "overhead", "--camera-model", "/dev/zero", "--out", out],
                        "calibration file '/dev/zero' is a character device"),
    }


@linux_only
@pytest.mark.parametrize("kind", ["config", "config pipe", "vision config", "sweep spec", "scene",
                                  "calibration"])
def test_r4_only_a_regular_file_is_read_as_an_input(
    kind: str, cfg: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args, match = _device_inputs(tmp_path, cfg)[kind]
    t0 = time.process_time()  # CPU seconds: a busy machine does not stretch them
    assert main(args) == 2
    line = _one_line_error(capsys)
    assert match + ", not a regular file; only a file is read" in line, line
    assert time.process_time() - t0 < 10.0 and not (tmp_path / "o").exists()


def test_r4_an_input_beyond_its_size_cap_is_refused_unread(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from visionsync.inputs import MAX_TEXT_BYTES

    big = tmp_path / "big.toml"
    with open(big, "wb") as f:  # sparse: no disk used
        f.truncate(MAX_TEXT_BYTES + 1)
    assert main(["run", str(big), "--out", str(tmp_path / "o")]) == 2
    assert (f"config file '{big}' is 16,777,217 bytes (16 MiB), more than the 16,777,216 bytes (16 MiB) "
            "such a file may be (is it the right file?)") in _one_line_error(capsys)


def test_r4_every_output_and_docs_path_is_checked_before_the_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "adir"
    folder.mkdir()
    for docs, match in (("/dev/full", "--docs '/dev/full' exists and is not a regular file"),
                        (str(folder), f"--docs '{folder}' is a folder; a file is needed here")):
        if docs == "/dev/full" and not Path(docs).exists():
            continue
        t0 = time.process_time()  # CPU seconds: a busy machine does not stretch them
        assert main(["sweep", "--study", "packet_loss", "--quick", "--out", str(tmp_path / "s"),
                     "--docs", docs]) == 2
        assert match in _one_line_error(capsys)
        assert time.process_time() - t0 < 10.0 and not (tmp_path / "s").exists()
    out = tmp_path / "all"
    out.mkdir()
    (out / "boundary_layer").write_text("a file where the last study's folder goes")
    assert main(["sweep", "--study", "all", "--quick", "--out", str(out)]) == 2
    assert f"--out '{out / 'boundary_layer'}' is a file; a folder is needed here" in _one_line_error(capsys)
    assert sorted(p.name for p in out.iterdir()) == ["boundary_layer"]  # no study ran first


_HUGE = {
    "a step of 1e-300": ("[grid]\n'link.delay' = {start = 0.0, stop = 0.05, step = 1e-300}\n",
                         r"\[grid\] 'link.delay': the range 0..0.05 step 1e-300 gives 5e\+298 values"),
    "a range of 1e9 steps": ("[grid]\n'link.delay' = {start = 0.0, stop = 0.05, num = 1000000000}\n",
                             r"in 1000000000 steps gives 1,000,000,000 values"),
    "1e8 seeds": ("seeds = 100000000\n[grid]\n'link.delay' = [0.0]\n",
                  r"seeds = 100000000 gives 100,000,000 seeds"),
    "a sample of 1e8": ("[sample]\nn = 100000000\nranges = {'link.delay' = [0.0, 0.05]}\n",
                        r"\[sample\]: n = 100000000 gives 100,000,000 sample points"),
    "a grid of 255,000": ("seeds = 100\n[grid]\n'link.delay' = {start = 0.0, stop = 0.05, step = 0.001}\n"
                          "'controller.coupling.k_eps' = {start = 1.0, stop = 100.0, num = 50}\n",
                          r"has 255,000 cases \(51 x 50 grid values x 100 seeds\), more than the limit"),
}


@pytest.mark.parametrize("case", list(_HUGE))
def test_r4_a_sweep_counts_its_cases_before_expanding_them(case: str) -> None:
    from visionsync.sweep.spec import loads_spec

    text, match = _HUGE[case]
    t0 = time.process_time()  # CPU seconds: a busy machine does not stretch them
    with pytest.raises(ConfigError, match=match + r".*raise the limit with --max-cases N"):
        loads_spec("base = 'pot_carry_encoder'\n" + text)
    assert time.process_time() - t0 < 5.0
    if case == "a grid of 255,000":  # allowed when asked: counted, not built
        assert loads_spec("base = 'pot_carry_encoder'\n" + text, max_cases=300_000).size == 255_000


@pytest.mark.parametrize(("args", "match"), [
    (["--budget", "1000000"], "the tune would run 1,000,000 runs (--budget 1,000,000 candidates x "
                              "--seeds 1), more than the limit of 100,000"),
    (["--seeds", "5000"], "the tune would run 320,000 runs (--budget 64 candidates x --seeds 5,000)"),
    (["--seeds", "5000", "--max-cases", "1000000"], None),
])
def test_r4_a_tune_counts_its_runs_first(
    args: list[str], match: str | None, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import visionsync.sweep.tune as tune

    def stop(*a: Any, **k: Any) -> None:  # allowed: it would go on to the base config
        raise ConfigError("allowed")

    monkeypatch.setattr(tune, "default_base", stop)
    t0 = time.process_time()  # CPU seconds: a busy machine does not stretch them
    assert main(["tune", *args]) == 2
    line = _one_line_error(capsys)
    assert (match or "error: allowed") in line, line
    assert time.process_time() - t0 < 5.0


def test_r4_a_large_expansion_shows_progress(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    import logging

    import visionsync.sweep.spec as spec_module

    monkeypatch.setattr(spec_module, "PROGRESS_CASES", 4)
    spec = spec_module.loads_spec("base = 'pot_carry_encoder'\nseeds = 2\n[grid]\n"
                                  "'link.delay' = [0.0, 0.01]\n")
    with caplog.at_level(logging.INFO, logger="visionsync.sweep.spec"):
        assert len(spec_module.expand(spec)) == 4
    assert "checking 4 cases" in caplog.text


@linux_only
@pytest.mark.slow
def test_r4_sigterm_is_honoured_within_seconds_while_a_sweep_expands(tmp_path: Path) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text("base = 'pot_carry_encoder'\n[grid]\n'link.delay' = {start = 0.0, stop = 0.09999, "
                    "step = 0.000001}\n")  # 100,000 cases: allowed, minutes to check
    out = tmp_path / "o"
    proc = _cli("sweep", str(spec), "--out", str(out))
    _wait_for(lambda: _cpu_seconds(proc.pid) > 5.0, what="the sweep to expand")  # imports done
    reaped = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = _cpu_seconds(proc.pid)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=PATIENCE_S)
    assert proc.returncode == 143, err
    # honoured at once: the expansion (minutes of CPU) was not finished first; counted in CPU
    # seconds, which a busy machine does not stretch as it stretches the wall time
    now = resource.getrusage(resource.RUSAGE_CHILDREN)
    total = now.ru_utime + now.ru_stime - reaped.ru_utime - reaped.ru_stime
    assert total - cpu < 5.0, f"{total - cpu:.1f} CPU seconds after the signal"
    assert err.strip().splitlines()[-1] == "visionsync sweep: terminated (SIGTERM)"
    assert not out.exists()


# ------------------------------------------------------- R5. signals under every backend
def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        kids = _children(todo.pop())
        out += kids
        todo += kids
    return out


def _sweep_until_running(tmp_path: Path, backend: str) -> tuple[subprocess.Popen[str], list[str]]:
    """A sweep of 40 short cases in its own session, returned once its cases run (stderr so far)."""
    spec = tmp_path / "s.toml"
    spec.write_text("base = 'pot_carry_encoder'\n[grid]\n'link.delay' = {start = 0.0, stop = 0.039, "
                    "step = 0.001}\n")
    proc = subprocess.Popen([sys.executable, "-m", "visionsync.cli", "sweep", str(spec), "--out",
                             str(tmp_path / "o"), "--no-figures", "--backend", backend],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    assert proc.stderr is not None
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if "to run (" in line:
            break
    cases = tmp_path / "o" / "cases"
    _wait_for(lambda: any(cases.glob("*.json")) or proc.poll() is not None, what="a finished case")
    assert proc.poll() is None, "".join(lines)
    return proc, lines


@linux_only
@pytest.mark.slow
def test_r5_sighup_to_the_process_group_is_sigterm_in_the_pool_and_its_tracker(tmp_path: Path) -> None:
    """A closed terminal: the command, its workers and multiprocessing's resource tracker all get
    SIGHUP; no traceback (the tracker used to die and its successor printed five KeyErrors)."""
    proc, _ = _sweep_until_running(tmp_path, "local")
    family = _descendants(proc.pid)
    assert len(family) >= 3  # the resource tracker and two workers
    os.killpg(proc.pid, signal.SIGHUP)
    _, err = proc.communicate(timeout=PATIENCE_S)
    assert proc.returncode == 129, err
    assert err.strip().splitlines()[-1] == "visionsync sweep: terminated (SIGHUP)"
    assert "Traceback" not in err and "KeyError" not in err and "resource_tracker" not in err
    _wait_for(lambda: not any(_alive(p) for p in family), what="the pool and its tracker to end")


def _have_ray() -> bool:
    """Whether Ray is installed, asked without importing it (at collection, in every worker: the
    import costs a second and puts Ray's bundled packages on ``sys.path``)."""
    import importlib.util

    return importlib.util.find_spec("ray") is not None


@linux_only
@pytest.mark.slow
@pytest.mark.skipif(not _have_ray(), reason="Ray not installed (pip install '.[cluster]')")
@pytest.mark.parametrize(("how", "status"), [("SIGTERM to the command", 143),
                                             ("SIGHUP to the process group", 129),
                                             ("SIGKILL of the command", -9)])
def test_r5_under_ray_the_command_keeps_its_status_and_its_instance_ends(
    how: str, status: int, tmp_path: Path
) -> None:
    """Ray's own SIGTERM handler (a stack dump, exit 134) never runs; the local instance the
    command started ends with it, its agents too, whatever signal ends the command — SIGKILL
    included, through the guard process."""
    proc, _ = _sweep_until_running(tmp_path, "ray")
    family = _descendants(proc.pid)
    assert len(family) >= 4  # GCS, raylet, the agents, the guard
    sig = {"SIGTERM": signal.SIGTERM, "SIGHUP": signal.SIGHUP, "SIGKILL": signal.SIGKILL}[how.split()[0]]
    if "group" in how:
        os.killpg(proc.pid, sig)
    else:
        os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=PATIENCE_S)
    assert proc.returncode == status, err
    if status > 0:
        assert err.strip().splitlines()[-1] == f"visionsync sweep: terminated ({how.split()[0]})"
        assert "SIGTERM received at" not in err and "Traceback" not in err
    _wait_for(lambda: not any(_alive(p) for p in family), what="the Ray instance to end")


# ----------------------------------------------------------- R6. determinism as promised
def margin_task(job: Any) -> dict[str, Any]:
    """A tune's run from its config alone: stable below a latency that grows with Λ (so the thesis's
    and the tuned gains have margins of their own, found by k-section); error least at Λ = 20."""
    lam = job.config["controller"]["lambda"][0]
    latency = next(s["latency"] for s in job.config["sensors"] if s["kind"] == "camera")
    stable = latency <= 0.02 + 0.001 * lam
    err = 1e-3 * (1.0 + math.log(lam / 20.0) ** 2)
    return {"case": job.key, "status": "ok" if stable else "diverged", "message": "",
            "wall_s": 0.0, "metrics": {"max_abs_sync_error_m": err, "peak_torque_left_1_Nm": 10.0}}


def _tune_files(backend: Any, tmp: Path) -> dict[str, bytes]:
    from visionsync.sweep.tune import Conditions, default_base, run_tune
    from visionsync.sweep.tune_report import write_tune

    res = run_tune(default_base(), Conditions(latency=0.017), budget=6, backend=backend)
    write_tune(res, OutputTarget(tmp, "dir"))
    return {p.name: p.read_bytes() for p in tmp.iterdir()}


def test_r6_tune_gives_the_same_files_whatever_the_worker_count(tmp_path: Path) -> None:
    """The margins' k-section takes its points from a fixed batch, not from the pool's size."""
    from visionsync.sweep import SerialBackend

    files = [_tune_files(SerialBackend(n, margin_task), tmp_path / f"w{n}") for n in (1, 2, 3, 8)]
    assert all(f == files[0] for f in files[1:])
    margins = json.loads(files[0]["tune.json"])["margins"]
    assert margins["thesis"]["first_unstable_s"] < margins["tuned"]["first_unstable_s"] < 0.2  # searched


@pytest.mark.slow
def test_r6_tune_on_one_and_two_worker_processes_writes_the_same_bytes(tmp_path: Path) -> None:
    from visionsync.sweep.tune import HeldPool

    one = _tune_files(HeldPool(1, margin_task), tmp_path / "one")
    two = _tune_files(HeldPool(2, margin_task), tmp_path / "two")
    assert one == two and set(one) == {"tune.json", "tune.md"}


# -------------------------------------------------- R7. messages that name the real cause
@pytest.mark.parametrize(("gain", "match"), [
    ("[nan, 1.0]", r"controller.lambda\[0\] must be a finite number, got nan"),
    ("[[1.0, 0.0], [0.0, inf]]", r"controller.lambda\[1\]\[1\] must be a finite number, got inf"),
    ('["a", 1.0]', r"controller.lambda: expected array of numbers or array of arrays \(a matrix\)"),
])
def test_r7_a_bad_gain_names_the_entry_and_its_value(gain: str, match: str) -> None:
    from visionsync.config import loads_config

    with pytest.raises(ConfigError, match=match):
        loads_config(SHORT_TASK + f"\n[controller]\nlambda = {gain}\n")


def test_r7_a_path_the_system_refuses_is_named_with_its_cause(
    cfg: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A symbolic link loop, a name too long, a dangling link: exit 2 and what it is, for an input
    and for an output (a too-long input path was exit 4, a loop 'does not exist')."""
    monkeypatch.chdir(tmp_path)
    Path("loop1").symlink_to("loop2")
    Path("loop2").symlink_to("loop1")
    Path("gone.toml").symlink_to(tmp_path / "nowhere.toml")
    long = "a" * 300 + ".toml"
    cases = [
        (["run", "loop1", "--out", "o"], "config file 'loop1' is a symbolic link loop"),
        (["run", long, "--out", "o"], f"config file '{long}' is too long: it has a name of 305 bytes, "
                                      "more than the 255 the file system allows"),
        (["run", "gone.toml", "--out", "o"], f"config file 'gone.toml' is a symbolic link to "
                                             f"'{tmp_path / 'nowhere.toml'}', which does not exist"),
        (["run", str(cfg), "--out", "loop1/x"], "--out 'loop1/x' is a symbolic link loop"),
        (["run", str(cfg), "--out", "b" * 300], "is too long: it has a name of 300 bytes"),
    ]
    for args, match in cases:
        assert main(args) == 2, args
        line = _one_line_error(capsys)
        assert match in line, line
    assert sorted(os.listdir(tmp_path)) == ["cfg.toml", "gone.toml", "loop1", "loop2"]


def test_r7_a_camera_under_joint_feedback_is_not_silently_ignored(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """An old config's [[cameras]] under a joint feedback never closed the loop: the translation
    leaves them out, saying so in its one deprecation line; the run reads the joints alone."""
    import logging

    import tomli_w

    from visionsync.config import legacy_sections, load_config, unused_parts

    data = _fast_vision(estimator__kind="passthrough")
    old = {k: v for k, v in data.items() if k != "sensors"} | legacy_sections(data)
    old["feedback"]["kind"] = "ideal"
    del old["estimator"]["base_bias"]
    p = tmp_path / "ideal.toml"
    p.write_text(tomli_w.dumps(old))
    with caplog.at_level(logging.WARNING):
        cfg = load_config(p)
        assert main(["run", str(p), "--out", str(tmp_path / "o"), "--quiet", "--no-figures"]) in (0, 3)
    assert [s.kind for s in cfg.sensors] == ["ideal"] and unused_parts(cfg) == []
    lines = [r.getMessage() for r in caplog.records if "the old form" in r.getMessage()]
    assert len(lines) == 1 and "[[cameras]] 'side' left out: feedback 'ideal' never measured them" in lines[0]
    assert [s.kind for s in load_config(tmp_path / "o" / "config.toml").sensors] == ["ideal"]


def test_r7_relative_paths_in_a_config_are_read_against_its_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """scene = "scenes/mine.xml" beside the config: found from any working directory, and the
    config.toml the run writes runs from anywhere too."""
    from visionsync.paths import SCENE_DIR

    project = tmp_path / "project"
    (project / "scenes").mkdir(parents=True)
    (project / "scenes" / "mine.xml").write_text((SCENE_DIR / "single_arm.xml").read_text())
    (project / "scenes" / "textures").symlink_to(SCENE_DIR / "textures")
    (project / "cfg.toml").write_text(SHORT_TASK.replace('"single_arm"', '"scenes/mine.xml"'))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["run", str(project / "cfg.toml"), "--out", "run1", "--quiet", "--no-figures"]) == 0
    written = (elsewhere / "run1" / "config.toml").read_text()
    assert f'scene = "{project / "scenes" / "mine.xml"}"' in written
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(elsewhere / "run1" / "config.toml"), "--out", "run2", "--quiet",
                 "--no-figures"]) == 0


def _counting_task(job: Any) -> dict[str, Any]:
    raise AssertionError("no case may run before the sweep's inputs are checked")


_FAST_SIDE = "'sensors.side.sensing' = 'fast'\nscene = 'pot_carry_vertical'\n"


@pytest.mark.parametrize(("extra", "match"), [
    ("metrics = ['max_sync_error']\n",
     r"metrics names 'max_sync_error', which no run of this sweep reports; did you mean "
     r"'max_abs_sync_error_m'"),
    ("[set]\n" + _FAST_SIDE + "'sensors.side.model' = 'missing.yaml'\n",
     r"case 0 \(link.delay=0.0\): calibration file '.*missing.yaml' does not exist"),
    ("[set]\n" + _FAST_SIDE + "'sensors.side.width' = 320\n'sensors.side.height' = 240\n"
     "'sensors.side.model' = 'calibration'\n",
     r"calibration file '.*pot_carry_vertical_side.yaml' is for a 640x480 image but camera 'side' "
     r"renders 320x240"),
])
def test_r7_a_sweep_checks_its_metric_names_and_calibration_files_before_running(
    extra: str, match: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from visionsync.errors import CalibrationError
    from visionsync.sweep import SerialBackend, loads_spec, run_sweep

    calib = tmp_path / "calibration"
    calib.mkdir()
    cam = _calibration([0.0] * 5)
    cam = CameraCalibration(CameraModel("side", 640, 480, cam.camera.K, cam.camera.dist,
                                        cam.camera.R_world_cam, cam.camera.p_world_cam), True, cam.meta)
    write_calibration(cam, calib / "pot_carry_vertical_side.yaml", fmt="opencv")
    monkeypatch.setattr("visionsync.paths.CALIBRATION_DIR", calib)
    spec = loads_spec("base = 'pot_carry_vision'\n" + extra + "[grid]\n'link.delay' = [0.0, 0.01]\n",
                      root=tmp_path)
    with pytest.raises(ConfigError if "metrics" in extra else CalibrationError, match=match):
        run_sweep(spec, tmp_path / "o", backend=SerialBackend(1, _counting_task))
    assert not (tmp_path / "o").exists()


def test_r7_two_processes_cannot_write_one_sweep_at_once(tmp_path: Path) -> None:
    from visionsync.atomic import folder_lock
    from visionsync.sweep import SerialBackend, loads_spec, run_sweep

    spec = loads_spec(SPEC)
    out = tmp_path / "o"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from pathlib import Path; from visionsync.atomic import "
         f"folder_lock\nwith folder_lock(Path({str(out)!r}), 'x'):\n    print('held', flush=True)\n"
         "    time.sleep(3600)"], stdout=subprocess.PIPE, text=True)  # until killed below
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with pytest.raises(OutputError, match=rf"--out '{out}' is in use: another sweep \(process "
                           rf"{holder.pid}\) is writing there; wait until it ends"):
            run_sweep(spec, out, backend=SerialBackend(1, _counting_task), resume=True)
    finally:
        holder.kill()
        holder.communicate()
    assert os.listdir(out) == [".visionsync.lock"]  # what a killed holder leaves: nothing counts it
    with folder_lock(out, "--out"):
        pass  # the kernel released the killed process's lock


@pytest.mark.parametrize("preset", ["joint_space", "dual_arm", "pot_carry_encoder", "pot_carry_vision"])
def test_r7_the_metric_names_a_sweep_checks_are_those_runs_report(preset: str) -> None:
    """possible_metrics (what a spec's names are checked against) is what compute_metrics reports."""
    from visionsync.config import to_dict
    from visionsync.experiment.metrics import possible_metrics
    from visionsync.presets import load_preset
    from visionsync.sweep import CaseJob, run_case
    from visionsync.sweep.keys import set_key

    data = to_dict(load_preset(preset))
    set_key(data, "duration", 1.2)
    if "object" in data:
        set_key(data, "object.t_f", 1.2)
    if any(s["kind"] == "camera" for s in data["sensors"]):
        set_key(data, "sensors.side.sensing", "fast")
        set_key(data, "estimator.base_bias", True)  # fused: the preset's own estimation stops in 0.2 s
    row = run_case(CaseJob("m", data))
    assert row["status"] == "ok", row["message"]
    reported = set(row["metrics"])
    arms = [a["name"] for a in data["arms"]]
    n_params = 3 if data["controller"]["model"] == "planar3" else 5
    possible = possible_metrics(arms, dict.fromkeys(arms, data["controller"]["space"]), n_params, 1.2,
                                "object" in data)
    assert reported <= possible, sorted(reported - possible)
    force = {"max_abs_internal_force_N", "rms_internal_force_N"}  # a coupled scene's only
    missing = possible - reported
    assert missing <= (set() if "coupled" in data["scene"] else force), sorted(missing)


def test_r4_a_run_of_hours_is_announced_before_it_starts(
    cfg: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    import logging

    import visionsync.experiment.runner as runner

    def stop(*args: Any, **kwargs: Any) -> None:
        raise ConfigError("stopped before the first step")

    monkeypatch.setattr(runner, "simulate", stop)
    p = tmp_path / "long.toml"
    p.write_text(cfg.read_text().replace("duration = 0.2", "duration = 1e5"))
    with caplog.at_level(logging.WARNING):  # (--quiet would leave errors only)
        assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    assert ("short: 1e+09 control ticks (duration 100000 s / timing.control_dt 0.0001 s): a run of hours "
            "or more") in caplog.text


@linux_only
def test_a_signal_a_library_turns_into_its_own_error_still_ends_the_command(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """SIGTERM landing while ctypes converts an argument (as in EGL's eglMakeCurrent while a video
    renders) comes out as ``ctypes.ArgumentError``: the command still ends as SIGTERM asks, with
    its one line and status 143, not a traceback."""
    import ctypes
    import signal as sig

    import visionsync.commands.run as run_cmd

    class Arg:
        @classmethod
        def from_param(cls, obj: object) -> int:
            os.kill(os.getpid(), sig.SIGTERM)  # the handler raises here, inside the conversion
            return 0

    def run(args: object) -> int:
        libc = ctypes.CDLL(None)
        libc.abs.argtypes = [Arg]
        libc.abs(1)
        return 0

    monkeypatch.setattr(run_cmd, "run", run)
    assert main(["run", "single_arm", "--out", "unused"]) == 143
    assert capsys.readouterr().err.strip().splitlines() == ["visionsync run: terminated (SIGTERM)"]


# ================================================================================================
# The third round of fault trials (issue 24). Classes: T1 --force replaces only what the command
# wrote, T2 no publishing onto what cannot be renamed over, T3 every count bounded before it is
# expanded, T4 non-finite values in a sweep spec, T5 scripts are commands too, T6 messages and
# statuses that name the real cause; T7 (the table and its case files) is in test_sweep.py.
# ================================================================================================
def _dynamics_config(tmp_path: Path) -> Path:
    path = tmp_path / "dyn.toml"
    path.write_text(preset_text("pot_carry_vision").replace('kind = "kalman"', 'kind = "dynamics"', 1))
    return path


def _folder_commands(cfg: Path, spec: Path, dyn: Path, out: Path) -> dict[str, tuple[list[str], str]]:
    """Every command that writes a result folder, with ``out`` as it, and one of the names its
    results hold (not the key result every one holds)."""
    o = str(out)
    return {
        "run": (["run", str(cfg), "--out", o, "--quiet"], "config.toml"),
        "compare": (["compare", "--out", o, "--quiet"], "figures"),
        "tune": (["tune", "--budget", "1", "--out", o, "--quiet"], "tune.md"),
        "consistency": (["consistency", str(dyn), "--seeds", "2", "--out", o], "consistency.json"),
        "reproduce": (["reproduce", "--out", o], "figures"),
        "vision-check": (["vision-check", "--out", o], "error_vs_position.png"),
        "sweep": (["sweep", str(spec), "--out", o, "--quiet"], "results.csv"),
    }


@pytest.mark.parametrize("command", list(_folder_commands(Path(), Path(), Path(), Path())))
def test_t1_force_never_replaces_a_folder_the_command_did_not_write(
    command: str, cfg: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A folder that holds one of the command's names but not its key result (a user's
    ``config.toml``, a ``figures`` folder of notes) is no previous result: ``--force`` refuses it."""
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC)
    out = tmp_path / "mine"
    args, name = _folder_commands(cfg, spec, _dynamics_config(tmp_path), out)[command]
    out.mkdir()
    (out / name).write_text("precious")
    t0 = time.process_time()  # CPU seconds: a busy machine does not stretch them
    assert main([*args, "--force"]) == 2
    line = _one_line_error(capsys)
    assert "--force replaces only a previous result, and this folder is not one: it holds no " in line
    assert "(a JSON object), which every result of the command holds" in line, line
    assert time.process_time() - t0 < 10.0  # before any work
    assert os.listdir(out) == [name] and (out / name).read_text() == "precious"


def test_t1_force_never_replaces_a_file_the_command_did_not_write(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``calibrate --force --out README.md`` (any file of the user's, a YAML of another program
    too) is refused; an earlier calibration, recognised by its manifest or its header, is not."""
    from visionsync.calibrate.driver import output_targets
    from visionsync.calibrate.settings import CalibrateConfig

    notes = tmp_path / "README.md"
    notes.write_text((ROOT / "README.md").read_text())
    other = tmp_path / "other.yaml"
    other.write_text("%YAML:1.0\ncamera_name: other\nmeta:\n   produced_by: someone else\n")
    for mine in (notes, other):
        before = mine.read_bytes()
        assert main(["calibrate", "--scene", "pot_carry", "--camera", "overhead", "--out", str(mine),
                     "--force", "--quiet"]) == 2
        stem = mine.with_suffix("").name
        assert _one_line_error(capsys) == (
            f"visionsync calibrate: error: --out '{mine}': --force replaces only a file this command "
            f"wrote, and this one is not: no {stem}.manifest.json of visionsync calibrate lists it as it "
            "is now, and nothing in it shows that visionsync calibrate wrote it; choose another, or "
            "move it away first")
        assert mine.read_bytes() == before
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    for f in SHIPPED.parent.glob("pot_carry_overhead*"):
        (shipped / f.name).write_bytes(f.read_bytes())
    cfg = CalibrateConfig(scene="pot_carry", camera="overhead", out=shipped / SHIPPED.name, force=True)
    assert len(output_targets(cfg)) == 4  # listed by its manifest: an earlier calibration
    (shipped / "pot_carry_overhead_coverage.png").write_text("a user's picture now")
    with pytest.raises(OutputExistsError, match=r"coverage.png': --force replaces only a file this command"):
        output_targets(cfg)
    (shipped / "pot_carry_overhead.manifest.json").unlink()  # a calibration from before manifests
    (shipped / "pot_carry_overhead_coverage.png").unlink()
    (shipped / "pot_carry_overhead.ros.yaml").unlink()
    assert len(output_targets(dataclasses.replace(cfg, fmt="opencv", figure=False))) == 2  # its header


@pytest.mark.parametrize("command", ["run", "compare", "tune", "consistency", "reproduce", "vision-check"])
def test_t2_a_mount_point_as_the_result_folder_is_refused_before_the_work(
    command: str, cfg: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch
) -> None:
    """An empty mount point passed every check, the work ran, and the final rename failed (EBUSY),
    keeping nothing; now it is refused at once, with the reason and what to give instead."""
    import visionsync.atomic as atomic

    spec = tmp_path / "s.toml"
    spec.write_text(SPEC)
    mount = tmp_path / "mnt"
    mount.mkdir()
    monkeypatch.setattr(atomic, "is_mount_point", lambda path, st=None: Path(path) == mount)
    args, _ = _folder_commands(cfg, spec, _dynamics_config(tmp_path), mount)[command]
    t0 = time.process_time()  # CPU seconds: a busy machine does not stretch them
    assert main(args) == 2
    assert _one_line_error(capsys).endswith(
        f"error: --out '{mount}' is a mount point: a result is published by renaming it into place, and "
        f"a mounted folder cannot be renamed onto; give a new folder inside it (e.g. '{mount / 'result'}')")
    assert time.process_time() - t0 < 10.0 and os.listdir(mount) == []
    inside = mount / "result"  # what the message suggests works
    assert OutputTarget(inside, "dir").check().dest == inside


def test_t2_mount_points_are_found_by_their_device_and_a_sweep_writes_into_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import visionsync.atomic as atomic
    from visionsync.sweep import SerialBackend, loads_spec, run_sweep

    assert atomic.is_mount_point(Path("/"))  # the root: its own parent
    if Path("/proc/self").exists():
        assert atomic.is_mount_point(Path("/proc"))  # another device than '/'
    assert not atomic.is_mount_point(tmp_path) or os.path.ismount(tmp_path)
    assert not atomic.is_mount_point(tmp_path / "missing")
    bound = tmp_path / "bound.yaml"  # a bind-mounted file: the same rule, for a file
    bound.write_text("x")
    monkeypatch.setattr(atomic, "is_mount_point", lambda path, st=None: Path(path) == bound)
    with pytest.raises(OutputError, match=r"is a mount point: .* a mounted file cannot be renamed onto; "
                                          r"choose another path"):
        OutputTarget(bound, "file", force=True, ours=lambda p: None).check()
    mount = tmp_path / "mnt"
    mount.mkdir()
    monkeypatch.setattr(atomic, "is_mount_point", lambda path, st=None: Path(path) == mount)

    def fake(job: Any) -> dict[str, Any]:
        return {"case": job.key, "status": "ok", "message": "", "metrics": {"max_abs_sync_error_m": 0.0}}

    res = run_sweep(loads_spec(SPEC), mount, backend=SerialBackend(1, fake), figures=False)
    assert res.path == mount and len(list((mount / "cases").glob("*.json"))) == 2  # written into it


def _counts() -> list[tuple[str, str, Any]]:
    """Every count option of every command: (command, option, its type)."""
    import argparse

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return [(name, a.option_strings[0], a.type) for name, p in sub.choices.items() for a in p._actions
            if getattr(a.type, "__name__", "") == "count"]


def test_t3_every_count_a_user_gives_is_bounded_before_it_is_expanded(capsys: pytest.CaptureFixture[str]
                                                                       ) -> None:
    """On the command line: every count has a finite bound, refused one past it (one line, status
    2, before anything is read); in a config: the counts that size an allocation."""
    import argparse

    counts = _counts()
    assert {(c, o) for c, o, _ in counts} >= {("consistency", "--seeds"), ("sweep", "--workers"),
                                              ("vision-check", "--poses"), ("calibrate", "--views"),
                                              ("tune", "--budget"), ("bench", "--ticks")}
    for command, option, parse in counts:
        assert isinstance(parse.maximum, int) and parse.maximum < 2**64, (command, option)
        with pytest.raises(argparse.ArgumentTypeError, match=r"^must be an integer in \d+\.\.[\d,]+, got "):
            parse(str(parse.maximum + 1))
    with pytest.raises(SystemExit) as stop:
        main(["consistency", "x.toml", "--seeds", "1000000000"])  # was: 10 GB in 23 s, SIGTERM ignored
    assert stop.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "visionsync consistency: error: argument --seeds: must be an integer in 1..10,000,000, got "
        "1,000,000,000")
    from visionsync.config import loads_config

    poses = r"^poses must be at most 100,000 \(arm poses\), got 1,000,000,000$"
    with pytest.raises(ConfigError, match=poses):
        VisionConfig(poses=10**9)
    many = preset_text("pot_carry_vision").replace('kind = "camera"', 'kind = "camera"\nsubframes = 10000')
    subframes = r"subframes must be at most 64 \(renders per exposure\), got 10,000$"
    with pytest.raises(ConfigError, match=subframes):
        loads_config(many)


def test_t3_consistency_counts_its_runs_and_their_memory_before_the_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dyn = str(_dynamics_config(tmp_path))
    t0 = time.process_time()  # CPU seconds: a busy machine does not stretch them
    assert main(["consistency", dyn, "--seeds", "1000000"]) == 2
    assert _one_line_error(capsys) == (
        "visionsync consistency: error: --seeds 1,000,000 runs more than the limit of 100,000; lower "
        "--seeds, or raise the limit with --max-cases N")
    assert main(["consistency", dyn, "--seeds", "10000000", "--max-cases", "10000000"]) == 2
    line = _one_line_error(capsys)
    assert re.match(r"visionsync consistency: error: --seeds 10,000,000: every run's statistics are kept at "
                    r"once, ~0\.\d\d MiB each, ~[\d.]+ GiB in all, more than half the [\d.]+ GiB available; "
                    r"lower --seeds or shorten the run$", line), line
    assert time.process_time() - t0 < 10.0  # counted, never listed


@pytest.mark.parametrize(("where", "spec", "args", "line"), [
    ("--set", SPEC, ["--set", "sensors.side.rate=nan"],
     "--set 'sensors.side.rate' = nan: a config value must be a finite number; nan and inf are not config "
     "values"),
    ("[set]", "base = 'pot_carry_encoder'\n[set]\nduration = inf\n[grid]\n'link.delay' = [0.0]\n", [],
     "{spec} [set] 'duration' = inf: a config value must be a finite number; nan and inf are not config "
     "values"),
    ("[grid]", "base = 'pot_carry_encoder'\n[grid]\n'link.delay' = [0.0, nan]\n", [],
     "{spec} [grid] 'link.delay' = nan (in [0.0, nan]): a config value must be a finite number; nan and inf "
     "are not config values"),
    ("[[cases]]", SPEC + "[[cases]]\n'controller.coupling.beta' = [-inf, 75.0]\n", [],
     "{spec} [[cases]] 0 'controller.coupling.beta' = -inf (in [-inf, 75.0]): a config value must be a "
     "finite number; nan and inf are not config values"),
])
def test_t4_a_non_finite_value_in_a_sweep_spec_is_one_line(
    where: str, spec: str, args: list[str], line: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Was: a traceback from the spec's hash (JSON refuses NaN), before any validation."""
    path = tmp_path / "s.toml"
    path.write_text(spec)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), *args]) == 2
    assert _one_line_error(capsys) == f"visionsync sweep: error: {line.format(spec=path)}"
    assert not (tmp_path / "o").exists()


def _script(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*args], capture_output=True, text=True, cwd=ROOT, timeout=PATIENCE_S,
                          env={**os.environ, **(env or {})}, check=False)


@pytest.mark.parametrize(("argv", "status", "line"), [
    (["lock_sync.py", "requirements/missing.lock"], 2,
     "lock_sync.py: error: lock file 'requirements/missing.lock' does not exist"),
    (["lock_sync.py", "requirements"], 2,
     "lock_sync.py: error: lock file 'requirements' is a folder, not a file"),
    (["lock_sync.py", "README.md"], 2,
     "lock_sync.py: error: lock file 'README.md' pins no package (NAME==VERSION lines)"),
    (["lock_sync.py", "--bogus", "x.lock"], 2,
     "lock_sync.py: error: unknown option '--bogus'; usage: lock_sync.py [--check] LOCK [OTHER_LOCK ...]"),
    (["reproduce_digest.py", "--check", "tests/data/missing"], 2,
     "reproduce_digest.py: error: reference 'tests/data/missing.json' does not exist"),
    (["reproduce_digest.py", "--check", "tests/data/reproduce_reference", "--workers", "0"], 2,
     "reproduce_digest.py: error: argument --workers: must be an integer >= 1, got 0"),
    (["reproduce_digest.py", "--write", "README.md/x"], 2,
     f"reproduce_digest.py: error: --write 'README.md/x.json' cannot be created: '{ROOT / 'README.md'}' is a "
     "file, not a folder"),
    (["camera_targets.py", "--out", "README.md"], 2,
     "camera_targets.py: error: --out 'README.md': --force replaces only a file this command wrote, and this "
     "one is not: it is not JSON; choose another, or move it away first"),
    (["camera_targets.py", "--out", "o.json", "--only", "sonar"], 2, None),
    (["camera_targets.py", "--out", "o.json", "--workers", "100000"], 2,
     "camera_targets.py: error: argument --workers: must be an integer in 1..256, got 100,000"),
    (["lock.sh", "--bogus"], 2, "lock.sh: error: unknown argument(s) '--bogus'; usage: bash scripts/lock.sh "
     "[--upgrade]"),
    (["install.sh", "now"], 2, "install.sh: error: it takes no arguments (got 'now'); LOCK=main|test, "
     "EDITABLE=1 and VISIONSYNC_UNLOCKED=1 choose what it installs"),
])
def test_t5_every_script_refuses_bad_input_in_one_line(argv: list[str], status: int, line: str | None
                                                       ) -> None:
    """Scripts are commands too: a bad input is one line naming it and the cause, a nonzero status,
    no traceback, nothing written."""
    script = ROOT / "scripts" / argv[0]
    run = ["bash", str(script)] if script.suffix == ".sh" else [sys.executable, str(script)]
    env = {"LOCK": "main"} if argv[0] == "install.sh" else None
    done = _script(*run, *argv[1:], env=env)
    err = done.stderr.strip().splitlines()
    assert done.returncode == status, done.stderr
    assert "Traceback" not in done.stderr and err, done.stderr
    assert err[-1] == line if line is not None else err[-1].startswith(f"{argv[0]}: error: "), err
    assert not (ROOT / "o.json").exists()


@pytest.mark.parametrize(("change", "line"), [
    (("rate = 60.0", "rate = 1e-9"),
     "sensors[side].rate = 1e-09 Hz gives a frame every 1e+09 s, not shorter than the run (0.3 s): the "
     "camera would see one frame at most; raise the rate"),
    (("latency = 0.016666666666666666", "latency = 1e9"),
     "sensors[side].latency = 1e+09 s is not shorter than the run (0.3 s)"),
    (('name = "side"', 'name = "side"\njitter = 1e9'),
     "sensors[side].latency + jitter = 0.0166667 + 1e+09 = 1e+09 s is not shorter than the run (0.3 s): it "
     "would deliver nothing"),
    (('name = "side"', 'name = "side"\njitter = 0.05'),  # within the run: the window, jitter named as such
     "estimator.window = 0.05 s is shorter than sensors[side]'s latency + jitter 0.0166667 + 0.05 s plus its "
     "period 0.0166667 s: its frames would all be too late; set window >= 0.0833333 s"),
])
def test_t6_a_check_names_the_real_cause(change: tuple[str, str], line: str) -> None:
    """A camera's rate, latency or jitter beyond the run was reported as the dynamics filter's window
    ("set estimator.window >= 1e+09 s"), and jitter as latency; each stream is now checked against the
    run first, and the window's message names each part of the delay."""
    from visionsync.config import loads_config

    text = preset_text("pot_carry_vision").replace('kind = "kalman"', 'kind = "dynamics"\nwindow = 0.05', 1)
    text = text.replace("duration = 5.0", "duration = 0.3").replace(*change)
    with pytest.raises(ConfigError) as info:
        loads_config(text, "c")
    assert str(info.value) == line


def test_t6_consistency_exits_3_when_its_runs_did_not_finish_ok(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """As every command: a run that diverged is status 3 (was 0 when every run diverged), the
    statistics and consistency.json written, the stderr line naming the seeds and the cause."""
    import visionsync.comparison.consistency as consistency

    def diverged(cfg: Any) -> dict[str, Any]:
        t = np.array([0.6, 0.7, 0.6, 0.7])
        est = {"estimates/t": t, "estimates/arm": np.array([0.0, 0.0, 1.0, 1.0]),
               "estimates/nees": np.full(4, 4.0), "estimates/error": np.zeros((4, 4))}
        d = {a.name: (t[:2], np.zeros((2, 2))) for a in cfg.arms}
        return {"seed": cfg.seed, "status": "diverged", "message": "stopped at t = 0.71 s: runaway torque",
                "est": est, "nis": {}, "d": d}

    monkeypatch.setattr(consistency, "_one", diverged)
    out = tmp_path / "c"
    assert main(["consistency", str(_dynamics_config(tmp_path)), "--seeds", "2", "--workers", "1",
                 "--out", str(out)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["visionsync consistency: every run did not finish ok (seed 0, 1; seed 0: stopped at t = "
                   "0.71 s: runaway torque); the statistics are over what they recorded"]
    assert json.loads((out / "consistency.json").read_text())["status"] == ["diverged", "diverged"]


def test_t6_a_failed_write_of_a_unit_names_the_file_not_its_temporary(tmp_path: Path) -> None:
    """calibrate's figure is saved atomically into the unit's temporary: a full disk there named
    '.c_coverage.png.XXXX.partial'; now the file the user will look for."""
    from visionsync.atomic import atomic_write

    files = [tmp_path / "c.yaml", tmp_path / "c.ros.yaml", tmp_path / "c_coverage.png"]

    def full(path: Path) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(WriteError) as info:
        with atomic_files(unit_targets(files, tmp_path / "c.manifest.json"), manifest={}) as tmps:
            tmps[0].write_text("yaml")
            atomic_write(tmps[2], full)  # as save_figure writes the coverage figure
    assert str(info.value) == f"cannot write '{files[2]}': No space left on device"
    with pytest.raises(WriteError) as info:
        with atomic_files(unit_targets(files, tmp_path / "c.manifest.json"), manifest={}) as tmps:
            # an error that names the temporary (as open() and os.link do): mapped as well
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmps[1]))
    assert str(info.value) == f"cannot write '{files[1]}': No space left on device"
    assert _leftovers(tmp_path) == [] and sorted(os.listdir(tmp_path)) == []


def test_t6_a_signal_after_the_result_was_published_says_what_was_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """calibrate's files published, then SIGTERM during the world-error check: the line was a bare
    "terminated", which reads as "nothing written"; and a SIGTERM once the command has finished
    (the interpreter's teardown) ended the process with no line at all."""
    import visionsync.commands.presets as presets

    files = [tmp_path / "c.yaml", tmp_path / "c.ros.yaml"]

    def publish_then_stop(args: Any) -> int:
        with atomic_files(unit_targets(files, tmp_path / "c.manifest.json"), manifest={}) as tmps:
            for t in tmps:
                t.write_text("complete")
        raise Terminated(signal.SIGTERM)  # as in compare_camera_models, after the files

    monkeypatch.setattr(presets, "run", publish_then_stop)
    assert main(["presets"]) == 143
    assert capsys.readouterr().err.strip().splitlines() == [
        f"visionsync presets: terminated (SIGTERM) after writing {files[0]}, {files[1]}, "
        f"{tmp_path / 'c.manifest.json'}, which are complete; the rest of the command did not run"]
    code = ("import os, signal, sys\nfrom visionsync import cli\nreal = cli.ignore_signals\n"
            "def then_signal():\n    real()\n    os.kill(os.getpid(), signal.SIGTERM)\n"
            "    print('exiting', flush=True)\n"
            "cli.ignore_signals = then_signal\nsys.argv = ['visionsync', '--version']\ncli.console()\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=PATIENCE_S)
    assert (done.returncode, done.stdout.splitlines()) == (0, ["visionsync 0.1.0", "exiting"]), done.stderr


def test_t6_an_install_without_a_c_compiler_says_so_for_the_compiled_loop(tmp_path: Path) -> None:
    """scripts/install.sh's header promises it: pip -q hides setup.py's own note, so the script says
    why the compiled hot path is missing and how to get it."""
    text = (ROOT / "scripts" / "install.sh").read_text()
    functions = "\n".join(re.findall(r"^(?:lost|compiled_note)\(\) \{\n.*?^\}$", text, re.M | re.S))
    bare = tmp_path / "bin"  # a PATH without cc or gcc
    bare.mkdir()
    for tool in ("sed",):
        (bare / tool).symlink_to(f"/usr/bin/{tool}")
    script = f"{functions}\nPATH={bare} compiled_note /bin/false\nlost gcc libegl1"
    done = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=PATIENCE_S,
                          check=True)
    assert done.stderr.strip() == (
        "note: the compiled hot path was not built (no C compiler is installed: neither cc nor gcc): runs "
        "use the Python loop, the same results about 10x slower (timing.hot_path = \"compiled\" is refused); "
        "install gcc, libc6-dev and python3.11-dev (apt-get install gcc libc6-dev python3.11-dev) and run "
        "scripts/install.sh again")
    assert done.stdout.strip() == "the compiled hot path (runs use the Python loop) and camera rendering"
