"""The α-β tracker (``estimator.kind = "alpha_beta"``: the filter ``visionsync/estimation/alpha_beta.py``,
its kind ``visionsync/kinds/alpha_beta.py``):
its gains solve the constant-velocity Kalman filter's Riccati equation, the Kalman filter's
estimate converges to the tracker's on the same frames, a ramp is tracked without lag, and in the
loop it holds the encoder-carried camera as the Kalman filter does."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest

from visionsync.config import LoopCameraConfig
from visionsync.errors import ConfigError
from visionsync.estimation.alpha_beta import AlphaBetaTracker, steady_gains
from visionsync.estimation.kalman import PointKalman
from visionsync.presets import load_preset


@pytest.mark.parametrize(("T", "q", "sigma"), [(1 / 60, 1.0, 2e-4), (1 / 240, 0.1, 1e-3), (0.05, 30.0, 5e-5)])
def test_the_gains_are_the_fixed_point_of_the_riccati_equation(T: float, q: float, sigma: float) -> None:
    """P⁻ from the gains: P⁺ = (I − K H) P⁻ and F P⁺ F' + Q give P⁻ back (to rounding)."""
    alpha, beta = steady_gains(T, q, sigma)
    F = np.array([[1.0, T], [0.0, 1.0]])
    Q = q * np.array([[T**3 / 3, T**2 / 2], [T**2 / 2, T]])
    from scipy.linalg import solve_discrete_are

    P = solve_discrete_are(F.T, np.array([[1.0], [0.0]]), Q, np.array([[sigma**2]]))
    K = np.array([alpha, beta / T])
    np.testing.assert_allclose(K, P[:, 0] / (P[0, 0] + sigma**2), rtol=1e-12)
    P_next = F @ ((np.eye(2) - np.outer(K, [1.0, 0.0])) @ P) @ F.T + Q
    np.testing.assert_allclose(P_next, P, rtol=1e-8, atol=1e-30)
    assert 0 < alpha < 1 and 0 < beta < 2  # inside the α-β stability triangle (0 < β < 4 − 2α)
    assert beta < 4 - 2 * alpha


def test_the_kalman_filter_converges_to_the_tracker() -> None:
    """On the same noisy frames at a steady rate and σ, PointKalman's gain reaches the steady
    state: its estimate and the tracker's agree to 1e-7 σ after 60 frames (measured: 6e-7 σ after
    5 frames, 1e-9 σ from 10 on, the floor of the tracker's frame interval rounded to the
    nanosecond; the spectral radius of (I − K H) F is 0.11 per frame here)."""
    rng = np.random.default_rng(3)
    T, q, sigma = 1 / 60, 1.0, 1.23456e-4  # a configured σ is used as it is, every digit
    kf = PointKalman("cv", q=q, sigma=sigma, gate=None, robust="none", v0_sigma=1.0)
    ab = AlphaBetaTracker(q=q, sigma=sigma)
    x_true = np.array([0.1, 0.3])
    v_true = np.array([0.05, -0.02])
    for k in range(60):
        t = k * T
        z = x_true + v_true * t + 0.1 * np.sin(3 * t) + rng.normal(0, sigma, 2)
        kf.update(t, z)
        ab.update(t, z)
    e_kf, e_ab = kf.predict_to(t), ab.predict_to(t)
    assert e_kf is not None and e_ab is not None
    assert np.max(np.abs(e_kf.p - e_ab.p)) < 1e-7 * sigma
    assert np.max(np.abs(e_kf.v - e_ab.v)) < 1e-7 * sigma / T


def test_a_ramp_is_tracked_without_lag() -> None:
    """Frames of a constant velocity after a first frame 1 mm off: an α-β tracker is of type 2, its
    error on a ramp decays to zero at the rate of (I − K H) F's eigenvalues (below 1e-12 m after
    300 frames, and shrinking frame by frame once the start is past), and it predicts to any later
    time exactly. Gains of zero, or a β of zero, would leave the start's error for ever."""
    ab = AlphaBetaTracker(q=1.0, sigma=1e-4)
    T = 1 / 60
    truth = lambda t: np.array([0.2 + 0.1 * t, -0.05 * t])  # noqa: E731
    errors = []
    for k in range(300):
        ab.update(k * T, truth(k * T) + (np.array([1e-3, 0.0]) if k == 0 else 0.0))
        est = ab.predict_to(k * T)
        assert est is not None
        errors.append(float(np.max(np.abs(est.p - truth(k * T)))))
    assert errors[2] > 1e-6  # the start's error is there to be removed (3.4e-6 m measured)
    alpha, beta = steady_gains(T, 1.0, 1e-4)
    rho = max(abs(np.linalg.eigvals((np.eye(2) - np.outer([alpha, beta / T], [1, 0])) @ [[1, T], [0, 1]])))
    assert rho < 0.3 and errors[12] <= 2 * rho**10 * errors[2]  # 0.23 per frame measured
    est = ab.predict_to(299 * T + 0.02)
    assert est is not None
    np.testing.assert_allclose(est.p, truth(299 * T + 0.02), atol=1e-12)
    np.testing.assert_allclose(est.v, [0.1, -0.05], atol=1e-10)


def test_late_frames_missing_frames_and_loss() -> None:
    ab = AlphaBetaTracker(q=1.0, sigma=1e-4, max_coast=0.1)
    ab.update(0.0, [0.0, 0.0])
    ab.update(0.02, [0.001, 0.0])
    ab.update(0.01, [0.0, 0.0])  # captured before the newest: too late
    ab.update(0.03, None)
    assert ab.counters == (2, 0, 1, 1, 0) and ab.status(0.03) == "coasting"
    assert ab.status(0.2) == "lost"
    ab.update(0.5, [1.0, 1.0])  # after the loss: starts again from this frame, at rest
    est = ab.predict_to(0.6)
    assert est is not None and est.p.tolist() == [1.0, 1.0] and est.v.tolist() == [0.0, 0.0]
    with pytest.raises(ConfigError, match=r"needs a measurement 1-σ > 0"):
        t = AlphaBetaTracker(q=1.0)
        t.update(0.0, [0.0, 0.0])
        t.update(0.1, [0.0, 0.0])
        t.update(0.2, [0.0, 0.0])


def _carry(kind: str, duration: float = 1.0):  # type: ignore[no-untyped-def]
    base = load_preset("pot_carry_vision")
    return dc.replace(base, duration=duration, sensors=base.replace_entries(LoopCameraConfig, sensing="fast"),
                      estimator=dc.replace(base.estimator, kind=kind, velocity="encoder"))


def test_in_the_loop_it_holds_the_encoder_carried_camera_as_the_kalman_filter_does() -> None:
    """The pot carry, 1 s, the camera (fast sensing) carried by the encoders: both finish, the
    tracker's max sync error within 2 % of the Kalman filter's, the budget of a filter that is the
    other's steady state from the tenth frame on (measured: 0.3435 against 0.3449 mm, 0.4 %)."""
    from visionsync.experiment.runner import run_experiment
    from visionsync.experiment.store import result_metrics

    out = {k: run_experiment(_carry(k)) for k in ("kalman", "alpha_beta")}
    assert {k: r.status for k, r in out.items()} == {"kalman": "ok", "alpha_beta": "ok"}
    m = {k: result_metrics(r)["max_abs_sync_error_m"] for k, r in out.items()}
    assert m["alpha_beta"] == pytest.approx(m["kalman"], rel=0.02)


@pytest.mark.parametrize(("change", "message"), [
    ({"model": "ca"}, r"^estimator.kind 'alpha_beta' is the constant-velocity model's tracker: "
                      r"estimator.model must be 'cv', got 'ca'$"),
    ({"base_bias": True},
     r"^estimator.base_bias needs estimator.kind 'kalman' or 'dynamics', got 'alpha_beta'$"),
    ({"gate": 0.99}, r"^estimator.gate = 0.99 acts on nothing \(estimator.kind 'alpha_beta' has no "
                     r"innovation\)"),
])
def test_what_the_tracker_cannot_do_is_refused_at_load(change: dict[str, object], message: str) -> None:
    from visionsync.config import dumps_config, loads_config

    cfg = _carry("alpha_beta")
    text = dumps_config(dc.replace(cfg, estimator=dc.replace(cfg.estimator, velocity="filter")))
    bad = dc.replace(cfg.estimator, velocity="filter", **change)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=message):
        loads_config(dumps_config(dc.replace(cfg, estimator=bad)))
    assert loads_config(text).estimator.kind == "alpha_beta"


def test_it_is_a_camera_estimator_of_compare_that_keeps_the_encoder_carry() -> None:
    """compare's columns under alpha_beta keep ``velocity = "encoder"`` as kalman's do (the kind
    says it takes it); the finite difference, which gives its own rates, is refused it at load."""
    from visionsync.comparison.compare import check_estimators, columns, compare_plan
    from visionsync.config import dumps_config, loads_config

    assert check_estimators(["alpha_beta"]) == ("alpha_beta",)
    assert [c.name for c in columns(("alpha_beta",))] == [
        "ideal", "encoder", "vision:alpha_beta", "vision_only:alpha_beta", "fused:alpha_beta"]
    configs, _ = compare_plan(_carry("kalman"), ("alpha_beta", "kalman"))
    assert {c: cfg.estimator.velocity for (c, r), cfg in configs.items() if c.startswith("vision:")
            and r == "sync"} == {"vision:alpha_beta": "encoder", "vision:kalman": "encoder"}
    with pytest.raises(ConfigError, match=r"^estimator.velocity 'encoder' needs estimator.kind 'kalman' or "
                       r"'alpha_beta' \(.*\); 'finite_difference' gives its own rates: use 'filter'$"):
        loads_config(dumps_config(_carry("finite_difference")))
