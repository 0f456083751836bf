"""A run's joint-state estimates against the simulator's truth: NEES, the disturbance's reference.

The ``estimates`` stream of a dynamics filter (its state and covariance every 10 ms) meets the
recorded true joint state here: the normalized estimation error squared of [q, q̇] (4 dof), and
the disturbance d the nominal model needs to explain the true motion of each control tick,
d = D̂(q) q̈ + Ĉ(q, q̇) q̇ + ĝ(q) − τ with q̈ the true rate's change over the tick (what the
filter's d estimates; :mod:`visionsync.comparison.consistency` reads both).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from visionsync.errors import ConfigError

__all__ = ["NEES_DOF", "nees_arrays", "disturbance_reference"]

#: Degrees of freedom of the NEES: [q1, q2, q1', q2'].
NEES_DOF = 4


def _covariances(tri: NDArray[np.float64]) -> NDArray[np.float64]:
    """Full covariances, shape (N, n, n), from rows of their upper triangles."""
    w = tri.shape[1]
    n = int(round((math.sqrt(8 * w + 1) - 1) / 2))
    iu = np.triu_indices(n)
    P = np.zeros((tri.shape[0], n, n))
    P[:, iu[0], iu[1]] = tri
    P[:, iu[1], iu[0]] = tri
    return P


def nees_arrays(arrays: Mapping[str, NDArray[np.float64]], arms: Sequence[str]
                ) -> dict[str, NDArray[np.float64]]:
    """``estimates/nees`` (N,) and ``estimates/error`` (N, 4): each logged estimate's NEES over
    [q, q̇] and its error x̂ − x against the true joint state (``P/q``, ``P/q_dot``, interpolated
    at the row's time, exact where the row is a recorded tick). Empty without an ``estimates``
    stream."""
    if "estimates/t" not in arrays or arrays["estimates/t"].size == 0:
        return {}
    t, arm = arrays["estimates/t"], arrays["estimates/arm"].astype(int)
    x, P = arrays["estimates/x"], _covariances(arrays["estimates/P"])
    tc = arrays["t"]
    err = np.full((t.size, NEES_DOF), np.nan)
    for i, name in enumerate(arms):
        rows = arm == i
        truth = np.concatenate([arrays[f"{name}/q"], arrays[f"{name}/q_dot"]], axis=1)
        for j in range(NEES_DOF):
            err[rows, j] = x[rows, j] - np.interp(t[rows], tc, truth[:, j], right=np.nan)
    sub = P[:, :NEES_DOF, :NEES_DOF]
    ok = np.isfinite(err).all(axis=1) & np.isfinite(sub).all(axis=(1, 2))
    nees = np.full(t.size, np.nan)
    if ok.any():
        nees[ok] = np.einsum("ti,ti->t", err[ok], np.linalg.solve(sub[ok], err[ok][..., None])[..., 0])
    return {"estimates/nees": nees, "estimates/error": err}


def disturbance_reference(arrays: Mapping[str, NDArray[np.float64]], arm: str, model: Any,
                          control_dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The disturbance the nominal ``model`` needs over each recorded control tick (times (N-1,),
    values (N-1, 2) [N m]); the recording must be at the control rate."""
    from visionsync.dynamics.transition import acceleration

    t = arrays["t"]
    if t.size < 2 or not np.allclose(np.diff(t), control_dt, rtol=1e-6, atol=1e-12):
        raise ConfigError("the disturbance's reference needs timing.record_dt = timing.control_dt")
    q, v, tau = arrays[f"{arm}/q"], arrays[f"{arm}/q_dot"], arrays[f"{arm}/tau"]
    qdd = np.diff(v, axis=0) / control_dt
    th1, th2, th3 = model.theta[:3]
    out = np.empty((t.size - 1, 2))
    for k in range(t.size - 1):
        q1, q2, v1, v2 = q[k, 0], q[k, 1], v[k, 0], v[k, 1]
        # τ + d = D q̈ + n  <=>  d = D (q̈ - a(q, q̇, τ)) with a the model's acceleration under τ
        a1, a2 = acceleration(model, q1, q2, v1, v2, tau[k, 0], tau[k, 1])
        c2 = math.cos(q2)
        e1, e2 = qdd[k, 0] - a1, qdd[k, 1] - a2
        d11, d12 = th1 + 2.0 * th3 * c2, th2 + th3 * c2
        out[k] = (d11 * e1 + d12 * e2, d12 * e1 + th2 * e2)
    return t[:-1], out


