"""What each figure of a comparison shows, in words: its alt text, from the rows it draws.

Each text says what is plotted against what, for which runs, and the range of the figure's key
number across the runs (their names with it), so that a reader who cannot see the image reads
what it shows.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

from visionsync.comparison.headline import mm
from visionsync.comparison.rows import CRITERION, RunRow

__all__ = ["alt_text", "WHAT"]

#: stem → (what is plotted, the metric whose range the text gives, its words, the runs it covers).
WHAT: dict[str, tuple[str, str, str, str]] = {
    "sync_error": ("the synchronization error ‖ε₁₂‖ in mm, log scale, against time, with synchronization "
                   "(top) and without (bottom), each run's largest value before and after the steady part's "
                   "start marked", CRITERION, "the steady RMS with synchronization", "sync"),
    "pot_error": ("the pot's position error ‖p − p_d‖ in mm against time, every run",
                  "max_abs_pot_error_steady_m", "the largest steady pot error", "all"),
    "internal_force": ("the internal force between the grasps in N against time, with synchronization (top) "
                       "and without (bottom)", "max_abs_internal_force_N", "the peak internal force", "all"),
    "sync_integral": ("β∫ε, the synchronization term's integral, the first arm's x and y in mm against "
                      "time, runs with synchronization", "final_beta_eps_int_m",
                      "its size at the end (the worse arm)", "sync"),
    "tracking_error": ("each arm's tracking error ‖x̃‖ in mm against time, every run", "", "", "all"),
    "estimate_error": ("each camera mode's end-effector estimate error ‖x̂ − x‖ in mm against time", "", "",
                       "camera"),
    "velocity_estimate_error": ("the 50 ms rolling RMS of each arm's velocity-estimate error ‖ẋ̂ − ẋ‖ in mm/s "
                                "against time, runs with synchronization",
                                "rms_velocity_estimate_error_m_per_s",
                                "the worse arm's RMS", "sync"),
    "theta_hat": ("each arm's parameter estimates Θ̂ against time, runs with synchronization", "", "", "sync"),
    "torque": ("each joint's torque τ in N m against time, runs with synchronization", "", "", "sync"),
}

_FORMAT: dict[str, Callable[[float], str]] = {
    "max_abs_internal_force_N": lambda v: f"{v:.0f} N",
    "rms_velocity_estimate_error_m_per_s": lambda v: f"{1e3 * v:.1f} mm/s",
}


def _covers(rows: Sequence[RunRow], which: str) -> list[RunRow]:
    main = [r for r in rows if not r.variant]
    if which == "sync":
        return [r for r in main if r.run == "sync"]
    if which == "camera":
        return [r for r in main if r.camera]
    return main


def alt_text(stem: str, rows: Sequence[RunRow], names: Mapping[str, str], transient_s: float | None) -> str:
    """The alt text of figure ``stem`` (see the module)."""
    what, metric, words, which = WHAT.get(stem, (stem.replace("_", " "), "", "", "all"))
    covered = _covers(rows, which)
    stopped = [r for r in covered if not r.finished]
    out = f"Line chart of {what}: {len(covered)} runs"
    if stopped:
        out += f", {len(stopped)} of them drawn up to their stop"
    if transient_s is not None and stem == "sync_error":
        out += f"; the steady part starts at {transient_s:g} s"
    values = [(v, r) for r in covered if r.finished and metric
              for v in (r.metric(metric),) if v is not None]
    if values:
        fmt = _FORMAT.get(metric, mm)
        (lo, a), (hi, b) = min(values, key=lambda x: x[0]), max(values, key=lambda x: x[0])
        out += (f"; {words} of the finished runs goes from {fmt(lo)} ({names[a.column]} {a.run}) to "
                f"{fmt(hi)} ({names[b.column]} {b.run})")
    return out + "."
