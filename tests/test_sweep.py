"""Sweeps: specs and dotted keys, case hashes, the folder and its table, resuming, crashes,
backends (serial, local spawn pool, Ray), figures, the built-in studies and the command line."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from visionsync.cli import main
from visionsync.config import to_dict
from visionsync.errors import ConfigError, OutputExistsError
from visionsync.presets import load_preset
from visionsync.sweep import (
    BackendError,
    CaseJob,
    LocalBackend,
    RayBackend,
    SerialBackend,
    expand,
    loads_spec,
    read_csv,
    run_case,
    run_sweep,
    spec_hash,
)
from visionsync.sweep.keys import display_value, get_key, set_key
from visionsync.sweep.spec import case_hash
from visionsync.sweep.studies import STUDIES, get_study, update_docs
from visionsync.sweep.studies.analysis import crossing
from visionsync.sweep.studies.base import StudyReport
from visionsync.sweep.studies.packet_loss import loss_rate
from visionsync.sweep.table import have_parquet

BASE = "base = 'pot_carry_encoder'\n"


def fake_task(job: CaseJob) -> dict[str, Any]:
    """A task with metrics from the config alone (no simulation): delay above 30 ms 'diverges'."""
    delay = job.config["link"]["delay"]
    k = job.config["controller"]["coupling"]["k_eps"][0]
    status = "diverged" if delay > 0.03 else "ok"
    return {
        "case": job.key,
        "status": status,
        "message": "stopped" if status != "ok" else "",
        "wall_s": 0.0,
        "metrics": {
            "max_abs_sync_error_m": 1e-3 * (1 + delay * 100) / k**0.5 + 1e-5 * job.config["seed"],
            "rms_sync_error_m": delay,
        },
    }


def crash_task(job: CaseJob) -> dict[str, Any]:
    """Kills its worker process on the case with a 2 ms delay (a crash in native code, say)."""
    if abs(job.config["link"]["delay"] - 0.002) < 1e-12:
        os._exit(7)
    return fake_task(job)


def env_task(job: CaseJob) -> dict[str, Any]:
    """Reports the worker's MUJOCO_GL, and whether mujoco was imported by the time the task ran."""
    row = fake_task(job)
    row["message"] = f"{os.environ.get('MUJOCO_GL')} {'mujoco' in sys.modules}"
    return row


def _spec(extra: str = "", grid: str = '"link.delay" = [0.0, 0.01, 0.04]') -> Any:
    return loads_spec(BASE + extra + f"\n[grid]\n{grid}\n")


# ------------------------------------------------------------------ dotted keys
def test_set_and_get_dotted_keys_with_broadcast() -> None:
    d = to_dict(load_preset("pot_carry_encoder"))
    set_key(d, "link.delay", 0.02)
    set_key(d, "controller.coupling.k_eps", 30.0)  # a number fills the vector
    set_key(d, "arms.1.q0_offset_deg", [1.0, 2.0])
    set_key(d, "controller.lambda", [[5.0, 0.0], [0.0, 6.0]])
    assert get_key(d, "link.delay") == 0.02
    assert get_key(d, "controller.coupling.k_eps") == [30.0, 30.0]
    assert get_key(d, "arms.1.q0_offset_deg") == [1.0, 2.0]
    set_key(d, "controller.lambda", 7.0)  # a matrix: its diagonal
    assert get_key(d, "controller.lambda") == [[7.0, 0.0], [0.0, 7.0]]
    assert display_value([[7.0, 0.0], [0.0, 7.0]]) == 7.0
    assert display_value([1.0, 2.0]) == "[1.0,2.0]"
    assert display_value("none") == "none"


@pytest.mark.parametrize(
    ("grid", "match"),
    [
        (
            '"link.dealy" = [1.0]',
            r"unknown config key 'link.dealy'; did you mean 'link.delay'.*valid keys in \[link\]: "
            r"burst_loss, delay",
        ),
        ('"controller.coupling.kk_eps" = [1.0]', "did you mean 'controller.coupling.k_eps'"),
        ('"cameras.0.rate" = [30.0]', r"the base config has 0 entries in cameras"),
        ('"arms.2.elbow" = ["up"]', r"2 entries in arms \(index 0..1\)"),
        ('"controller" = [1]', "is a table; sweep one of its keys"),
        ('"seed" = [1, 2]', "give the sweep's seeds"),
        ('"link.delay" = []', r"'link.delay' is empty"),
        ('"link.delay" = ["a lot"]', r"case \(link.delay='a lot', seed 0\): link.delay must be a number"),
        ('"link.delay" = [-0.01]', r"link.delay must be >= 0, got -0.01"),
        ('"link.loss" = [1.5]', r"link.loss must be a probability"),
        ('"controller.coupling.kind" = ["both"]', r"must be one of 'none', 'cross'"),
    ],
)
def test_bad_sweep_keys_and_values_are_one_line_errors(grid: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match) as info:
        expand(_spec(grid=grid))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            BASE + "gird = 1\n",
            r"unknown key 'gird'; did you mean 'grid'\? \(valid keys: name, description, base",
        ),
        ("[grid]\n'link.delay' = [0.0]\n", "missing required key 'base'"),
        (BASE, r"the sweep has no cases: give \[grid\], \[\[cases\]\] or \[sample\]"),
        (BASE + "[grid]\n", r"\[grid\] is empty"),
        (BASE + "seeds = 0\n[grid]\n'link.delay' = [0.0]\n", "seeds must be a count >= 1"),
        (
            BASE + "[sample]\nmethod = 'sobol'\nn = 10\nranges = {'link.delay' = [0.0, 0.1]}\n",
            r"power of 2; got 10 \(use 8 or 16\)",
        ),
        (BASE + "[sample]\nn = 4\nranges = {'link.delay' = [0.1, 0.0]}\n", "low must be below high"),
        (
            BASE + "[sample]\nn = 4\nrange = {'link.delay' = [0.0, 0.1]}\n",
            "unknown key 'range'; did you mean 'ranges'",
        ),
        (
            BASE + "[set]\n'link.delay' = 0.01\n[grid]\n'link.delay' = [0.0]\n",
            r"'link.delay' is given in both \[set\] and \[grid\]",
        ),
        (
            "base = 'no_such_preset'\n[grid]\n'link.delay' = [0.0]\n",
            "no config file and no preset; presets: ",
        ),
        (BASE + "[grid]\n'link.delay' = {start = 0.0, stop = 0.1}\n", r"a range is \{start, stop, step\}"),
    ],
)
def test_bad_specs_are_refused_at_load(text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        expand(loads_spec(text))


def test_grid_cases_and_sample_cross_and_unquoted_dotted_keys_work() -> None:
    spec = loads_spec(
        BASE
        + """
seeds = 2
[[cases]]
controller.coupling.kind = "none"
[[cases]]
controller.coupling.kind = "cross"
[grid]
link.delay = {start = 0.0, stop = 0.02, step = 0.005}
[sample]
method = "sobol"
n = 4
seed = 3
ranges = {"controller.coupling.beta" = [25.0, 300.0]}
log = ["controller.coupling.beta"]
"""
    )
    assert spec.swept_keys == ["controller.coupling.kind", "link.delay", "controller.coupling.beta"]
    assert spec.grid["link.delay"] == (0.0, 0.005, 0.01, 0.015, 0.02)
    cases = expand(spec)
    assert len(cases) == 2 * 5 * 4 * 2
    betas = sorted({c.params["controller.coupling.beta"] for c in cases})
    assert len(betas) == 4 and all(25.0 <= b <= 300.0 for b in betas)
    assert expand(spec) == cases  # seeded: the same sample every time
    assert [c.number for c in cases] == list(range(len(cases)))
    assert {c.seed for c in cases} == {0, 1}
    assert all(c.config.seed == c.seed for c in cases)


def test_case_hash_is_the_resolved_config_and_duplicates_merge() -> None:
    text = (
        BASE
        + """
[[cases]]
"controller.coupling.k_eps" = 10.0
[[cases]]
"controller.coupling.k_eps" = [10.0, 10.0]
[[cases]]
"controller.coupling.k_eps" = 20.0
"""
    )
    spec = loads_spec(text)
    cases = expand(spec)
    assert len(cases) == 2  # 10 and [10, 10] resolve to the same config
    d = to_dict(cases[0].config)
    assert case_hash(d) == cases[0].key
    assert case_hash({**d, "name": "other", "description": "x"}) == cases[0].key
    assert case_hash({**d, "seed": 1}) != cases[0].key
    assert spec_hash(spec) == spec_hash(loads_spec(text))  # the same spec loaded again


def test_base_file_is_read_beside_the_spec(tmp_path: Path) -> None:
    from visionsync.config import dumps_config
    from visionsync.sweep import load_spec

    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "base.toml").write_text(dumps_config(load_preset("pot_carry_encoder")))
    (tmp_path / "sub" / "s.toml").write_text("base = 'base.toml'\n[grid]\n'link.delay' = [0.0]\n")
    spec = load_spec(tmp_path / "sub" / "s.toml")
    assert spec.name == "s" and spec.base == load_preset("pot_carry_encoder")


# ------------------------------------------------------------------ the folder, resuming
def test_serial_sweep_writes_rows_table_and_resumes(tmp_path: Path) -> None:
    spec = _spec(
        "seeds = 2\n", '"link.delay" = [0.0, 0.01, 0.04]\n"controller.coupling.k_eps" = [10.0, 40.0]'
    )
    out = tmp_path / "s"
    res = run_sweep(spec, out, backend=SerialBackend(1, fake_task), figures=False)
    assert res.counts == {"ok": 8, "diverged": 4, "error": 0, "failed": 0}
    assert len(list((out / "cases").glob("*.json"))) == 12
    rows = read_csv(out / "results.csv")
    assert list(rows[0])[:7] == [
        "link.delay",
        "controller.coupling.k_eps",
        "seed",
        "status",
        "message",
        "case",
        "max_abs_sync_error_m",
    ]
    assert [r["case"] for r in rows] == [c.key for c in res.cases]
    assert rows[0]["link.delay"] == "0.0" and rows[0]["controller.coupling.k_eps"] == "10.0"
    assert float(rows[1]["max_abs_sync_error_m"]) == pytest.approx(1e-3 / math.sqrt(10) + 1e-5)
    assert {r["status"] for r in rows if float(r["link.delay"]) > 0.03} == {"diverged"}
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["spec_hash"] == spec_hash(spec) and len(manifest["cases"]) == 12
    # the stored spec runs again to the same hash
    from visionsync.sweep import load_spec

    assert spec_hash(load_spec(out / "sweep.toml")) == spec_hash(spec)  # the stored spec reruns as is

    # killed half-way: remove some rows; --resume runs only those
    for f in sorted((out / "cases").glob("*.json"))[:5]:
        f.unlink()
    calls: list[str] = []

    def counting(job: CaseJob) -> dict[str, Any]:
        calls.append(job.key)
        return fake_task(job)

    res2 = run_sweep(spec, out, backend=SerialBackend(1, counting), resume=True, figures=False)
    assert len(calls) == 5 and res2.skipped == 7 and res2.ran == 5
    assert (out / "results.csv").read_text() == _csv_of(res)

    with pytest.raises(
        OutputExistsError, match=r"holds this sweep's results \(12 cases done\); use --resume"
    ):
        run_sweep(spec, out, backend=SerialBackend(1, fake_task))
    other = _spec(grid='"link.delay" = [0.0, 0.02]')
    with pytest.raises(
        OutputExistsError,
        match=r"holds the results of another sweep .*--resume continues only "
        r"the same spec",
    ):
        run_sweep(other, out, backend=SerialBackend(1, fake_task), resume=True)
    res3 = run_sweep(other, out, backend=SerialBackend(1, fake_task), force=True, figures=False)
    assert len(list((out / "cases").glob("*.json"))) == len(res3.cases) == 2


def _csv_of(res: Any) -> str:
    from visionsync.sweep.table import csv_text, table_rows

    return csv_text(*table_rows(res.spec.swept_keys, res.cases, res.rows))


def test_out_that_holds_something_else_is_refused(tmp_path: Path) -> None:
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "notes.txt").write_text("mine")
    with pytest.raises(OutputExistsError, match="already exists and is not empty"):
        run_sweep(_spec(), tmp_path / "o", backend=SerialBackend(1, fake_task))
    with pytest.raises(OutputExistsError, match="holds no sweep"):
        run_sweep(_spec(), tmp_path / "o", backend=SerialBackend(1, fake_task), resume=True)
    with pytest.raises(OutputExistsError, match="also holds notes.txt"):
        run_sweep(_spec(), tmp_path / "o", backend=SerialBackend(1, fake_task), force=True)
    assert (tmp_path / "o" / "notes.txt").read_text() == "mine"


@pytest.mark.skipif(not have_parquet(), reason="pyarrow not installed (Parquet is written only with it)")
def test_parquet_table_equals_csv_table(tmp_path: Path) -> None:
    pd = pytest.importorskip("pandas", reason="pandas not installed (reads the Parquet table back)")
    spec = _spec(
        "[[cases]]\n'controller.coupling.kind' = 'none'\n[[cases]]\n'controller.coupling.kind' = 'cross'\n"
    )
    run_sweep(spec, tmp_path / "p", backend=SerialBackend(1, fake_task), figures=False)
    pq = pd.read_parquet(tmp_path / "p" / "results.parquet")
    csv = pd.read_csv(tmp_path / "p" / "results.csv", keep_default_na=False, na_values=[""])
    assert list(pq.columns) == list(csv.columns)
    assert len(pq) == 6
    assert pq["link.delay"].dtype == np.float64 and pq["seed"].dtype == np.int64
    assert list(pq["controller.coupling.kind"]) == ["none"] * 3 + ["cross"] * 3
    np.testing.assert_array_equal(
        pq["max_abs_sync_error_m"].to_numpy(), csv["max_abs_sync_error_m"].to_numpy()
    )
    assert list(pq["case"]) == list(csv["case"])


def test_figures_curves_maps_and_the_boundary(tmp_path: Path) -> None:
    spec = _spec(
        "seeds = 2\n", '"link.delay" = [0.0, 0.02, 0.04]\n"controller.coupling.k_eps" = [10.0, 100.0]'
    )
    res = run_sweep(spec, tmp_path / "f", backend=SerialBackend(1, fake_task))
    names = sorted(p.name for p in res.figures)
    assert "curve_max_abs_sync_error_m__link_delay.png" in names
    assert "map_max_abs_sync_error_m__link_delay__controller_coupling_k_eps.png" in names
    assert all(p.stat().st_size > 5000 for p in res.figures)
    from matplotlib.figure import Figure

    from visionsync.sweep.figures import plot_curves, plot_map

    rows = res.ordered_rows()
    ax = plot_curves(
        Figure().add_subplot(), rows, "link.delay", "max_abs_sync_error_m", ["controller.coupling.k_eps"]
    )
    assert [ln.get_xdata()[0] for ln in ax.get_lines() if ln.get_linestyle() == ":"] == [0.04, 0.04]
    ax = plot_map(
        Figure().add_subplot(), rows, "link.delay", "controller.coupling.k_eps", "max_abs_sync_error_m"
    )
    borders = [ln for ln in ax.get_lines() if ln.get_color() == "red" and ln.get_linestyle() == "-"]
    assert len(borders) == 2  # one vertical edge per k_eps row, between 20 and 40 ms


# ------------------------------------------------------------------ the real task, local pool, crashes
def test_run_case_ok_diverged_and_error_rows() -> None:
    spec = loads_spec(
        BASE
        + """
[set]
duration = 0.5
"object.t_f" = 0.5
[[cases]]
"link.delay" = 0.0
[[cases]]
"link.delay" = 0.02
"controller.coupling.beta" = 600.0
[[cases]]
"arms.0.trajectory.grasp" = [-3.0, 0.0]
"""
    )
    rows = [run_case(CaseJob(c.key, to_dict(c.config))) for c in expand(spec)]
    assert [r["status"] for r in rows] == ["ok", "diverged", "error"]
    assert rows[0]["metrics"]["max_abs_sync_error_m"] < 1e-3
    assert "runaway torque" in rows[1]["message"]
    assert rows[2]["metrics"] == {} and rows[2]["message"]


#: Eight cases (2 delays x 2 betas x 2 seeds, lossy link) that two backends must tabulate alike;
#: beta = 600 diverges at 20 ms.
POOL_CASES = """
seeds = 2
[set]
duration = 1.0
"object.t_f" = 1.0
"link.loss" = 0.3
[grid]
"link.delay" = [0.0, 0.02]
"controller.coupling.beta" = [75.0, 600.0]
"""


@pytest.mark.slow
def test_local_pool_gives_the_serial_table_row_for_row(tmp_path: Path) -> None:
    spec = loads_spec(BASE + POOL_CASES)
    import visionsync.experiment.runner as runner

    def never(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("the parent built an experiment")

    with pytest.MonkeyPatch.context() as mp:  # the workers build every model; the parent none
        mp.setattr(runner, "build_experiment", never)
        run_sweep(spec, tmp_path / "b", backend="local", workers=2, figures=False)
    a = run_sweep(spec, tmp_path / "a", backend="serial", figures=False)
    assert (tmp_path / "a" / "results.csv").read_text() == (tmp_path / "b" / "results.csv").read_text()
    assert a.counts["diverged"] == 2 and a.counts["ok"] == 6
    ok = [
        r
        for r in a.ordered_rows()
        if r["status"] == "ok"
        and r["params"]["link.delay"] == 0.0
        and r["params"]["controller.coupling.beta"] == 75.0
    ]
    assert (
        ok[0]["metrics"]["max_abs_sync_error_m"] != ok[1]["metrics"]["max_abs_sync_error_m"]
    )  # seeds differ


@pytest.mark.slow
def test_a_worker_that_dies_fails_its_case_and_the_sweep_goes_on(tmp_path: Path) -> None:
    spec = _spec(grid='"link.delay" = [0.0, 0.001, 0.002, 0.003, 0.004, 0.005]')
    res = run_sweep(spec, tmp_path / "c", backend=LocalBackend(2, crash_task), figures=False)
    by_delay = {r["params"]["link.delay"]: r for r in res.ordered_rows()}
    assert len(by_delay) == 6
    assert by_delay[0.002]["status"] == "failed"
    message = by_delay[0.002]["message"]
    assert "worker process died while running this case" in message
    # The exit status is named when the dead process could still be polled (under heavy load the
    # pool may have reaped it first); when named, it is the one the task exited with.
    assert "exit status" not in message or "(exit status 7)" in message, message
    assert all(by_delay[d]["status"] == "ok" for d in by_delay if d != 0.002)


def test_the_table_agrees_with_the_case_files_whenever_a_signal_lands(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A signal between a case file's rename and its row reaching the sweep's rows (the moment a
    busy machine made likely: three case files, a table of two) still leaves a table of every
    case file: it is rebuilt from the files on the way out."""
    from visionsync.signals import Terminated, handle_signals
    from visionsync.sweep.table import SweepFolder

    spec = _spec(grid='"link.delay" = [0.0, 0.001, 0.002, 0.003, 0.004]')
    written = SweepFolder.write_row

    def signal_after_the_third(folder: SweepFolder, case: Any, row: Any) -> dict[str, Any]:
        stored = written(folder, case, row)
        if len(list(folder.cases.glob("*.json"))) == 3:
            raise Terminated(15)  # the file is published, its row never returned
        return stored

    monkeypatch.setattr(SweepFolder, "write_row", signal_after_the_third)
    out = tmp_path / "o"
    with handle_signals(), pytest.raises(Terminated):
        run_sweep(spec, out, backend=SerialBackend(1, fake_task), figures=False)
    files = sorted(p.stem for p in (out / "cases").glob("*.json"))
    assert len(files) == 3
    assert sorted(r["case"] for r in read_csv(out / "results.csv")) == files
    monkeypatch.setattr(SweepFolder, "write_row", written)
    res = run_sweep(spec, out, backend=SerialBackend(1, fake_task), resume=True, figures=False)
    assert (res.ran, res.skipped) == (2, 3) and len(read_csv(out / "results.csv")) == 5


def test_resume_runs_again_the_cases_whose_worker_died(tmp_path: Path) -> None:
    """A ``failed`` row (its worker died, or an unexpected error) is no verdict on its case:
    ``--resume`` runs it again; every other row is kept."""
    from visionsync.sweep.task import failed_row

    spec = _spec()
    out = tmp_path / "o"

    def dies_once(job: CaseJob) -> dict[str, Any]:
        if abs(job.config["link"]["delay"] - 0.01) < 1e-12:
            return failed_row(job.key, "the worker process died while running this case (exit status -9)")
        return fake_task(job)

    first = run_sweep(spec, out, backend=SerialBackend(1, dies_once), figures=False)
    assert first.counts["failed"] == 1
    calls: list[float] = []

    def counting(job: CaseJob) -> dict[str, Any]:
        calls.append(job.config["link"]["delay"])
        return fake_task(job)

    res = run_sweep(spec, out, backend=SerialBackend(1, counting), resume=True, figures=False)
    assert calls == [0.01] and (res.ran, res.skipped) == (1, 2)
    assert [r["status"] for r in read_csv(out / "results.csv")] == ["ok", "ok", "diverged"]


def test_short_cases_are_batched_by_their_mean_wall_time() -> None:
    """About batch_s of work a task by the mean wall time so far, never fewer than workers x
    window tasks left to share, one case a task before any has returned."""
    be = LocalBackend(2, fake_task, window=2, batch_s=1.0)
    assert be._batch_size(100) == 1  # nothing measured yet
    be._done, be._wall = 10, 0.5  # 0.05 s a case: 20 cases make a second
    assert be._batch_size(100) == 20
    assert be._batch_size(40) == 10  # 40 left: 4 tasks of 10, one per slot of the 2 x 2 in flight
    assert be._batch_size(3) == 1
    be._done, be._wall = 10, 30.0  # 3 s a case: one a task
    assert be._batch_size(100) == 1
    be._done, be._wall = 10, 0.0  # no time measured at all: as large as sharing allows
    assert be._batch_size(100) == 25
    assert LocalBackend(2, fake_task, batch_s=0.0)._batch_size(100) == 1


@pytest.mark.slow
def test_batched_cases_each_give_one_row(tmp_path: Path) -> None:
    """40 short cases on 2 workers: every case's row once, in fewer tasks than cases."""
    spec = _spec(grid='"link.delay" = [' + ", ".join(f"{i * 1e-3:.3f}" for i in range(40)) + "]")
    be = LocalBackend(2, fake_task)
    res = run_sweep(spec, tmp_path / "b", backend=be, figures=False)
    assert res.counts["ok"] + res.counts["diverged"] == 40
    assert len({r["case"] for r in res.ordered_rows()}) == 40
    assert sum(be.batches) == 40 and len(be.batches) < 40 and be.batches[:4] == [1, 1, 1, 1]


@pytest.mark.slow
def test_workers_get_mujoco_gl_before_their_first_import(monkeypatch: pytest.MonkeyPatch) -> None:
    from visionsync.sweep.task import needs_rendering

    monkeypatch.setenv("MUJOCO_GL", "osmesa")  # restored afterwards
    be = LocalBackend(1, env_task)
    be.start({"MUJOCO_GL": "egl"})  # what prepare_environment returns for a sweep that renders
    rows: list[dict[str, Any]] = []
    be.run([CaseJob("k", to_dict(load_preset("pot_carry_encoder")))], rows.append)
    # in the worker's environment from its start: set before anything there imported mujoco
    assert rows[0]["message"].split()[0] == "egl"
    assert not needs_rendering([load_preset("pot_carry_encoder")])


# ------------------------------------------------------------------ Ray
def _have_ray() -> bool:
    """Whether Ray is installed, asked without importing it (at collection, in every worker: the
    import costs a second and puts Ray's bundled packages on ``sys.path``)."""
    import importlib.util

    return importlib.util.find_spec("ray") is not None


def test_ray_missing_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(
        BackendError,
        match=r"needs Ray, which is not installed: pip install 'visionsync\[cluster\]'"
        r".*--backend local",
    ):
        RayBackend(2).start({})


@pytest.mark.slow
@pytest.mark.skipif(
    not _have_ray(),
    reason="Ray not installed (pip install '.[cluster]'): the Ray backend is tested only where it is",
)
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
@pytest.mark.filterwarnings("ignore::ResourceWarning")
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_ray_local_instance_gives_the_same_table_row_for_row(tmp_path: Path) -> None:
    spec = loads_spec(BASE + POOL_CASES)
    run_sweep(spec, tmp_path / "local", backend="local", workers=2, figures=False)
    res = run_sweep(spec, tmp_path / "ray", backend="ray", workers=2, figures=False)
    assert res.backend == "ray"
    assert (tmp_path / "ray" / "results.csv").read_text() == (tmp_path / "local" / "results.csv").read_text()


# ------------------------------------------------------------------ studies
def test_studies_are_registered_with_specs_that_expand() -> None:
    assert set(STUDIES) >= {"network_delay", "packet_loss"}
    for s in STUDIES.values():
        assert len(expand(s.spec(True))) <= 16  # the quick variant: seconds
    with pytest.raises(ConfigError, match=r"unknown study 'network_dealy'; did you mean 'network_delay'"):
        get_study("network_dealy")


@pytest.mark.slow  # 597 cases, each validated as it expands: 2 s of CPU
def test_the_full_network_studies_expand_to_their_sizes() -> None:
    assert len(expand(STUDIES["network_delay"].spec(False))) == 17 * 21  # no-sync + 8 K_eps + 8 more beta
    assert len(expand(STUDIES["packet_loss"].spec(False))) == (10 + 2 * 7) * 2 * 5


def test_bursty_cases_match_the_independent_loss_rates() -> None:
    spec = STUDIES["packet_loss"].spec(False)
    rates = sorted({round(loss_rate(c.params), 9) for c in expand(spec)})
    assert rates == [0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 0.8, 0.9, 0.95, 0.98]


def test_crossing_interpolates_between_grid_points() -> None:
    x = np.array([0.0, 1.0, 2.0, 3.0])
    assert crossing(x, np.array([0.0, 1.0, 3.0, 4.0]), np.full(4, 2.0)) == pytest.approx(1.5)
    assert crossing(x, np.array([0.0, 1.0, 1.5, 1.9]), np.full(4, 2.0)) is None
    assert crossing(x, np.array([0.0, np.nan, 3.0, 4.0]), np.full(4, 2.0)) is None


@pytest.mark.slow
@pytest.mark.parametrize("name", ["network_delay", "packet_loss"])
def test_quick_studies_report_from_their_rows(tmp_path: Path, name: str) -> None:
    study = STUDIES[name]
    res = run_sweep(study.spec(True), tmp_path / name, backend="serial", figures=False)
    rep = study.report(res, tmp_path / name / "figures")
    assert isinstance(rep, StudyReport) and all(p.is_file() for p in rep.figures)
    json.dumps(rep.findings)  # plain data
    assert "mm" in rep.paragraph
    if name == "network_delay":
        cs = rep.findings["case_study"]
        assert cs["max_sync_error_m_at_0"] == pytest.approx(6.57e-4, rel=0.05)  # PITFALLS: 0.66 mm
        assert rep.findings["nosync_max_sync_error_m"] == pytest.approx(0.0172, rel=0.02)
        assert [ln["unstable_delay_s"] for ln in rep.findings["beta_lines"]] == [None, 0.03]
    doc = tmp_path / "docs" / "studies.md"
    doc.parent.mkdir()
    doc.write_text("# Studies\n\nintro\n")
    update_docs(doc, study, rep, "cmd")
    update_docs(doc, study, rep, "cmd")  # replaces its section, does not add a second
    text = doc.read_text()
    assert text.count(f"<!-- study:{name}:begin -->") == 1 and text.startswith("# Studies\n\nintro\n")
    assert all((doc.parent / "figures" / "studies" / p.name).is_file() for p in rep.figures)  # named after it
    assert all(p.name.startswith(name) for p in rep.figures)


@pytest.mark.slow
def test_study_all_runs_every_study_into_its_folder_and_section(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--study all``: each registered study into OUT/NAME, each section of --docs replaced."""
    import visionsync.sweep.studies as studies

    two = {n: STUDIES[n] for n in ("network_delay", "packet_loss")}
    monkeypatch.setattr(studies, "STUDIES", two)  # what `sweep --study all` runs
    doc = tmp_path / "studies.md"
    doc.write_text("# Studies\n")
    out = tmp_path / "all"
    assert main(["sweep", "--study", "all", "--quick", "--workers", "1", "--quiet", "--out", str(out),
                 "--docs", str(doc)]) == 0
    text = doc.read_text()
    for name in two:
        assert (out / name / "study.md").is_file() and (out / name / "results.csv").is_file()
        assert text.count(f"<!-- study:{name}:begin -->") == 1
        assert f"--study {name} --quick --out DIR" in text


def test_an_array_of_tables_is_set_whole_and_checked_table_by_table() -> None:
    """``sensors`` takes a list of sensor tables (one camera or two); the table shows their names;
    a key of ``[set]`` inside the array is applied inside a case's whole array, a key inside the
    array in a case beside the whole array in ``[set]`` is refused, and so is a bad key in a table."""
    enc = "{kind = 'encoder'}"
    spec = loads_spec(
        "base = 'pot_carry_vision'\n[set]\n'sensors.side.sensing' = 'fast'\n"
        f"[[cases]]\nsensors = [{enc}, {{kind = 'camera', name = 'side'}}]\n"
        f"[[cases]]\nsensors = [{enc}, {{kind = 'camera', name = 'side'}}, "
        "{kind = 'camera', name = 'side_high', rate = 30.0}]\n"
    )
    cases = expand(spec)
    assert [c.params["sensors"] for c in cases] == ["encoder+side", "encoder+side+side_high"]
    assert [(cam.name, cam.rate, cam.sensing) for cam in cases[1].config.cameras] == [
        ("side", 60.0, "fast"), ("side_high", 30.0, "rendered")]
    assert cases[0].config.cameras[0].sensing == "fast"
    with pytest.raises(ConfigError, match=r"'sensors' \(\[set\]\) and 'sensors.side.rate' .* overlap"):
        loads_spec(f"base = 'pot_carry_vision'\n[set]\n"
                   f"sensors = [{enc}, {{kind = 'camera', name = 'side'}}]\n"
                   "[[cases]]\n'sensors.side.rate' = 30.0\n")
    bad = loads_spec(f"base = 'pot_carry_vision'\n[[cases]]\n"
                     f"sensors = [{enc}, {{kind = 'camera', nme = 'side'}}]\n")
    with pytest.raises(ConfigError, match=r"unknown key 'nme' in \[sensors\[1\]\]"):
        expand(bad)


def test_settings_fix_a_key_in_every_case_and_are_validated() -> None:
    from visionsync.sweep.spec import with_settings

    spec = loads_spec(BASE + "[grid]\n'link.delay' = [0.0, 0.01]\n")
    fixed = with_settings(spec, {"link.loss": 0.2, "duration": 1.0})
    cases = expand(fixed)
    assert len(cases) == 2 and all(c.config.link.loss == 0.2 and c.config.duration == 1.0 for c in cases)
    assert [c.config.link.delay for c in cases] == [0.0, 0.01]
    with pytest.raises(ConfigError, match="link.delay"):  # a key the spec varies
        with_settings(spec, {"link.delay": 0.05})
    with pytest.raises(ConfigError, match="did you mean 'link.loss'"):
        with_settings(spec, {"link.los": 0.2})


def test_cli_set_parses_toml_values_and_names_a_malformed_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from visionsync.commands.sweep import _setting

    assert _setting("cameras.0.sensing=rendered") == ("cameras.0.sensing", "rendered")
    assert _setting("link.delay=0.02") == ("link.delay", 0.02)
    assert _setting("controller.coupling.beta=[5.0, 5.0]") == ("controller.coupling.beta", [5.0, 5.0])
    good = tmp_path / "good.toml"
    good.write_text(BASE + "[grid]\n'link.delay' = [0.0]\n")
    with pytest.raises(SystemExit) as exc:
        main(["sweep", str(good), "--out", str(tmp_path / "o"), "--set", "link.delay"])
    assert exc.value.code == 2
    assert "expected KEY=VALUE" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ command line
def test_cli_list_and_input_faults(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", "--list"]) == 0
    assert "network_delay" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE + "[grid]\n'link.dealy' = [0.0]\n")
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("visionsync sweep: error: ") and "did you mean 'link.delay'" in err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()
    good = tmp_path / "good.toml"
    good.write_text(BASE + "[grid]\n'link.delay' = [0.0]\n")
    assert main(["sweep", str(good), "--out", str(tmp_path / "o"), "--address", "127.0.0.1:1"]) == 2
    assert "needs --backend ray" in capsys.readouterr().err
    assert main(["sweep", str(good)]) == 2
    assert "--out DIR is required" in capsys.readouterr().err
    assert main(["sweep", "--out", str(tmp_path / "o")]) == 2
    assert "give a sweep spec" in capsys.readouterr().err
    assert main(["sweep", "--study", "nope", "--out", str(tmp_path / "o")]) == 2
    assert "unknown study 'nope'" in capsys.readouterr().err


def test_cli_backend_ray_without_ray(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """In this process, with ``import ray`` made to fail as where Ray is not installed (a child
    process did the same in 3.6 s of CPU, most of it importing the package again)."""
    good = tmp_path / "good.toml"
    good.write_text(BASE + "[grid]\n'link.delay' = [0.0]\n")
    monkeypatch.setitem(sys.modules, "ray", None)
    assert main(["sweep", str(good), "--out", str(tmp_path / "o"), "--backend", "ray"]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1].startswith("visionsync sweep: error: --backend ray needs Ray"), err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_cli_sweep_runs_and_refuses_another_sweeps_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(BASE + "[set]\nduration = 0.5\n'object.t_f' = 0.5\n[grid]\n'link.delay' = [0.0, 0.01]\n")
    out = tmp_path / "o"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-figures"]) == 0
    text = capsys.readouterr().out
    assert "sweep s: 2 cases (2 run now, 0 done before): ok 2" in text
    assert main(["sweep", str(spec), "--out", str(out), "--resume"]) == 0
    assert "(0 run now, 2 done before)" in capsys.readouterr().out
    spec.write_text(BASE + "[set]\nduration = 0.5\n'object.t_f' = 0.5\n[grid]\n'link.delay' = [0.0, 0.02]\n")
    assert main(["sweep", str(spec), "--out", str(out), "--resume"]) == 2
    assert "holds the results of another sweep" in capsys.readouterr().err


@pytest.mark.skipif(not _have_ray(), reason="Ray not installed (pip install '.[cluster]')")
def test_ray_address_where_nothing_listens_says_so() -> None:
    import socket

    with socket.socket() as s:  # a free port on the loopback, closed again: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(
        BackendError, match=rf"cannot reach the Ray cluster at '127.0.0.1:{port}': .*--backend local"
    ):
        RayBackend(2, address=f"127.0.0.1:{port}").start({})


def _wait_until(condition: Any, what: str, timeout: float = 600.0) -> None:
    """Poll ``condition`` until it holds; the timeout is generous (a busy machine only makes it
    later) and, when reached, fails naming what never happened."""
    import time

    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out after {timeout:g} s waiting for {what}"
        time.sleep(0.05)


@pytest.mark.slow
def test_a_sweep_killed_with_sigterm_keeps_its_rows_and_resumes(tmp_path: Path) -> None:
    """Signalled once three cases are done, whatever the machine's speed: the table holds exactly
    the finished cases (rebuilt from their files on the way out), and --resume runs the rest."""
    import signal

    spec = tmp_path / "s.toml"
    spec.write_text(BASE + "[grid]\n'link.delay' = {start = 0.0, stop = 0.039, step = 0.001}\n")
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "visionsync.cli", "sweep", str(spec), "--out", str(out), "--no-figures"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_until(lambda: len(list((out / "cases").glob("*.json"))) >= 3 or p.poll() is not None,
                    "three case files")
        assert p.poll() is None, "the sweep ended before it was signalled"
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=600)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 143, err
    assert "--resume to continue" in err
    done = len(list((out / "cases").glob("*.json")))
    assert 3 <= done < 40
    assert not [f for f in out.rglob("*") if f.name.endswith(".partial")]
    assert len(read_csv(out / "results.csv")) == done  # the table of what finished
    r = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stderr
    assert f"({40 - done} run now, {done} done before)" in r.stdout
    assert len(read_csv(out / "results.csv")) == 40


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["encoder", "fast"])
def test_bench_sweep_families_run_ok_on_both_pools(kind: str) -> None:
    """Each case family of `bench --sweep` is stable on every pool (the bench refuses a row not
    ok), and each pool ran every case (its workers' CPU time counted)."""
    from visionsync.sweep.bench import bench_sweep

    r = bench_sweep(4, kind=kind, workers=(1, 2))
    assert r["kind"] == kind and r["cases"] == 4
    assert set(r["pools"]) == {"1", "2"}
    # The workers' CPU time counted, in CPU seconds (cpus_used x wall_s), which the machine's load
    # does not shrink: each pool's spawned workers import NumPy, SciPy and MuJoCo and run the 4 cases
    # (measured 10-26 s a pool). Their share of the wall time, cpus_used alone (> 0.2 before), is
    # about 2 / load for the one-worker pool: below 0.2 on a 2-core machine at load 10.
    assert all(p["wall_s"] > 0 and p["cpus_used"] * p["wall_s"] > 1.0 for p in r["pools"].values())
