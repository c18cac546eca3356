r"""The exact discrete-time closed loop of plant FMU + controller FMU, as the master runs it.

Semantics (fixed by the project)
--------------------------------
The master steps every FMU at t_k = t0 + k h. An output read at t_k is the value
the FMU computed at the end of its previous step, from its state and the inputs
it held over that step; setting an input changes no output before the next
``doStep``.

*Plant FMU* (state x, 12). Over step k it holds the voltages v_k (zero-order
hold) and the base motion b_k = [wd_k, wd'_k] as a ramp wd(t) = wd_k +
(t - t_k) wd'_k (``avis.physics.ramp_hold_step``)::

    x_{k+1} = Phi x_k + G_v v_k + G_b b_k.

Its accelerometer outputs at the end of the step are the accelerations at
t_{k+1}^-, from the state and the inputs held at the end of the ramp::

    a_{k+1} = C_a x_{k+1} + D_v v_k + D_p (wd_k + h wd'_k) + D_r wd'_k
            = C_a x_{k+1} + D_v v_k + D_b' b_k,     D_b' = [D_p, D_r + h D_p]

(``base_output="held"`` uses D_b' = [D_p, D_r] instead, i.e. the position held
at wd_k: choose the one the plant FMU implements). Displacements of M1..M3 are
states only (C_m x_k, no feedthrough).

*Controller FMU* (state xc). Its continuous law (Ac, Bc, Cc, Dc) is
discretised exactly with a zero-order hold on its input over the step,
F_c = e^{Ac h}, G_c = int_0^h e^{Ac s} ds Bc, and its output after the step is
v^c_{k+1} = Cc xc_{k+1} + Dc a^c_k, with a^c_k the input it held.

So each FMU carries the output it will show next, and the loop state is

    z_k = [x_k, a_k, xc_k, v^c_k]      (12 + 8 + n_c + 8)

with a_k the plant's accelerometer outputs and v^c_k the controller's voltage
outputs as they can be read at t_k. One master step applies, for each FMU, a
map that replaces its own blocks given the blocks of the other FMU:

    plant:      x' = Phi x + G_v v^c + G_b b,   a' = C_a x' + D_v v^c + D_b' b
    controller: xc' = F_c xc + G_c a,           v^c' = Cc xc' + Dc a

*Jacobi*: both maps read the old z_k (all outputs read at t_k, then all
FMUs step): one sample of delay through each FMU, two around the loop.

*Gauss-Seidel*: the maps are applied in sequence; the later FMU reads the
outputs the earlier one produced for t_{k+1}. With the plant first the
controller integrates a_{k+1} over [t_k, t_{k+1}] (one sample of loop delay);
with the controller first the plant holds v^c_{k+1} = Cc xc_{k+1} + Dc a_k
over [t_k, t_{k+1}].

Composing the maps gives z_{k+1} = F z_k + G b_k, and the recorded signals at
t_k are y_k = H z_k (D = 0: nothing recorded at t_k depends on b_k).

*Effects.* The plant is the linear realisation of the table model
(:class:`avis.controllers.systems.LoopPlant`), so reaction masses, plate modes, drive
lags and sensor filters are states of x. A voltage delay tau = d h + eps
(0 <= eps < h) is the plant FMU's delay line: over step k the plant holds
u_{k-d-1} for eps, then u_{k-d} (the held voltages shifted by tau), so

    x' = Phi x + Phi(h - eps) Gamma(eps) u_{k-d-1} + Gamma(h - eps) u_{k-d} + G_b b,

and the accelerometers at the end of the step carry D_v u_{k-d}. The loop state then
holds the voltages of the last d (eps = 0) or d + 1 steps, zero at the start (the
FMU's line starts empty).

Sampled transmissibility
------------------------
For a base motion wd(t) = g e^{j w t} sampled at t_k (wd_k = g e^{j w k h},
wd'_k = j w g e^{j w k h}) the steady-state recorded response is
H (zI - F)^{-1} G [g; j w g] e^{j w k h} with z = e^{j w h}; the ratio of the
recorded displacement to the recorded base position is what an H1 estimate of
the co-simulation converges to.
"""

from __future__ import annotations

from typing import Literal, Sequence

import control as ct
import numpy as np

from avis.physics import COORDINATES, ramp_hold_step

from .laws import zoh_matrices
from avis.errors import DesignError

from .systems import ControllerLaw, LoopPlant, base_input_names, controller_law, loop_plant

__all__ = ["Ordering", "zoh_step", "closed_loop_discrete", "sampled_transmissibility",
           "delay_steps"]

Ordering = Literal["jacobi", "gauss-seidel"]
BaseOutput = Literal["ramp-end", "held"]
BaseRate = Literal["exact", "secant"]


def zoh_step(Ac: np.ndarray, Bc: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold step (F_c, G_c) of xc' = Ac xc + Bc u over h (s): the same
    function the controller FMUs embed (:func:`avis.controllers.laws.zoh_matrices`)."""
    return zoh_matrices(Ac, Bc, h)


def delay_steps(delay: float, h: float) -> tuple[int, float]:
    """(d, eps) with delay = d h + eps, 0 <= eps < h (s); an eps within 1e-9 h of 0 or h
    is rounded away, as the plant's delay line merges such slivers."""
    if delay <= 0.0:
        return 0, 0.0
    d = int(np.floor(delay / h + 1e-9))
    eps = delay - d * h
    if eps <= 1e-9 * h:
        eps = 0.0
    elif eps >= h * (1 - 1e-9):
        d, eps = d + 1, 0.0
    return d, eps


def _maps(plant: LoopPlant, law: ControllerLaw, h: float, base_output: BaseOutput):
    """Plant and controller step maps on z = [x, a, delay line, xc, vc] with input b (12)."""
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"step h must be positive and finite, got {h!r}")
    if base_output not in ("ramp-end", "held"):
        raise ValueError(f"base_output must be 'ramp-end' or 'held', got {base_output!r}")
    if np.any(plant.D_disp != 0.0):
        raise DesignError(f"plant {plant.name!r}: displacement outputs with direct feedthrough "
                          "are not supported by the sampled loop")
    Ac, Bc, Cc, Dc = law.matrices()
    A, Bv, Bb, Br = plant.A, plant.B_voltage, plant.B_base, plant.B_base_rate
    step = ramp_hold_step(A, Bv, Bb, Br, h)
    Ca, Da = plant.C_acc, plant.D_acc
    na, nx, nc = plant.n_actuators, plant.n_states, Ac.shape[0]
    ns = Ca.shape[0]
    Dv, Dp, Dr = Da[:, :na], Da[:, na:na + 6], Da[:, na + 6:]
    Db = np.hstack([Dp, Dr + h * Dp]) if base_output == "ramp-end" else np.hstack([Dp, Dr])
    Gb = np.hstack([step.G_base, step.G_base_rate])
    # Voltage delay tau = d h + eps: over step k the plant holds u_{k-d-1} for eps, then
    # u_{k-d} (the delayed staircase); the line keeps the voltages of the last steps.
    d, eps = delay_steps(plant.delay, h)
    if plant.delay == 0.0:
        taps = {0: step.G_voltage}
    elif eps == 0.0:
        taps = {d: step.G_voltage}
    else:
        first = ramp_hold_step(A, Bv, Bb, Br, eps)
        rest = ramp_hold_step(A, Bv, Bb, Br, h - eps)
        taps = {d + 1: rest.Phi @ first.G_voltage, d: rest.G_voltage}
    n_line = max(taps)  # delay-line entries u_{k-1} .. u_{k-n_line}
    held_at_end = d if plant.delay else 0  # the delayed voltage in force at t_{k+1}
    Fc, Gc = zoh_step(Ac, Bc, h)
    sizes = [nx, ns, n_line * na, nc, na]
    offs = np.cumsum([0] + sizes)
    n = int(offs[-1])
    X, Acc, LINE, XC, VC = (slice(offs[i], offs[i + 1]) for i in range(5))

    def source(j: int) -> slice:
        """Where u_{k-j} is in z: the controller output for j = 0, else the line."""
        if j == 0:
            return VC
        return slice(LINE.start + (j - 1) * na, LINE.start + j * na)

    # Plant map: rows of x, a and the delay line replaced, the rest kept.
    P, Pb = np.eye(n), np.zeros((n, 12))
    P[X, :] = 0.0
    P[X, X] = step.Phi
    for j, G in taps.items():
        P[X, source(j)] += G
    Pb[X] = Gb
    P[Acc, :] = Ca @ P[X, :]
    P[Acc, source(held_at_end)] += Dv
    Pb[Acc] = Ca @ Gb + Db
    if n_line:
        P[LINE, :] = 0.0
        for j in range(1, n_line + 1):
            P[source(j), source(j - 1)] = np.eye(na)
    # Controller map: rows of xc and vc replaced.
    Q, Qb = np.eye(n), np.zeros((n, 12))
    Q[XC, :] = 0.0
    Q[XC, XC] = Fc
    Q[XC, Acc] = Gc
    Q[VC, :] = Cc @ Q[XC, :]
    Q[VC, Acc] += Dc
    return (P, Pb), (Q, Qb), (X, Acc, LINE, XC, VC), n


def closed_loop_discrete(model, design, h: float, ordering: Ordering = "jacobi",
                         first: Literal["plant", "controller"] = "plant",
                         base_output: BaseOutput = "ramp-end") -> ct.StateSpace:
    """Discrete closed loop of the co-simulation (module docstring), dt = h (s).

    ``model``: a :class:`~avis.physics.TableModel` (its effects included, a voltage
    delay exactly as the plant FMU's delay line) or a python-control plant named as the
    plant FMU; ``design``: a design or a python-control controller
    (:mod:`avis.controllers.systems`). State z = [x (plant), a (8, plant
    accelerometer outputs), the delay line (the voltages of the last steps, when the
    plant delays them), xc, v (8, controller outputs)]; inputs ``base_x ..
    base_phi_z_dot`` (m, rad, m/s, rad/s) sampled at t_k; outputs as recorded at
    t_k: ``M1_x .. M3_z`` (m), ``acc1 ..`` (m/s2), ``v_A1 ..`` (V). ``first`` is the
    Gauss-Seidel order.
    """
    plant = loop_plant(model)
    law = controller_law(design, plant)
    (P, Pb), (Q, Qb), blk, n = _maps(plant, law, h, base_output)
    if ordering == "jacobi":
        # Both FMUs read z_k: take each FMU's own rows from its map.
        F, G = np.zeros((n, n)), np.zeros((n, 12))
        for rows, (M, Mb) in ((blk[0], (P, Pb)), (blk[1], (P, Pb)), (blk[2], (P, Pb)),
                              (blk[3], (Q, Qb)), (blk[4], (Q, Qb))):
            F[rows], G[rows] = M[rows], Mb[rows]
    elif ordering == "gauss-seidel":
        if first == "plant":
            F, G = Q @ P, Q @ Pb + Qb
        elif first == "controller":
            F, G = P @ Q, P @ Qb + Pb
        else:
            raise ValueError(f"first must be 'plant' or 'controller', got {first!r}")
    else:
        raise ValueError(f"ordering must be 'jacobi' or 'gauss-seidel', got {ordering!r}")
    X, Acc, LINE, XC, VC = blk
    nd, na = plant.C_disp.shape[0], plant.n_actuators
    H = np.zeros((nd + (Acc.stop - Acc.start) + na, n))
    H[:nd, X] = plant.C_disp
    H[nd:nd + Acc.stop - Acc.start, Acc] = np.eye(Acc.stop - Acc.start)
    H[-na:, VC] = np.eye(na)
    n_line = (LINE.stop - LINE.start) // na if na else 0
    states = (list(plant.state_names) + [f"held_{a}" for a in plant.accelerometers]
              + [f"line{j}_{v}" for j in range(1, n_line + 1) for v in plant.voltages]
              + [f"xc{i + 1}" for i in range(XC.stop - XC.start)]
              + [f"held_{v}" for v in plant.voltages])
    return ct.ss(F, G, H, np.zeros((H.shape[0], 12)), dt=h, inputs=base_input_names(),
                 outputs=list(plant.displacements) + list(plant.accelerometers)
                 + list(plant.voltages), states=states,
                 name=f"sampled_loop_{law.name}_{ordering}")


def sampled_transmissibility(model, design, h: float, freqs_hz: Sequence[float],
                             point: str = "M1", axis: str = "z", ordering: Ordering = "jacobi",
                             first: Literal["plant", "controller"] = "plant",
                             base_output: BaseOutput = "ramp-end",
                             base_rate: BaseRate = "exact") -> np.ndarray:
    """Complex transmissibility of the co-simulation: recorded displacement of
    ``point`` along ``axis`` at t_k per sampled base displacement along ``axis``,
    frequencies in Hz below 1/(2h). ``model`` and ``design`` as for
    :func:`closed_loop_discrete`.

    ``base_rate`` is the rate the master feeds with each base sample: ``"exact"``
    (the true derivative, j w times the position) or ``"secant"``
    ((wd_{k+1} - wd_k) / h, i.e. (z - 1) / h times the position), with which the
    plant's ramp is the piecewise-linear interpolant of the samples."""
    if base_rate not in ("exact", "secant"):
        raise ValueError(f"base_rate must be 'exact' or 'secant', got {base_rate!r}")
    f = np.asarray(freqs_hz, dtype=float)
    if np.any(f >= 0.5 / h):
        raise ValueError(f"frequencies must be below the Nyquist frequency {0.5 / h:g} Hz")
    plant = loop_plant(model)
    sys = closed_loop_discrete(plant, design, h, ordering, first, base_output)
    F, G = sys.A, sys.B
    c, _ = plant.displacement_row(point, axis)
    c = np.concatenate([c, np.zeros(F.shape[0] - c.size)])
    g = np.eye(6)[COORDINATES.index(axis)]
    gp, gr = G[:, :6] @ g, G[:, 6:] @ g
    eye = np.eye(F.shape[0])
    out = []
    for fi in f:
        w = 2 * np.pi * fi
        z = np.exp(1j * w * h)
        rate = 1j * w if base_rate == "exact" else (z - 1.0) / h
        out.append(c @ np.linalg.solve(z * eye - F, gp + rate * gr))
    return np.array(out)
