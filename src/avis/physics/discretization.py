"""Exact discretisation of the table model over one communication step.

Over a step [t_k, t_k + h] the inputs are held as follows:

* voltages v: zero-order hold, v(t) = v_k;
* base motion: a ramp consistent with its rate, wd(t) = wd_k + (t - t_k) wd'_k and
  wd'(t) = wd'_k. Position and rate are thus never contradictory inside a step, and
  a base moving at constant velocity is reproduced exactly.

With these holds the step is exact (no integration error):

    x_{k+1} = Phi x_k + G_v v_k + G_p wd_k + G_r wd'_k,

from the matrix exponential of the augmented system
d/dt [x, v, wd, wd'] = [A x + B_v v + B_p wd + B_r wd', 0, wd', 0].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["StepMatrices", "held_input_step", "ramp_hold_step"]


@dataclass(frozen=True)
class StepMatrices:
    """Phi (n x n) and the input matrices G_v, G_p, G_r of one step of length h (s)."""

    h: float
    Phi: np.ndarray
    G_voltage: np.ndarray
    G_base: np.ndarray
    G_base_rate: np.ndarray

    @property
    def G(self) -> np.ndarray:
        """[G_v, G_p, G_r]: x_{k+1} = Phi x_k + G u_k with u = [v, wd, wd']."""
        return np.hstack([self.G_voltage, self.G_base, self.G_base_rate])


def held_input_step(A: np.ndarray, B: np.ndarray, rate_map: np.ndarray | None,
                    h: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, G) with x_{k+1} = Phi x_k + G u_k, exact for x' = A x + B u when every input
    is held over the step except those that ``rate_map`` ramps: d u / dt = rate_map u
    (``rate_map[p, r] = 1`` makes input p a ramp with the rate held in input r).
    One matrix exponential of the augmented system [[A, B], [0, rate_map]] h."""
    from scipy.linalg import expm  # here: importing avis (``avis --help``) needs no scipy

    if not (np.isfinite(h) and h > 0.0):
        raise ValueError(f"step size must be positive and finite, got {h!r}")
    n, m = A.shape[0], B.shape[1]
    F = np.zeros((n + m, n + m))
    F[:n, :n], F[:n, n:] = A, B
    if rate_map is not None:
        F[n:, n:] = rate_map
    E = expm(F * h)
    return E[:n, :n], E[:n, n:]


def ramp_hold_step(A: np.ndarray, B_voltage: np.ndarray, B_base: np.ndarray,
                   B_base_rate: np.ndarray, h: float) -> StepMatrices:
    """Exact step matrices for the holds described in the module docstring."""
    nv, nb = B_voltage.shape[1], B_base.shape[1]
    rate = np.zeros((nv + 2 * nb, nv + 2 * nb))
    rate[nv:nv + nb, nv + nb:] = np.eye(nb)  # d wd / dt = wd'
    Phi, G = held_input_step(A, np.hstack([B_voltage, B_base, B_base_rate]), rate, h)
    return StepMatrices(h, Phi, G[:, :nv], G[:, nv:nv + nb], G[:, nv + nb:])
