"""Run metrics against signals whose answer follows from theory (issue 8, part 4's chatter metrics)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from visionsync.experiment.metrics import (
    CHATTER_CUTOFF_HZ,
    GRASP_TOLERANCE_M,
    compute_metrics,
    end_effector_velocity,
    frames_lost,
    high_frequency_share,
    integral_metrics,
    steady_start,
    steady_window,
    total_variation_rate,
    velocity_estimate_error,
    window_metrics,
    zero_crossing_rate,
)

FS = 1000.0  # [Hz], the recording rate of the presets (record_dt = 1 ms)
L1, L2 = 0.316, 0.384  # [m], Table 5.2


def _t(duration: float) -> np.ndarray:
    return np.arange(int(round(duration * FS)) + 1) / FS


@pytest.mark.parametrize(("amplitude", "f"), [(1.0, 7.0), (2.5, 3.0), (0.1, 40.0)])
def test_square_wave_total_variation_is_4_a_f(amplitude: float, f: float) -> None:
    t = _t(2.0)
    # The phase keeps every jump between samples: 2 f T jumps of 2 A each in T = 2 s.
    square = amplitude * np.sign(np.sin(2 * math.pi * f * t + 0.1))
    tau = np.column_stack([square, np.full_like(t, 3.0)])  # a constant joint adds nothing
    assert total_variation_rate(t, tau) == pytest.approx(4 * amplitude * f, rel=1e-12)


@pytest.mark.parametrize("f", [0.5, 5.0, 33.0])
def test_sine_crosses_zero_2_f_times_per_second(f: float) -> None:
    t = _t(4.0)
    s = np.column_stack([np.sin(2 * math.pi * f * t + 0.3), np.ones_like(t)])
    assert zero_crossing_rate(t, s) == pytest.approx(2 * f, abs=1 / 4.0)  # at most one crossing off


def test_zero_crossings_skip_exact_zeros() -> None:
    t = np.arange(5.0)
    assert zero_crossing_rate(t, np.array([1.0, 0.0, 1.0, 0.0, -1.0])) == pytest.approx(1 / 4)


@pytest.mark.parametrize(("f", "share"), [(5.0, 0.0), (60.0, 100.0), (150.0, 100.0)])
def test_pure_tone_is_below_or_above_the_cutoff(f: float, share: float) -> None:
    t = _t(4.0)
    # A slow trend (gravity's torque along the path) is detrended away, whatever its size.
    tau = 20.0 + 3.0 * t + 0.5 * np.sin(2 * math.pi * f * t)
    # Hann leakage and the per-segment detrend move under 0.01 % of the power across the cutoff.
    assert high_frequency_share(t, tau, CHATTER_CUTOFF_HZ) == pytest.approx(share, abs=1e-2)


def test_equal_tones_on_either_side_split_the_power_in_half() -> None:
    t = _t(4.0)
    tau = np.column_stack([np.sin(2 * math.pi * 4.0 * t), np.sin(2 * math.pi * 80.0 * t)])
    assert high_frequency_share(t, tau, 20.0) == pytest.approx(50.0, abs=0.1)


def test_high_frequency_share_of_nothing() -> None:
    t = _t(1.0)
    assert high_frequency_share(t, np.full_like(t, 4.0)) == 0.0
    assert math.isnan(high_frequency_share(t, np.sin(t), cutoff_hz=FS / 2))  # at Nyquist: undefined
    assert math.isnan(total_variation_rate(t[:1], t[:1]))


def test_steady_window_starts_after_the_transient() -> None:
    assert steady_window(_t(5.0)).sum() == 4001  # t >= 1 s
    t = _t(1.5)
    assert t[steady_window(t)][0] == pytest.approx(0.75)  # short runs: the second half


def test_jacobian_velocity_matches_finite_differences_of_the_kinematics() -> None:
    rng = np.random.default_rng(8)
    q = rng.uniform(-math.pi, math.pi, (50, 2))
    q_dot = rng.normal(0.0, 2.0, (50, 2))

    def fk(q: np.ndarray) -> np.ndarray:
        return np.column_stack([L1 * np.cos(q[:, 0]) + L2 * np.cos(q[:, 0] + q[:, 1]),
                                L1 * np.sin(q[:, 0]) + L2 * np.sin(q[:, 0] + q[:, 1])])

    h = 1e-6
    numeric = (fk(q + h * q_dot) - fk(q - h * q_dot)) / (2 * h)
    assert np.abs(end_effector_velocity(q, q_dot, L1, L2) - numeric).max() < 1e-8


def _arm_arrays(t: np.ndarray, omega: float = 2.0) -> dict[str, np.ndarray]:
    q = np.column_stack([0.3 + 0.2 * np.sin(omega * t), 1.2 + 0.1 * np.cos(omega * t)])
    q_dot = np.column_stack([0.2 * omega * np.cos(omega * t), -0.1 * omega * np.sin(omega * t)])
    return {"P/q": q, "P/q_dot": q_dot, "P/q_meas": q.copy(), "P/q_dot_meas": q_dot.copy()}


def test_velocity_error_is_zero_for_exact_joints_and_the_bias_of_a_biased_estimate() -> None:
    t = _t(3.0)
    a = _arm_arrays(t)
    assert np.abs(velocity_estimate_error(a, "P", L1, L2)).max() < 1e-15
    truth = end_effector_velocity(a["P/q"], a["P/q_dot"], L1, L2)
    a["P/x_dot_est"] = truth + np.array([0.003, -0.004])
    a["P/x_dot_est"][:10] = np.nan  # no camera estimate yet: the joint kinematics stand in
    err = velocity_estimate_error(a, "P", L1, L2)
    assert np.abs(err[:10]).max() < 1e-15
    assert np.linalg.norm(err[10:], axis=1) == pytest.approx(np.full(len(t) - 10, 0.005))


def test_velocity_error_includes_the_lag() -> None:
    """A delayed estimate of a sinusoidal velocity V sin ωt errs by 2 V sin(ω τ / 2) in amplitude."""
    t = _t(20.0)
    omega, lag, v = 2 * math.pi, 0.05, 0.2
    arrays = {
        "t": t,
        "P/x_dot_est": np.column_stack([v * np.sin(omega * (t - lag)), np.zeros_like(t)]),
    }
    arrays |= {k: v_ for k, v_ in _arm_arrays(t).items()}
    truth = end_effector_velocity(arrays["P/q"], arrays["P/q_dot"], L1, L2)
    arrays["P/x_dot_est"] += truth - np.column_stack([v * np.sin(omega * t), np.zeros_like(t)])
    rms = np.sqrt(np.mean(np.sum(velocity_estimate_error(arrays, "P", L1, L2) ** 2, axis=1)))
    assert rms == pytest.approx(2 * v * math.sin(omega * lag / 2) / math.sqrt(2), rel=1e-3)


def _two_arm_run(t: np.ndarray, squeeze: float) -> dict[str, np.ndarray]:
    """Two task-space arms holding an object 0.2 m wide that is squeezed by ``squeeze`` [m]."""
    out: dict[str, np.ndarray] = {"t": t}
    for P, side in (("left", -1.0), ("right", 1.0)):
        a = _arm_arrays(t)
        out |= {k.replace("P/", f"{P}/"): v for k, v in a.items()}
        out[f"{P}/error"] = np.zeros((len(t), 2))
        out[f"{P}/tau"] = np.column_stack([np.sin(2 * math.pi * 50 * t), np.zeros_like(t)]) * (
            1.0 if P == "left" else 2.0)
        out[f"{P}/s"] = np.column_stack([np.sin(2 * math.pi * 3 * t + 0.2), np.ones_like(t)])
        out[f"{P}/theta_hat"] = np.zeros((len(t), 3))
        width = 0.1 - 0.5 * squeeze * np.minimum(t / t[-1], 1.0)
        out[f"{P}/x_task"] = np.column_stack([side * width, np.full_like(t, 0.4)])
    out["object"] = out["object_d"] = np.zeros((len(t), 2))
    out["sync_error"] = np.zeros((len(t), 2))
    return out


INFO = {"arms": {P: {"params": {"l1": L1, "l2": L2}} for P in ("left", "right")},
        "sensors": {"encoder/left": {"sent": 0, "dropped": 0}, "side": {"sent": 300, "dropped": 7}}}


def test_two_arm_metrics_per_arm_and_worst_arm() -> None:
    t = _t(3.0)
    m = compute_metrics(_two_arm_run(t, 0.005), ["left", "right"], {"left": "task", "right": "task"},
                        INFO, "ok")
    # sines of amplitude 1 and 2 at 50 Hz: a sine too varies by 4 A per period, so TV = 4 A f
    assert m["chatter_tv_left_Nm_per_s"] == pytest.approx(4 * 1.0 * 50, rel=1e-3)
    assert m["chatter_tv_right_Nm_per_s"] == pytest.approx(4 * 2.0 * 50, rel=1e-3)
    assert m["chatter_tv_Nm_per_s"] == m["chatter_tv_right_Nm_per_s"]  # the worst arm
    assert m["chatter_hf_share_pct"] == pytest.approx(100.0, abs=1e-2)
    assert m["s_zero_crossings_left_per_s"] == pytest.approx(6.0, abs=0.5)
    assert m["rms_velocity_estimate_error_m_per_s"] < 1e-15
    assert m["max_abs_grasp_distance_change_m"] == pytest.approx(0.005)
    assert m["grasp_held"] == 1.0
    assert m["frames_lost"] == 7.0
    assert "rms_tracking_error_left_m" in m and "max_abs_tracking_error_right_m" in m


def test_grasp_lost_when_squeezed_past_the_tolerance_or_stopped() -> None:
    t = _t(3.0)
    spaces = {"left": "task", "right": "task"}
    squeezed = compute_metrics(_two_arm_run(t, 2 * GRASP_TOLERANCE_M), ["left", "right"], spaces, INFO, "ok")
    assert squeezed["grasp_held"] == 0.0
    stopped = compute_metrics(_two_arm_run(t, 0.0), ["left", "right"], spaces, INFO, "diverged")
    assert stopped["grasp_held"] == 0.0


def test_single_arm_names_carry_no_arm_and_need_info_for_velocities() -> None:
    t = _t(2.0)
    arrays = {k.replace("P/", "arm/"): v for k, v in _arm_arrays(t).items()}
    arrays |= {"t": t, "arm/error": np.zeros((len(t), 2)), "arm/tau": np.zeros((len(t), 2)),
               "arm/s": np.zeros((len(t), 2)), "arm/theta_hat": np.zeros((len(t), 3))}
    m = compute_metrics(arrays, ["arm"], {"arm": "joint"})
    assert "chatter_tv_Nm_per_s" in m and not any("_arm_" in k for k in m)
    assert "rms_tracking_error_deg" in m
    assert "rms_velocity_estimate_error_m_per_s" not in m  # no link lengths without info
    assert m["frames_lost"] == 0.0
    assert frames_lost(arrays, {"sensors": {"side": {"frames_lost": 3, "dropped": 12}}}) == 3


def test_frames_lost_counts_dropped_measurements_in_frames() -> None:
    """31 frames of 5 points each: 23 measurements dropped on the camera's line are 4.6 frames."""
    arrays = {"frames/t": np.arange(31) / 60}
    info = {"sensors": {"vision/left": {"sent": 0, "dropped": 0}, "side": {"sent": 155, "dropped": 23}}}
    assert frames_lost(arrays, info) == pytest.approx(4.6)
    assert frames_lost({}, info) == 23.0  # no frame stream: the measurements themselves


# ------------------------------------------------------------------ the comparison's windows
def test_the_steady_part_starts_five_time_constants_in() -> None:
    assert steady_start((10.0, 10.0)) == pytest.approx(0.5)  # the case study's Λ
    assert steady_start((200.0, 50.0)) == pytest.approx(0.1)  # the slowest mode, 1 / 50 s
    assert steady_start([[20.0, 5.0], [5.0, 20.0]]) == pytest.approx(5.0 / 15.0)  # λ_min of the matrix


def _pair(t: np.ndarray) -> dict[str, np.ndarray]:
    """A transient that decays by 0.5 s and a constant steady part: 4 mm then 1 mm of ε on x."""
    eps = np.where(t < 0.5, 4e-3, 1e-3)
    zero = np.zeros((t.size, 2))
    arrays = {"t": t, "sync_error": np.column_stack([eps, 0 * eps]), "object": zero + [0.0, 0.002],
              "object_d": zero, "internal_force": np.where(t < 0.5, -50.0, 20.0)}
    for P, sign in (("left", 1.0), ("right", -1.0)):
        arrays[f"{P}/error"] = np.column_stack([sign * eps / 2, 0 * eps])
        arrays[f"{P}/tau"] = np.column_stack([np.where(t < 0.5, 9.0, 3.0), np.full(t.size, 4.0)])
    return arrays


def test_window_metrics_keep_the_transient_and_the_steady_part_apart() -> None:
    t = _t(2.0)
    m = window_metrics(_pair(t), ["left", "right"], {"left": "task", "right": "task"}, 0.5)
    assert m["max_abs_sync_error_transient_m"] == pytest.approx(4e-3)
    assert m["max_abs_sync_error_steady_m"] == pytest.approx(1e-3)
    assert m["rms_sync_error_steady_m"] == pytest.approx(1e-3)  # a constant: its RMS is itself
    assert m["rms_object_error_steady_m"] == pytest.approx(2e-3) == m["max_abs_object_error_transient_m"]
    assert m["max_abs_internal_force_transient_N"] == 50.0 and m["max_abs_internal_force_steady_N"] == 20.0
    assert m["rms_tracking_error_left_steady_m"] == pytest.approx(0.5e-3)
    assert m["peak_torque_right_transient_Nm"] == 9.0 and m["peak_torque_right_steady_Nm"] == 4.0
    assert m["rms_torque_left_steady_Nm"] == pytest.approx(5.0)  # ‖(3, 4)‖
    short = window_metrics(_pair(t[t < 0.3]), ["left", "right"], {"left": "task", "right": "task"}, 0.5)
    assert not any(k.endswith(("_steady_m", "_steady_N", "_steady_Nm")) for k in short)  # stopped before 0.5


def test_the_integral_metrics_are_beta_times_the_recorded_integral() -> None:
    t = _t(1.0)
    ramp = np.column_stack([3e-6 * t, 4e-6 * t])  # ∫ε [m s] growing with t: ‖∫ε‖ = 5 µm s at 1 s
    arrays = {"t": t, "left/eps_int": ramp, "right/eps_int": -ramp}
    beta = {"left": (75.0, 75.0), "right": [[75.0, 0.0], [0.0, 75.0]]}
    m = integral_metrics(arrays, ["left", "right"], beta, {"left": "task", "right": "task"})
    assert m["final_beta_eps_int_left_m"] == pytest.approx(75 * 5e-6)
    assert m["max_beta_eps_int_right_m"] == pytest.approx(75 * 5e-6)
