"""Cross-coupling of two arms (eqs. 4.1–4.5, after Sun & Mills).

With ε = e_own − e_peer (eq. 4.1, e = x̃ or q̃) and its integral, the coupling shifts the
reference of the surface and adds a torque:

    E   = e + β ∫ε                        (4.2)
    v_r = v_d − β ε − Λ E                 (4.3, sign as for x̃ = x − x_d)
    a_r = a_d − β ε̇ − Λ (ė + β ε)
    τ  += Mᵀ(−K_ε ε)                       (4.5; M = J in task space, I in joint space)

The Lyapunov function of (4.10), corrected, is then non-increasing (docs/reproduction.md).
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from visionsync.gains import ZERO2, Mat2, mat2

__all__ = ["NoCoupling", "CrossCoupling"]


class NoCoupling:
    """Independent arms (K_ε = β = 0): the task-space controller of ch. 3."""

    k_eps: Mat2 = ZERO2
    beta: Mat2 = ZERO2
    active = False

    def __init__(self) -> None:
        self.eps_int = [0.0, 0.0]

    def integrate(self, eps1: float, eps2: float, dt: float) -> None:
        """Nothing to integrate."""


class CrossCoupling:
    """Coupling gains and the integral ∫ε of one arm's controller.

    Args:
        k_eps: K_ε, diagonal (2,) or 2×2, symmetric positive semi-definite [N/m or N m/rad].
        beta: β, diagonal (2,) or 2×2, symmetric positive semi-definite [1/s].
    """

    active = True

    def __init__(self, k_eps: ArrayLike, beta: ArrayLike) -> None:
        self.k_eps = mat2(k_eps, "coupling.k_eps", allow_zero=True)
        self.beta = mat2(beta, "coupling.beta", allow_zero=True)
        self.eps_int = [0.0, 0.0]

    def integrate(self, eps1: float, eps2: float, dt: float) -> None:
        """∫ε += ε dt (forward Euler at the control rate)."""
        self.eps_int[0] += eps1 * dt
        self.eps_int[1] += eps2 * dt
