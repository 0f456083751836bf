"""Cross-coupling of two arms (eqs. 4.1–4.5, after Sun & Mills).

With ε = e_own − e_peer (eq. 4.1, e = x̃ or q̃) and its integral, the coupling shifts the
reference of the surface and adds a torque:

    E   = e + β ∫ε                        (4.2)
    v_r = v_d − β ε − Λ E                 (4.3, sign as for x̃ = x − x_d)
    a_r = a_d − β ε̇ − Λ (ė + β ε)
    τ  += Mᵀ(−K_ε ε)                       (4.5; M = J in task space, I in joint space)

The Lyapunov function of (4.10), corrected, is then non-increasing (docs/reproduction.md).

Anti-wind-up (``controller.coupling.antiwindup``, off by default). On a rigid grasp ε can never
reach zero: the arms hold the pot between them, so a µm-level offset in the measured ε (a
camera's bias, a base error) is integrated by ∫ε without end, and β ∫ε in (4.2) shifts both
references by millimetres (docs/camera_loop.md, "The welded pot's integral"). Two bounds on the
integral, each a departure from (4.2):

* ``leak`` (rate σ [1/s]): d/dt I = ε − σ I, i.e. E = e + β ∫₀ᵗ e^(−σ(t−w)) ε(w) dw — the
  integrator 1/s of (4.2) becomes the lag 1/(s + σ), so ‖I‖ ≤ max‖ε‖ / σ and a constant offset
  ε₀ leaves β ε₀ / σ instead of β ε₀ t. Ė gains −β σ I, which the proof of (4.10)–(4.16) does not
  cancel: the errors are then ultimately bounded (by a term in β σ ‖I‖), not driven to zero.
* ``clamp`` (bound L per axis [m s or rad s]): I ← min(max(I + ε dt, −L), L), so ‖β I‖ ≤ ‖β‖ √2 L
  at every tick; inside the bound it is (4.2) unchanged.

Forward Euler at the control rate, as the plain integral: ``leak`` I ← I + (ε − σ I) dt.
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from visionsync.errors import ConfigError
from visionsync.gains import ZERO2, Mat2, mat2

__all__ = ["NoCoupling", "CrossCoupling", "ANTIWINDUP"]


class NoCoupling:
    """Independent arms (K_ε = β = 0): the task-space controller of ch. 3."""

    k_eps: Mat2 = ZERO2
    beta: Mat2 = ZERO2
    active = False

    def __init__(self) -> None:
        self.eps_int = [0.0, 0.0]

    def integrate(self, eps1: float, eps2: float, dt: float) -> None:
        """Nothing to integrate."""


#: The anti-wind-up options of the integral (``controller.coupling.antiwindup``).
ANTIWINDUP = ("none", "leak", "clamp")


class CrossCoupling:
    """Coupling gains and the integral ∫ε of one arm's controller.

    Args:
        k_eps: K_ε, diagonal (2,) or 2×2, symmetric positive semi-definite [N/m or N m/rad].
        beta: β, diagonal (2,) or 2×2, symmetric positive semi-definite [1/s].
        antiwindup: ``none`` (eq. 4.2 as it is), ``leak`` or ``clamp`` (see the module).
        leak: σ of ``leak`` [1/s], > 0 there.
        eps_int_max: L of ``clamp``, the bound of each axis of ∫ε [m s or rad s], > 0 there.

    Raises:
        ConfigError: an unknown option, or its parameter not > 0.
    """

    active = True

    def __init__(self, k_eps: ArrayLike, beta: ArrayLike, antiwindup: str = "none", leak: float = 0.0,
                 eps_int_max: float = 0.0) -> None:
        self.k_eps = mat2(k_eps, "coupling.k_eps", allow_zero=True)
        self.beta = mat2(beta, "coupling.beta", allow_zero=True)
        self.eps_int = [0.0, 0.0]
        if antiwindup not in ANTIWINDUP:
            raise ConfigError(f"coupling.antiwindup {antiwindup!r}; valid: {', '.join(ANTIWINDUP)}")
        if antiwindup == "leak" and not leak > 0:
            raise ConfigError(f"coupling.leak must be > 0 with antiwindup 'leak', got {leak}")
        if antiwindup == "clamp" and not eps_int_max > 0:
            raise ConfigError(f"coupling.eps_int_max must be > 0 with antiwindup 'clamp', got {eps_int_max}")
        self.antiwindup = antiwindup
        self.leak = float(leak)
        self.eps_int_max = float(eps_int_max)
        self._option = ANTIWINDUP.index(antiwindup)

    def integrate(self, eps1: float, eps2: float, dt: float) -> None:
        """∫ε += ε dt (forward Euler at the control rate); with ``leak`` I += (ε − σ I) dt, with
        ``clamp`` I ← min(max(I + ε dt, −L), L) per axis."""
        ei = self.eps_int
        option = self._option
        if option == 0:
            ei[0] += eps1 * dt
            ei[1] += eps2 * dt
        elif option == 1:
            sigma = self.leak
            ei[0] += (eps1 - sigma * ei[0]) * dt
            ei[1] += (eps2 - sigma * ei[1]) * dt
        else:
            lim = self.eps_int_max
            ei[0] = min(max(ei[0] + eps1 * dt, -lim), lim)
            ei[1] = min(max(ei[1] + eps2 * dt, -lim), lim)
