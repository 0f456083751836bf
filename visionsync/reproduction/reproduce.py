"""One-command reproduction of the thesis's studies of chapters 3–5.

Four studies (ids are the keys of ``summary.json``):

* ``joint_space`` — sec. 3.2, Table 3.2, Figs. 3.3–3.5;
* ``task_space`` — sec. 3.4, Table 3.3, Figs. 3.6–3.10;
* ``dual_arm`` — sec. 4.3, Table 4.2, Figs. 4.3–4.12 (with and without synchronization);
* ``pot_carry`` — sec. 5.2, Figs. 5.5–5.8 (with and without synchronization).

Interpretation (docs/reproduction.md gives the evidence and the effect of each choice): the arms
move in a vertical plane, so gravity acts on the plant, while the controllers use the source's
three-parameter regressor (3.10)/(3.13), which has no gravity term. Each arm starts at rest on
its trajectory's start, elbow up; physics and control run at 10 kHz.
"""

from __future__ import annotations

import dataclasses as dc
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from visionsync.atomic import OutputTarget, atomic_dir, write_json, write_text
from visionsync.config import EncoderConfig, ExperimentConfig
from visionsync.environment import versions
from visionsync.experiment.compiled import with_hot_path
from visionsync.experiment.runner import RunResult, run_experiment
from visionsync.experiment.store import result_metrics
from visionsync.presets import load_preset
from visionsync.signals import worker_pool

__all__ = ["STUDIES", "THESIS", "Study", "study_configs", "reproduce", "summary_table", "Variant",
           "REPRODUCE_FILES"]

#: What a reproduce (or sensitivity) folder holds: ``--force`` replaces one that holds nothing else.
REPRODUCE_FILES = ("summary.json", "summary.txt", "figures", "sensitivity.json", "sensitivity.md")

log = logging.getLogger(__name__)

Variant = Callable[[ExperimentConfig], ExperimentConfig]


@dataclass(frozen=True)
class Study:
    """A thesis study: a preset and the runs made of it (run name → config transform)."""

    id: str
    preset: str
    title: str
    runs: tuple[str, ...]


STUDIES: dict[str, Study] = {
    s.id: s
    for s in (
        Study("joint_space", "joint_space", "Sec. 3.2 joint-space adaptive controller", ("main",)),
        Study("task_space", "task_space", "Sec. 3.4 task-space adaptive controller", ("main",)),
        Study("dual_arm", "dual_arm", "Sec. 4.3 adaptive synchronous controller", ("sync", "nosync")),
        Study("pot_carry", "pot_carry", "Sec. 5.2 two arms carrying a pot", ("sync", "nosync")),
    )
}

#: The thesis's published numbers, by study and summary metric (None: stated only as a shape).
THESIS: dict[str, dict[str, float | None]] = {
    "joint_space": {  # Table 3.2 [deg]
        "rmse_q1_deg_all": 0.9907,
        "rmse_q1_deg_after_1s": 0.0357,
        "rmse_q1_deg_after_2s": 0.0333,
        "rmse_q2_deg_all": 0.2566,
        "rmse_q2_deg_after_1s": 0.0185,
        "rmse_q2_deg_after_2s": 0.0176,
    },
    "task_space": {  # Table 3.3 [m]; Fig. 3.10: "maximum torque applied is less than 100 Nm"
        "rmse_x1_m_all": 8.231e-5,
        "rmse_x1_m_after_1s": 7.572e-5,
        "rmse_x1_m_after_2s": 7.531e-5,
        "rmse_x2_m_all": 2.519e-4,
        "rmse_x2_m_after_1s": 8.994e-5,
        "rmse_x2_m_after_2s": 7.988e-5,
        "peak_torque_Nm": 100.0,
    },
    "dual_arm": {  # Table 4.2 [m] (manipulator 1 = left, 2 = right); Figs. 4.11, 4.12
        "rmse_x1_left_m_all": 7.072e-4,
        "rmse_x1_left_m_after_1s": 7.022e-4,
        "rmse_x1_left_m_after_2s": 6.998e-4,
        "rmse_x1_left_m_after_6s": 5.009e-4,
        "rmse_x2_left_m_all": 1.156e-4,
        "rmse_x2_left_m_after_1s": 1.149e-4,
        "rmse_x2_left_m_after_2s": 1.144e-4,
        "rmse_x2_left_m_after_6s": 8.26e-5,
        "rmse_x1_right_m_all": 0.001,
        "rmse_x1_right_m_after_1s": 0.001,
        "rmse_x1_right_m_after_2s": 0.001,
        "rmse_x1_right_m_after_6s": 8.636e-4,
        "rmse_x2_right_m_all": 0.002,
        "rmse_x2_right_m_after_1s": 0.001,
        "rmse_x2_right_m_after_2s": 9.378e-4,
        "rmse_x2_right_m_after_6s": 7.083e-4,
        "max_abs_sync_error_m_sync": None,  # "practically settles to zero"
        "max_abs_sync_error_y_m_nosync": 0.0025,  # "around 2.5 mm in the y axis"
        "max_abs_sync_error_m_nosync": None,
    },
    "pot_carry": {  # Figs. 5.5–5.8
        "max_abs_sync_error_m_sync": 0.001,  # "less than a millimeter throughout"
        "max_abs_sync_error_m_nosync": 0.02,  # "around -2 cm at 2 s ... around 2 cm at 4 s"
        "max_abs_pot_error_m": 0.016,  # "the greatest error is around 1.6 cm"
    },
}




def without_sync(cfg: ExperimentConfig) -> ExperimentConfig:
    """The same experiment with K_ε = β = 0 (the task-space controller, sec. 5.2.2)."""
    c = cfg.controller
    return dc.replace(
        cfg, name=f"{cfg.name}_nosync", controller=dc.replace(c, coupling=dc.replace(c.coupling, kind="none"))
    )


def vertical(cfg: ExperimentConfig) -> ExperimentConfig:
    """The experiment on the vertical-plane variant of its scene (gravity acts on the arms)."""
    if cfg.scene.endswith("_vertical"):
        return cfg
    return dc.replace(cfg, scene=f"{cfg.scene}_vertical")


def horizontal(cfg: ExperimentConfig) -> ExperimentConfig:
    """The experiment on the horizontal-plane scene (eq. 3.9 literally: no gravity)."""
    return dc.replace(cfg, scene=cfg.scene.removesuffix("_vertical"))


def study_configs(variant: Variant | None = None) -> dict[tuple[str, str], ExperimentConfig]:
    """Every run of every study under the chosen interpretation, by (study id, run name)."""
    out = {}
    for study in STUDIES.values():
        base = vertical(load_preset(study.preset))
        if variant is not None:
            base = variant(base)
        for run in study.runs:
            out[(study.id, run)] = without_sync(base) if run == "nosync" else base
    return out


def _run(cfg: ExperimentConfig) -> RunResult:
    return run_experiment(cfg, progress=False)


def run_all(
    configs: dict[Any, ExperimentConfig], workers: int = 2, progress: bool = True
) -> dict[Any, RunResult]:
    """Run configs in ``workers`` spawned processes (1: in this process).

    The workers end with this process: on an error, Ctrl-C or SIGTERM here they are terminated,
    and if this process is killed outright they exit on their own (:func:`visionsync.signals.worker_pool`).
    """
    keys = list(configs)
    if workers <= 1:
        results = {}
        for k in _bar(keys, progress):
            results[k] = _run(configs[k])
        return results
    with worker_pool(workers) as pool:
        futures = {k: pool.submit(_run, configs[k]) for k in keys}
        results = {}
        for k in _bar(keys, progress):
            results[k] = futures[k].result()
        return results


def _bar(keys: list[Any], progress: bool) -> Any:
    if not progress:
        return keys
    from tqdm import tqdm

    return tqdm(keys, desc="reproduce", unit="run")


def study_metrics(study_id: str, results: dict[str, RunResult]) -> dict[str, float]:
    """Summary metrics of one study from its runs (names of :data:`THESIS`)."""
    out: dict[str, float] = {}
    if study_id in ("joint_space", "task_space"):
        m = result_metrics(results["main"])
        for k, v in m.items():
            if k.startswith("rmse") and not k.endswith("after_6s"):
                out[k] = v
        if study_id == "task_space":
            out["peak_torque_Nm"] = max(m["peak_torque_1_Nm"], m["peak_torque_2_Nm"])
        return out
    sync, nosync = result_metrics(results["sync"]), result_metrics(results["nosync"])
    if study_id == "dual_arm":
        out.update({k: v for k, v in sync.items() if k.startswith("rmse")})
    for tag, m in (("sync", sync), ("nosync", nosync)):
        out[f"max_abs_sync_error_m_{tag}"] = m["max_abs_sync_error_m"]
        out[f"max_abs_sync_error_y_m_{tag}"] = m["max_abs_sync_error_y_m"]
    if study_id == "pot_carry":
        out["max_abs_pot_error_m"] = sync["max_abs_object_error_m"]
        out["max_abs_pot_error_m_nosync"] = nosync["max_abs_object_error_m"]
        if "max_abs_internal_force_N" in sync:  # coupled scenes: the pot is a body held at two points
            out["max_abs_internal_force_N_sync"] = sync["max_abs_internal_force_N"]
            out["max_abs_internal_force_N_nosync"] = nosync["max_abs_internal_force_N"]
    return out


def summary(results: dict[tuple[str, str], RunResult]) -> dict[str, Any]:
    """The ``summary.json`` mapping: study id → {"metrics": {name: {"thesis", "ours"}}, ...}."""
    out: dict[str, Any] = {}
    for sid, study in STUDIES.items():
        runs = {r: results[(sid, r)] for r in study.runs}
        ours = study_metrics(sid, runs)
        thesis = THESIS[sid]
        names = list(thesis) + [k for k in ours if k not in thesis]
        out[sid] = {
            "title": study.title,
            "status": {r: res.status for r, res in runs.items()},
            "scene": runs[study.runs[0]].config.scene,
            "metrics": {k: {"thesis": thesis.get(k), "ours": ours.get(k)} for k in names},
        }
    return out


def summary_table(summ: dict[str, Any]) -> str:
    """Side-by-side text table of a summary."""
    lines = []
    for sid, study in summ.items():
        lines.append(f"{sid}  ({study['title']}; scene {study['scene']})")
        lines.append(f"  {'metric':38s} {'thesis':>12s} {'ours':>12s} {'ours/thesis':>12s}")
        for k, v in study["metrics"].items():
            th, ours = v["thesis"], v["ours"]
            ratio = f"{ours / th:12.3g}" if th and ours is not None else f"{'':12s}"
            ths = f"{th:12.4g}" if th is not None else f"{'-':>12s}"
            os_ = f"{ours:12.4g}" if ours is not None else f"{'-':>12s}"
            lines.append(f"  {k:38s} {ths} {os_} {ratio}")
        lines.append("")
    return "\n".join(lines)


def reproduce(out: Path | OutputTarget, workers: int = 2, progress: bool = True, figures: bool = True,
              hot_path: str | None = None) -> dict[str, Any]:
    """Run all studies and write ``summary.json``, ``summary.txt`` and the numbered figures.

    ``out`` is a new folder (or a checked target, which may allow ``--force``), checked before
    any run starts. ``hot_path`` (``python``, ``compiled``, ``auto``) sets every run's
    ``timing.hot_path``; None keeps the presets' (``auto``).
    """
    from visionsync.reproduction.figures import thesis_figures

    configs = {k: with_hot_path(c, hot_path) for k, c in study_configs().items()}
    with atomic_dir(out) as tmp:
        results = run_all(configs, workers=workers, progress=progress)
        summ = summary(results)
        write_json(tmp / "summary.json", {**summ, "versions": versions()})
        write_text(tmp / "summary.txt", summary_table(summ))
        if figures:
            thesis_figures(results, tmp / "figures")
    return summ


# ---------------------------------------------------------------------------- sensitivity
def _timing(physics_dt: float, control_dt: float) -> Variant:
    def apply(cfg: ExperimentConfig) -> ExperimentConfig:
        return dc.replace(
            cfg,
            timing=dc.replace(
                cfg.timing,
                physics_dt=physics_dt,
                control_dt=control_dt,
                record_dt=max(control_dt, cfg.timing.record_dt),
            ),
        )

    return apply


def _gravity_model(cfg: ExperimentConfig) -> ExperimentConfig:
    c = cfg.controller
    ad = c.adaptation
    diagonal = [g for g in ad.gamma if isinstance(g, float)]
    if len(diagonal) != len(ad.gamma):
        raise ValueError("the gravity-model variant needs a diagonal gamma")
    gamma = tuple(diagonal) + (0.1, 0.1)
    return dc.replace(
        cfg,
        controller=dc.replace(
            c,
            model="planar5",
            adaptation=dc.replace(ad, gamma=gamma, theta_hat0=tuple(ad.theta_hat0) + (0.0, 0.0)),
        ),
    )


def _arms(**changes: Any) -> Variant:
    def apply(cfg: ExperimentConfig) -> ExperimentConfig:
        return dc.replace(cfg, arms=tuple(dc.replace(a, **changes) for a in cfg.arms))

    return apply


def _moving_start(cfg: ExperimentConfig) -> ExperimentConfig:
    """Start with the desired joint rates (matters for the sinusoid only; the cubics start at rest)."""
    if cfg.controller.space != "joint":
        return cfg
    arms = []
    for a in cfg.arms:
        tr = a.trajectory
        rate = (
            tuple(v * tr.omega * 3.141592653589793 / 180.0 for v in tr.amplitude)
            if tr.kind == "sinusoid"
            else (0.0, 0.0)
        )
        arms.append(dc.replace(a, q_dot0=rate))
    return dc.replace(cfg, arms=tuple(arms))


def _coupled_pot(cfg: ExperimentConfig) -> ExperimentConfig:
    if not cfg.scene.startswith("pot_carry") or "coupled" in cfg.scene:
        return cfg
    return dc.replace(cfg, scene=cfg.scene.replace("pot_carry", "pot_carry_coupled", 1))


def _encoder(cfg: ExperimentConfig) -> ExperimentConfig:
    """``cfg`` read through encoders of 2^19 counts (200 Hz rate filter) on its joint sensor's timing."""
    joint = cfg.joint_sensor or EncoderConfig()
    encoder = EncoderConfig(counts_per_rev=1 << 19, velocity_cutoff_hz=200.0, period=joint.period,
                            phase=joint.phase, latency=joint.latency)
    return dc.replace(cfg, sensors=(encoder,), estimator=dc.replace(cfg.estimator, base_bias=False))


#: Interpretation variants: name → (what changes, transform of the reproduction configs).
VARIANTS: dict[str, tuple[str, Variant]] = {
    "horizontal": ("horizontal plane: eq. (3.9) literally, no gravity on the plant", horizontal),
    "gravity_model": ("vertical plane, gravity-extended regressor planar5 (Γ4 = Γ5 = 0.1)", _gravity_model),
    "step_50us": ("physics and control at 20 kHz (half the step)", _timing(5e-5, 5e-5)),
    "step_200us": ("physics and control at 5 kHz", _timing(2e-4, 2e-4)),
    "control_1khz": ("control at 1 kHz, physics at 10 kHz", _timing(1e-4, 1e-3)),
    "moving_start": ("start with the desired joint rates (sinusoid)", _moving_start),
    "elbow_down": ("elbow-down inverse-kinematics branch", _arms(elbow="down")),
    "offset_1deg": ("start 1 deg off the trajectory on every joint", _arms(q0_offset_deg=(1.0, 1.0))),
    "encoder": ("encoders of 2^19 counts/rev, rate by filtered difference (200 Hz)", _encoder),
    "coupled_pot": ("case study with the 6 kg pot a body held at both grasp points", _coupled_pot),
}

#: Metrics shown per study in the sensitivity tables.
KEY_METRICS: dict[str, tuple[str, ...]] = {
    "joint_space": ("rmse_q1_deg_all", "rmse_q1_deg_after_1s", "rmse_q2_deg_all", "rmse_q2_deg_after_1s"),
    "task_space": ("rmse_x1_m_all", "rmse_x2_m_all", "rmse_x2_m_after_1s", "peak_torque_Nm"),
    "dual_arm": (
        "rmse_x1_left_m_all",
        "rmse_x2_right_m_all",
        "max_abs_sync_error_m_sync",
        "max_abs_sync_error_m_nosync",
    ),
    "pot_carry": ("max_abs_sync_error_m_sync", "max_abs_sync_error_m_nosync", "max_abs_pot_error_m",
                  "max_abs_internal_force_N_sync", "max_abs_internal_force_N_nosync"),
}


def sensitivity(
    out: Path | OutputTarget, workers: int = 2, progress: bool = True,
    variants: tuple[str, ...] | None = None, hot_path: str | None = None,
) -> dict[str, Any]:
    """Summaries of the reproduction under each interpretation variant; writes JSON and Markdown
    (``hot_path`` as for :func:`reproduce`)."""
    names = ("baseline",) + tuple(variants or VARIANTS)
    configs: dict[Any, ExperimentConfig] = {}
    for v in names:
        transform = None if v == "baseline" else VARIANTS[v][1]
        for key, cfg in study_configs(transform).items():
            configs[(v,) + key] = with_hot_path(cfg, hot_path)
    with atomic_dir(out) as tmp:
        results = run_all(configs, workers=workers, progress=progress)
        table: dict[str, Any] = {}
        for v in names:
            res = {k[1:]: r for k, r in results.items() if k[0] == v}
            summ = summary(res)
            table[v] = {
                "description": "as reproduced" if v == "baseline" else VARIANTS[v][0],
                "status": {sid: s["status"] for sid, s in summ.items()},
                "messages": {
                    f"{k[1]}/{k[2]}": r.message for k, r in results.items() if k[0] == v and r.message
                },
                "metrics": {
                    sid: {m: s["metrics"].get(m, {}).get("ours") for m in KEY_METRICS[sid]}
                    for sid, s in summ.items()
                },
            }
        write_json(tmp / "sensitivity.json", {**table, "versions": versions()})
        write_text(tmp / "sensitivity.md", sensitivity_markdown(table))
    return table


def sensitivity_markdown(table: dict[str, Any]) -> str:
    """Markdown tables (one per study) of a sensitivity study."""
    lines = []
    for sid, keys in KEY_METRICS.items():
        lines.append(f"#### {sid}\n")
        lines.append("| variant | " + " | ".join(f"`{k}`" for k in keys) + " |")
        lines.append("|---|" + "---:|" * len(keys))
        thesis = THESIS[sid]
        lines.append(
            "| **thesis** | "
            + " | ".join(f"{thesis[k]:.4g}" if thesis.get(k) is not None else "–" for k in keys)
            + " |"
        )
        for v, row in table.items():
            diverged = [r for r, st in row["status"][sid].items() if st != "ok"]
            cells = []
            for k in keys:
                val = row["metrics"][sid][k]
                cells.append(
                    "diverged" if diverged and val is None else (f"{val:.4g}" if val is not None else "–")
                )
            note = f" (diverged: {', '.join(diverged)})" if diverged else ""
            lines.append(f"| {v}{note} | " + " | ".join(cells) + " |")
        lines.append("")
    lines.append("Variants:\n")
    for v, row in table.items():
        lines.append(f"- `{v}`: {row['description']}")
        for run, msg in row["messages"].items():
            lines.append(f"  - {run}: {msg}")
    return "\n".join(lines) + "\n"
