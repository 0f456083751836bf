"""The camera studies: specs that validate, quick variants that run and report from their rows."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from visionsync.config import EstimatorConfig, replace_config
from visionsync.sweep.run import run_sweep
from visionsync.sweep.spec import expand
from visionsync.sweep.studies import STUDIES, get_study
from visionsync.sweep.studies.analysis import Curve
from visionsync.sweep.studies.base import StudyReport
from visionsync.sweep.studies.camera_latency import VARIANTS, latencies_ms, limit, variant_of

NAMES = ["camera_latency", "camera_rate", "model_error"]


def test_camera_study_specs_validate_and_expand() -> None:
    """The quick variants (what ``sweep --study NAME --quick`` runs); the full ones below."""
    for name in NAMES:
        s = get_study(name)
        assert s.name in STUDIES and s.title and s.summary
        assert 0 < len(expand(s.spec(True))) <= 16


@pytest.mark.slow
def test_camera_study_full_specs_expand_to_their_sizes() -> None:
    """The full variants: 420 + 66 + 28 cases, each validated as it expands (9 s of CPU on this
    machine, the camera-latency study's 8 of them: the slow lane's). Each spec expanded once."""
    latency = expand(STUDIES["camera_latency"].spec(False))
    model_error = expand(STUDIES["model_error"].spec(False))
    n_latency = sum(len(latencies_ms(v)) for v in VARIANTS) * 3
    assert len(latency) == n_latency
    assert len(expand(STUDIES["camera_rate"].spec(False))) == (10 * 2 + 3 + 5 * 2) * 2
    assert len(model_error) == 7 * 2 * 2
    for c in latency:
        assert variant_of(c.params) in VARIANTS
        dynamics = c.config.estimator.kind == "dynamics"
        assert c.config.cameras[0].sensing == ("rendered" if dynamics else "fast")
    for c in model_error:  # the dynamics filter on rendered frames
        assert c.config.estimator.kind == "dynamics" and c.config.cameras[0].sensing == "rendered"
        sigma0 = EstimatorConfig().torque_sigma0 if c.config.estimator.gravity else 30.0
        assert c.config.estimator.torque_sigma0 == sigma0


def test_set_fixes_a_key_the_cases_set_in_every_case() -> None:
    """``sweep --study camera_latency --set sensors.side.sensing=rendered`` runs every line rendered
    (the camera-only line too, whose case gives the sensor list whole)."""
    from visionsync.sweep.spec import with_settings

    spec = with_settings(STUDIES["camera_latency"].spec(True), {"sensors.side.sensing": "rendered"})
    cases = expand(spec)
    assert {c.config.cameras[0].sensing for c in cases} == {"rendered"}
    assert len(cases) == len(expand(STUDIES["camera_latency"].spec(True)))


def test_latency_limit_reads_exceeding_and_stopping() -> None:
    x = np.array([0.0, 0.01, 0.02, 0.03])
    nan = np.full(4, np.nan)
    c = Curve(x, np.array([1e-3, 2e-3, 4e-3, 5e-3]), nan, nan, nan, np.zeros(4, bool))
    assert limit(c) == {"latency_s": pytest.approx(0.015), "how": "exceeds"}
    c = Curve(x, np.array([1e-3, 2e-3, np.nan, np.nan]), nan, nan, nan, np.array([False, False, True, True]))
    assert limit(c) == {"latency_s": 0.02, "how": "stops"}
    c = Curve(x, np.full(4, 1e-3), nan, nan, nan, np.zeros(4, bool))
    assert limit(c) == {"latency_s": None, "how": None}


def _numbers(text: str) -> set[str]:
    return set(re.findall(r"\d+\.\d+ mm", text))


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_quick_camera_study_writes_its_table_figure_and_paragraph(tmp_path: Path, name: str) -> None:
    study = STUDIES[name]
    res = run_sweep(study.spec(True), tmp_path / name, backend="serial", figures=False)
    assert (tmp_path / name / "results.csv").is_file()
    rep = study.report(res, tmp_path / name / "figures")
    assert isinstance(rep, StudyReport) and rep.figures and all(p.is_file() for p in rep.figures)
    assert all(p.name.startswith(name) for p in rep.figures)
    json.dumps(rep.findings)  # plain data
    ok = [r for r in res.ordered_rows() if r["status"] == "ok"]
    assert ok
    # a number measured in the quick table appears in the paragraph
    v = ok[0]["metrics"]["max_abs_sync_error_m"]
    assert f"{v * 1e3:.2f} mm" in rep.paragraph
    assert _numbers(rep.paragraph)


def test_the_latency_compensation_is_what_holds_the_encoder_carried_loop_at_50_ms() -> None:
    """Camera 50 ms late (fast sensing, 1 s): carried by the encoders from each frame's capture
    time the loop holds (measured 0.77 mm over 5 s); with the frames stamped on arrival the carry
    starts from the wrong time and the loop stops (measured at 0.51 s)."""
    import dataclasses as dc

    from visionsync.experiment.runner import run_experiment
    from visionsync.presets import load_preset

    base = load_preset("pot_carry_vision")
    out = {}
    for comp in (True, False):
        cfg = replace_config(
            base, scene="pot_carry_vertical", duration=1.0,
            estimator=dc.replace(base.estimator, velocity="encoder", compensate_latency=comp),
            cameras=tuple(dc.replace(c, sensing="fast", latency=0.05) for c in base.cameras),
        )
        out[comp] = run_experiment(cfg, progress=False)
    assert out[True].status == "ok"
    assert out[False].status == "diverged"
    assert 0.3 < out[False].arrays["t"][-1] < 0.8
