"""Gain matrices: 2×2 gains as flat float tuples (a11, a12, a21, a22) and their checks.

The flat tuples are the control hot path's linear algebra.

Small-matrix NumPy costs microseconds per call in call overhead; these cost tens of nanoseconds.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from visionsync.errors import ConfigError

__all__ = ["Mat2", "mat2", "ZERO2", "is_zero", "lyapunov_gain_check"]

Mat2 = tuple[float, float, float, float]
ZERO2: Mat2 = (0.0, 0.0, 0.0, 0.0)


def mat2(value: ArrayLike, name: str, *, spd: bool = True, allow_zero: bool = False) -> Mat2:
    """A 2×2 gain from a diagonal (shape (2,)) or a full matrix (shape (2, 2)).

    Raises:
        ConfigError: if the shape is wrong, or (``spd``) the matrix is not symmetric positive
            definite (positive semi-definite zero allowed when ``allow_zero``).
    """
    a = np.asarray(value, dtype=float)
    if a.shape == (2,):
        a = np.diag(a)
    if a.shape != (2, 2) or not np.all(np.isfinite(a)):
        raise ConfigError(f"{name} must be 2 numbers (a diagonal) or a 2x2 matrix, got {value!r}")
    if spd:
        if not np.allclose(a, a.T, rtol=0, atol=1e-12 * max(1.0, float(np.abs(a).max()))):
            raise ConfigError(f"{name} must be symmetric, got {a.tolist()}")
        eig = np.linalg.eigvalsh(a)
        if allow_zero and np.all(a == 0):
            pass
        elif not eig.min() > 0:
            raise ConfigError(f"{name} must be positive definite, got eigenvalues {eig.round(6).tolist()}")
    return float(a[0, 0]), float(a[0, 1]), float(a[1, 0]), float(a[1, 1])


def is_zero(m: Mat2) -> bool:
    """Whether every entry is zero."""
    return not any(m)


def lyapunov_gain_check(lam: Mat2, k_eps: Mat2, beta: Mat2) -> str | None:
    """Why the gains break the Lyapunov proof (4.10)–(4.16), or None if they satisfy it.

    The corrected proof needs K_ε Λ β symmetric positive semi-definite and K_ε (2β + Λ) positive
    semi-definite (both hold for diagonal gains).
    """
    L, K, B = (np.array(m).reshape(2, 2) for m in (lam, k_eps, beta))
    klb = K @ L @ B
    if not np.allclose(klb, klb.T, atol=1e-9 * max(1.0, float(np.abs(klb).max()))):
        return "K_eps Lambda beta must be symmetric (use diagonal gains)"
    sym = 0.5 * (K @ (2 * B + L) + (K @ (2 * B + L)).T)
    if np.linalg.eigvalsh(klb).min() < -1e-9 or np.linalg.eigvalsh(sym).min() < -1e-9:
        return "K_eps Lambda beta and K_eps (2 beta + Lambda) must be positive semi-definite"
    return None
