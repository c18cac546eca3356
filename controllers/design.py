"""Controller designs for the isolation table: passive, decentralized SISO and MIMO.

Every design is a continuous-time LTI controller from the eight built-in
accelerometers (``acc1 .. acc8``, m/s2) to the eight actuator voltages
(``v_A1 .. v_A8``, V)::

    xc' = Ac xc + Bc a,    v = Cc xc + Dc a.

* :class:`PassiveDesign` -- no control, ``v = 0``.
* :class:`SisoDesign` -- the as-built decentralized scheme (paper, section 4.1):
  each actuator r is driven by a proportional-derivative law on its own
  collocated accelerometer r,

      v_r = -(kp_r + kd_r s) / (s + wc)^2 * a_r.

  Above the leak frequency wc, ``a_r / (s + wc)^2`` is the absolute displacement
  of the actuator point (``a_r / s^2``), so the law is a PD on absolute
  displacement: a *sky-hook* spring (``e_r kp_r``, N/m) and a sky-hook damper
  (``e_r kd_r``, N s/m) between the plate and inertial space. The leaky double
  integration keeps the law proper, strictly proper (no algebraic loop with the
  accelerometers' direct feedthrough of the actuator force) and free of drift at
  DC (below wc the law fades to a small added mass, ``e_r kp_r / wc^2``).
* :class:`MimoDesign` -- state feedback ``v = -K x`` with K by pole placement on
  (A, B_voltage) and x estimated by a full-order observer from the eight
  accelerometers. The accelerometers feed the voltages through (D != 0), so the
  innovation is ``a - C xhat - D v``; with ``v = -K xhat`` the controller is

      Ac = A - B K - L (C - D K),  Bc = L,  Cc = -K,  Dc = 0.

Closed loops with the base motion as input (``closed_loop_continuous``,
``closed_loop_transmissibility``), loop margins and a stability report are here
too; the sampled co-simulation loop is in ``avis.controllers.sampled_loop``.

Example
-------
>>> from avis.physics import TableModel, reference_table
>>> model = TableModel(reference_table())
>>> siso = siso_design(model)
>>> siso.controller_ss().ninputs, siso.controller_ss().noutputs
(8, 8)
>>> round(siso.parameters()["wc"], 4)
3.1416
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol, Sequence

import control as ct
import numpy as np

from avis.errors import DesignError
from avis.physics import COORDINATES, TableModel

from .sampled_loop import closed_loop_discrete
from .systems import ControllerLaw, LoopPlant, base_input_names, controller_law, load_matrices, loop_plant

__all__ = [
    "ControllerDesign", "PassiveDesign", "SisoDesign", "MimoDesign",
    "passive_design", "siso_design", "mimo_design",
    "controller_names", "closed_loop_outputs", "closed_loop_continuous",
    "closed_loop_transmissibility", "LoopMargins", "loop_margins", "grid_margins",
    "StabilityReport", "stability_report", "loop_check", "DesignError", "PADE_ORDER",
]

#: order of the Pade approximation of a voltage delay in continuous-time state spaces
PADE_ORDER = 6

MEASUREMENT_POINTS = ("M1", "M2", "M3")
AXES = ("x", "y", "z")


# ----------------------------------------------------------------------------- designs
class ControllerDesign(Protocol):
    """What every design offers: a name, its LTI matrices and its FMU parameters."""

    name: str

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...

    def controller_ss(self) -> ct.StateSpace: ...

    def parameters(self) -> dict[str, float]: ...


def controller_names(model) -> tuple[list[str], list[str]]:
    """Controller input names (accelerometers, m/s2) and output names (voltages, V) of a
    :class:`TableModel` or a python-control plant."""
    if isinstance(model, TableModel):
        return (list(model.table.accelerometer_names),
                [f"v_{a}" for a in model.table.actuator_names])
    plant = loop_plant(model)
    return list(plant.accelerometers), list(plant.voltages)


def _as_ss(design, model_inputs: list[str], model_outputs: list[str]) -> ct.StateSpace:
    Ac, Bc, Cc, Dc = design.matrices()
    n = Ac.shape[0]
    return ct.ss(Ac, Bc, Cc, Dc, inputs=model_inputs, outputs=model_outputs,
                 states=[f"xc{i + 1}" for i in range(n)], name=design.name)


@dataclass(frozen=True)
class PassiveDesign:
    """No control: every voltage is zero."""

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    name: str = "passive"

    def matrices(self):
        n_in, n_out = len(self.inputs), len(self.outputs)
        return np.zeros((0, 0)), np.zeros((0, n_in)), np.zeros((n_out, 0)), np.zeros((n_out, n_in))

    def controller_ss(self) -> ct.StateSpace:
        return _as_ss(self, list(self.inputs), list(self.outputs))

    def parameters(self) -> dict[str, float]:
        return {}


@dataclass(frozen=True)
class SisoDesign:
    """Decentralized PD law ``v_r = -(kp_r + kd_r s) / (s + wc)^2 a_r`` per actuator.

    ``kp`` (V/m) and ``kd`` (V s/m) per actuator, in the table's actuator order;
    ``wc`` (rad/s) the leak of the double integrator. ``stiffness_ratio``,
    ``damping_ratio`` and ``leak_hz`` record the targets the gains came from.
    """

    actuators: tuple[str, ...]
    accelerometers: tuple[str, ...]
    kp: np.ndarray
    kd: np.ndarray
    wc: float
    stiffness_ratio: float = float("nan")
    damping_ratio: float = float("nan")
    name: str = "siso"

    def channel_tf(self, r: int) -> ct.TransferFunction:
        """The law of actuator index r as a transfer function (V per m/s2), sign included."""
        return ct.tf([-self.kd[r], -self.kp[r]], [1.0, 2 * self.wc, self.wc ** 2])

    def channel_response(self, r: int, freqs_hz: Sequence[float]) -> np.ndarray:
        """Complex frequency response of the law of actuator index r (V per m/s2)."""
        s = 2j * np.pi * np.asarray(freqs_hz, dtype=float)
        return -(self.kp[r] + self.kd[r] * s) / (s + self.wc) ** 2

    def matrices(self):
        # Per channel, controllable canonical form of -(kp + kd s)/(s^2 + 2 wc s + wc^2):
        # states (q, q'), q'' = -wc^2 q - 2 wc q' + a, v = -(kp q + kd q').
        n = len(self.actuators)
        Ac, Bc = np.zeros((2 * n, 2 * n)), np.zeros((2 * n, n))
        Cc, Dc = np.zeros((n, 2 * n)), np.zeros((n, n))
        for r in range(n):
            i = 2 * r
            Ac[i, i + 1] = 1.0
            Ac[i + 1, i], Ac[i + 1, i + 1] = -self.wc ** 2, -2.0 * self.wc
            Bc[i + 1, r] = 1.0
            Cc[r, i], Cc[r, i + 1] = -self.kp[r], -self.kd[r]
        return Ac, Bc, Cc, Dc

    def controller_ss(self) -> ct.StateSpace:
        return _as_ss(self, list(self.accelerometers), [f"v_{a}" for a in self.actuators])

    def parameters(self) -> dict[str, float]:
        """FMU parameters: ``kp_A1`` .. (V/m), ``kd_A1`` .. (V s/m), ``wc`` (rad/s)."""
        out = {f"kp_{a}": float(k) for a, k in zip(self.actuators, self.kp)}
        out.update({f"kd_{a}": float(k) for a, k in zip(self.actuators, self.kd)})
        out["wc"] = float(self.wc)
        return out

    @staticmethod
    def parameter_units() -> dict[str, str]:
        return {"kp": "V/m", "kd": "V s/m", "wc": "rad/s"}


@dataclass(frozen=True)
class MimoDesign:
    """State feedback ``v = -K xhat`` with a full-order observer (gain L).

    ``A, B, C, D`` are the design model (plant 12 states, 8 voltages, 8
    accelerometers, D the voltage feedthrough of the accelerometers); ``poles``
    and ``observer_poles`` (rad/s, complex) those requested from ``control.place``.
    """

    actuators: tuple[str, ...]
    accelerometers: tuple[str, ...]
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    K: np.ndarray
    L: np.ndarray
    poles: np.ndarray
    observer_poles: np.ndarray
    name: str = "mimo"

    def matrices(self):
        A, B, C, D, K, L = self.A, self.B, self.C, self.D, self.K, self.L
        return A - B @ K - L @ (C - D @ K), L.copy(), -K, np.zeros((K.shape[0], L.shape[1]))

    def controller_ss(self) -> ct.StateSpace:
        return _as_ss(self, list(self.accelerometers), [f"v_{a}" for a in self.actuators])

    def parameters(self) -> dict[str, float]:
        """FMU parameters ``K[i,j]`` (V/m or V s/m) and ``L[i,j]``, indices 1-based."""
        out = {f"K[{i + 1},{j + 1}]": float(self.K[i, j])
               for i in range(self.K.shape[0]) for j in range(self.K.shape[1])}
        out.update({f"L[{i + 1},{j + 1}]": float(self.L[i, j])
                    for i in range(self.L.shape[0]) for j in range(self.L.shape[1])})
        return out


def passive_design(model: TableModel) -> PassiveDesign:
    """The zero controller with the model's accelerometer and voltage names."""
    inputs, outputs = controller_names(model)
    return PassiveDesign(tuple(inputs), tuple(outputs))


def _mode_data(model: TableModel, coordinate: str) -> tuple[float, float, float]:
    """(mass, stiffness, damping) of the single-coordinate model of ``coordinate``."""
    i = COORDINATES.index(coordinate)
    return float(model.M[i, i]), float(model.K[i, i]), float(model.D[i, i])


def siso_design(model: TableModel, stiffness_ratio: float = 1.25, damping_ratio: float = 0.5,
                leak_hz: float = 0.5) -> SisoDesign:
    """Decentralized sky-hook PD design from the table model.

    Each actuator group is designed on the single-coordinate model along its
    direction (mass m, suspension stiffness k and damping d of that coordinate of
    M, K, D): the sky-hook spring adds ``stiffness_ratio * k`` and the sky-hook
    damper brings the raised mode to ``damping_ratio``:

        k_add = rho k,   c_add = 2 zeta sqrt((1 + rho) k m) - d.

    The group's actuators share ``k_add`` and ``c_add`` equally in force; each
    actuator's voltage gains are the force gains divided by its constant e_r
    (N/V), so equal accelerations give equal forces and the group drives its
    coordinate alone (no rocking from a vertical base motion). Vertical
    actuators form the z group; horizontal ones the x or y group by direction.
    ``leak_hz`` (Hz) sets wc = 2 pi leak_hz, well below the 1 Hz band start.
    """
    if not isinstance(model, TableModel):
        raise DesignError("siso_design needs the table model (avis.physics.TableModel): it "
                          "reads the masses, stiffnesses and actuator directions; with a "
                          f"{type(model).__name__} design the law in python-control and pass "
                          "it to the loop functions")
    if not (stiffness_ratio >= 0 and damping_ratio > 0 and leak_hz > 0):
        raise DesignError("stiffness_ratio must be >= 0, damping_ratio and leak_hz > 0; got "
                          f"{stiffness_ratio!r}, {damping_ratio!r}, {leak_hz!r}")
    groups: dict[str, list[int]] = {}
    for r, act in enumerate(model.table.actuators):
        n = np.abs(np.asarray(act.direction, dtype=float))
        axis = "xyz"[int(np.argmax(n))]
        if n.max() < 0.999:
            raise DesignError(f"actuator {act.name}: direction {act.direction} is not along an axis; "
                              "the decentralized design needs axis-aligned actuators")
        groups.setdefault(axis, []).append(r)
    kp = np.zeros(model.n_actuators)
    kd = np.zeros(model.n_actuators)
    for axis, members in groups.items():
        m, k, d = _mode_data(model, axis)
        k_add = stiffness_ratio * k
        c_add = 2.0 * damping_ratio * np.sqrt((1.0 + stiffness_ratio) * k * m) - d
        if c_add <= 0:
            raise DesignError(f"{axis} group: passive damping already exceeds damping_ratio "
                              f"{damping_ratio} (needed sky-hook damping {c_add:.3g} N s/m)")
        for r in members:
            e = model.table.actuators[r].e
            kp[r] = k_add / len(members) / e
            kd[r] = c_add / len(members) / e
    inputs, outputs = controller_names(model)
    return SisoDesign(tuple(model.table.actuator_names), tuple(inputs), kp, kd,
                      2 * np.pi * leak_hz, stiffness_ratio, damping_ratio)


def default_mimo_poles(model, damping_ratio: float = 0.7,
                       speedup: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop modes with damping raised to ``damping_ratio`` at the same natural
    frequency; observer poles the same pattern ``speedup`` times faster. ``model``: a
    :class:`TableModel`, a python-control plant or a ``LoopPlant``."""
    lam = np.linalg.eigvals(loop_plant(model).A)
    wn = np.unique(np.round(np.abs(lam), 9))
    upper = wn * (-damping_ratio + 1j * np.sqrt(1 - damping_ratio ** 2))
    poles = np.concatenate([upper, upper.conj()])
    return poles, speedup * poles


def _pole_mismatch(got: np.ndarray, want: np.ndarray) -> float:
    """Largest relative distance from each wanted pole to the nearest unmatched one got."""
    remaining = list(np.asarray(got, dtype=complex))
    worst = 0.0
    for w in np.asarray(want, dtype=complex):
        i = int(np.argmin([abs(g - w) for g in remaining]))
        worst = max(worst, abs(remaining.pop(i) - w) / max(abs(w), 1e-12))
    return worst


def _range_basis(M: np.ndarray, label: str) -> np.ndarray:
    """Orthonormal basis of the column space of ``M`` (rank by the SVD)."""
    U, sv, _ = np.linalg.svd(M, full_matrices=False)
    rank = int(np.sum(sv > sv[0] * 1e-10))
    if rank == 0:
        raise DesignError(f"{label} is zero")
    return U[:, :rank]


def mimo_design(model, poles: Sequence[complex] | None = None,
                observer_poles: Sequence[complex] | None = None, damping_ratio: float = 0.7,
                observer_speedup: float = 1.0) -> MimoDesign:
    """State feedback by ``control.place`` and a full-order accelerometer observer.

    ``model``: a :class:`TableModel` (its effects in the design model, a voltage delay
    left out: the observer cannot hold it) or a python-control plant named as the
    plant FMU (:mod:`avis.controllers.systems`). ``poles`` (one per plant state, rad/s)
    default to the open-loop modes with damping raised to ``damping_ratio`` and
    natural frequency kept; ``observer_poles`` to the same ``observer_speedup`` times
    faster (default 1: the observer, which cannot see the base, reconstructs motion
    relative to the base, so a fast observer turns the feedback into a relative damper
    that re-transmits base motion above 50 Hz; see docs/controllers.md). L is placed on
    the dual (A^T, C^T).
    """
    plant = loop_plant(model)
    A, Bv = plant.A, plant.B_voltage
    default_p, default_o = default_mimo_poles(plant, damping_ratio, observer_speedup)
    p = np.asarray(default_p if poles is None else poles, dtype=complex)
    o = np.asarray(default_o if observer_poles is None else observer_poles, dtype=complex)
    n = A.shape[0]
    for label, arr in (("poles", p), ("observer_poles", o)):
        if arr.shape != (n,):
            raise DesignError(f"{label} must have {n} entries, got shape {arr.shape}")
        if np.any(arr.real >= 0):
            raise DesignError(f"{label} must all be in the open left half-plane")
    C, Dv = plant.C_acc, plant.D_acc[:, :plant.n_actuators]
    # Eight actuators and eight accelerometers act on and see six coordinates, so
    # B_voltage and C have rank 6 and place (which needs full rank) works on the
    # range: B = U S V^T, K = V_1 K_1 with K_1 placed on (A, B V_1); likewise
    # L = U_1 L_1 with L_1 placed on the dual (A^T, (U_1^T C)^T).
    Vb = _range_basis(Bv.T, "B_voltage")
    Uc = _range_basis(C, "accelerometer C")
    with warnings.catch_warnings():
        # place's YT iteration warns when it cannot improve the conditioning of the
        # eigenvectors further; the poles are still placed (checked below).
        warnings.filterwarnings("ignore", "Convergence was not reached", UserWarning)
        K = Vb @ np.asarray(ct.place(A, Bv @ Vb, p))
        L = np.asarray(ct.place(A.T, (Uc.T @ C).T, o)).T @ Uc.T
    for label, got, want in (("state feedback", np.linalg.eigvals(A - Bv @ K), p),
                             ("observer", np.linalg.eigvals(A - L @ C), o)):
        err = _pole_mismatch(got, want)
        if err > 1e-6:
            raise DesignError(f"{label} poles placed with relative error {err:.2g}")
    return MimoDesign(tuple(plant.actuators), tuple(plant.accelerometers), A.copy(), Bv.copy(),
                      C.copy(), Dv.copy(), K, L, np.sort_complex(p), np.sort_complex(o))


# ----------------------------------------------------------------------------- closed loops
def _loop(model, design, *, delay: str = "keep") -> tuple[LoopPlant, ControllerLaw]:
    """The plant and the controller of a loop as matrices in one order. ``delay``:
    ``"keep"`` (the plant's voltage delay stays in ``plant.delay``) or ``"pade"`` (replaced
    by a Pade approximation of order :data:`PADE_ORDER`, for continuous state spaces)."""
    plant = loop_plant(model)
    if delay == "pade":
        plant = plant.with_pade(PADE_ORDER)
    return plant, controller_law(design, plant)


def closed_loop_outputs(model) -> tuple[list[str], np.ndarray]:
    """Names and C rows (over the plant state) of the recorded displacements:
    ``M1_x, M1_y, M1_z, .., M3_z`` (m): every measurement point of the plant."""
    plant = loop_plant(model)
    return list(plant.displacements), plant.C_disp.copy()


def _closed_loop_matrices(plant: LoopPlant, law: ControllerLaw):
    """Continuous closed loop of a delay-free plant: state [x, xc], input b = [wd, wd'];
    returns (Acl, Bcl, the maps (V_state, V_base) and (A_state, A_base) giving v and a
    from [x, xc] and b, nc)."""
    if plant.delay:
        raise DesignError("internal: a continuous closed loop needs a delay-free plant "
                          "(LoopPlant.with_pade)")
    Ac, Bc, Cc, Dc = law.matrices()
    Ca, Da = plant.C_acc, plant.D_acc
    na = plant.n_actuators
    Dav, Dab = Da[:, :na], Da[:, na:]
    Bv, Bb = plant.B_voltage, np.hstack([plant.B_base, plant.B_base_rate])
    nx, nc = plant.n_states, Ac.shape[0]
    # v = Cc xc + Dc (Ca x + Dav v + Dab b): solve the algebraic loop a controller
    # with feedthrough would close through the accelerometers' voltage feedthrough.
    Q = np.eye(na) - Dc @ Dav
    if np.linalg.cond(Q) > 1e12:
        raise DesignError(f"design {law.name!r}: algebraic loop I - Dc D is singular")
    Qi = np.linalg.inv(Q)
    V_state = Qi @ np.hstack([Dc @ Ca, Cc])          # v = V_state [x; xc] + V_base b
    V_base = Qi @ Dc @ Dab
    A_state = np.hstack([Ca, np.zeros((Ca.shape[0], nc))]) + Dav @ V_state   # a = ...
    A_base = Dab + Dav @ V_base
    Acl = np.block([[plant.A, np.zeros((nx, nc))], [np.zeros((nc, nx)), Ac]])
    Acl = Acl + np.vstack([Bv @ V_state, Bc @ A_state])
    Bcl = np.vstack([Bb + Bv @ V_base, Bc @ A_base])
    return Acl, Bcl, (V_state, V_base), (A_state, A_base), nc


def closed_loop_continuous(model, design) -> ct.StateSpace:
    """Continuous closed loop from the base motion to the responses.

    ``model``: a :class:`TableModel` or a python-control plant named as the plant FMU;
    ``design``: a design of this module or a python-control controller
    (:mod:`avis.controllers.systems`). A voltage delay (``time_delay``) enters as a
    Pade approximation of order :data:`PADE_ORDER`.

    Inputs (12): ``base_x .. base_phi_z`` (m, rad) and their rates
    ``base_x_dot ..`` (m/s, rad/s), independent (set the rates to s times the
    positions for a physical base motion, as ``closed_loop_transmissibility``
    does). Outputs: displacements ``M1_x .. M3_z`` (m), accelerometers
    ``acc1 .. acc8`` (m/s2), voltages ``v_A1 .. v_A8`` (V). States: the plant's
    then the controller's.
    """
    plant, law = _loop(model, design, delay="pade")
    Acl, Bcl, (Vs, Vb), (As, Ab), nc = _closed_loop_matrices(plant, law)
    na = plant.n_actuators
    Cd, Dd = plant.C_disp, plant.D_disp
    Cm = np.hstack([Cd, np.zeros((Cd.shape[0], nc))]) + Dd[:, :na] @ Vs
    Dm = Dd[:, na:] + Dd[:, :na] @ Vb
    C = np.vstack([Cm, As, Vs])
    D = np.vstack([Dm, Ab, Vb])
    return ct.ss(Acl, Bcl, C, D, inputs=base_input_names(),
                 outputs=list(plant.displacements) + list(plant.accelerometers) + list(plant.voltages),
                 states=list(plant.state_names) + [f"xc{i + 1}" for i in range(nc)],
                 name=f"closed_loop_{law.name}")


def _plant_responses(plant: LoopPlant, s: np.ndarray):
    """Per frequency (complex ``s``, 1/s): the accelerometer and displacement responses
    to the voltages (delay included exactly, e^{-s tau}) and to the base, (n_f, rows, cols)."""
    n, na = plant.n_states, plant.n_actuators
    Z = s[:, None, None] * np.eye(n)[None] - plant.A[None]
    X = np.linalg.solve(Z, np.broadcast_to(plant.B, (len(s),) + plant.B.shape))
    delay = np.exp(-s * plant.delay)[:, None, None]
    out = []
    for C, D in ((plant.C_acc, plant.D_acc), (plant.C_disp, plant.D_disp)):
        G = C[None] @ X + D[None]
        out.append((G[:, :, :na] * delay, G[:, :, na:]))
    return out


def _controller_response(law: ControllerLaw, s: np.ndarray) -> np.ndarray:
    """K(s) = Cc (sI - Ac)^-1 Bc + Dc per frequency, (n_f, outputs, inputs)."""
    Ac, Bc, Cc, Dc = law.matrices()
    if Ac.shape[0] == 0:
        return np.broadcast_to(Dc.astype(complex), (len(s),) + Dc.shape).copy()
    Z = s[:, None, None] * np.eye(Ac.shape[0])[None] - Ac[None]
    return Cc[None] @ np.linalg.solve(Z, np.broadcast_to(Bc, (len(s),) + Bc.shape)) + Dc[None]


def closed_loop_transmissibility(model, design, freqs_hz: Sequence[float],
                                 point: str = "M1", axis: str = "z") -> np.ndarray:
    """Complex transmissibility: displacement of ``point`` along ``axis`` per unit
    base displacement along ``axis`` (wd' = s wd), continuous time, computed in the
    frequency domain (a voltage delay exactly, e^{-s tau}). ``model`` and ``design``
    as for :func:`closed_loop_continuous`."""
    plant, law = _loop(model, design)
    c, d = plant.displacement_row(point, axis)
    s = 2j * np.pi * np.asarray(freqs_hz, dtype=float)
    (Gav, Gab), _ = _plant_responses(plant, s)
    K = _controller_response(law, s)
    na, i = plant.n_actuators, COORDINATES.index(axis)
    g = np.zeros((len(s), 12), dtype=complex)
    g[:, i], g[:, 6 + i] = 1.0, s
    a_base = np.einsum("fij,fj->fi", Gab, g)
    # v = K (Gav v + a_base)  =>  v = (I - K Gav)^-1 K a_base
    eye = np.eye(na)[None]
    v = np.linalg.solve(eye - K @ Gav, np.einsum("fij,fj->fi", K, a_base)[..., None])[..., 0]
    n = plant.n_states
    Z = s[:, None, None] * np.eye(n)[None] - plant.A[None]
    delay = np.exp(-s * plant.delay)[:, None]
    forcing = np.einsum("ij,fj->fi", plant.B_voltage, v * delay) \
        + np.einsum("ij,fj->fi", np.hstack([plant.B_base, plant.B_base_rate]), g)
    x = np.linalg.solve(Z, forcing[..., None])[..., 0]
    return x @ c + (v * delay) @ d[:na] + g @ d[na:]


# ----------------------------------------------------------------------------- margins
@dataclass(frozen=True)
class LoopMargins:
    """Margins of the loop broken at one actuator input (negative-feedback convention).

    ``others``: ``"open"`` (the other loops open: for a SISO design the loop gain
    C_r P_rr) or ``"closed"``. Gain margin as a factor and in dB (inf if the
    Nyquist plot never crosses the negative real axis), phase margin in degrees,
    crossovers in Hz, ``stability_margin`` the least distance of L(jw) to -1.
    """

    actuator: str
    others: Literal["open", "closed"]
    gain_margin: float
    phase_margin_deg: float
    stability_margin: float
    gain_crossover_hz: float
    phase_crossover_hz: float

    @property
    def gain_margin_db(self) -> float:
        return float(20 * np.log10(self.gain_margin)) if np.isfinite(self.gain_margin) else np.inf


_MARGIN_OMEGA = np.logspace(-3, 5, 2001)  # rad/s: well past every pole of plant and laws


def _voltage_loop_gain(plant: LoopPlant, law: ControllerLaw, omega: np.ndarray) -> np.ndarray:
    """K(jw) Gav(jw) per frequency (n_f, na, na): the controller after the plant's
    accelerometer response to the voltages (delay included exactly)."""
    s = 1j * np.asarray(omega, dtype=float)
    n = plant.n_states
    Z = s[:, None, None] * np.eye(n)[None] - plant.A[None]
    Bv = plant.B_voltage
    X = np.linalg.solve(Z, np.broadcast_to(Bv, (len(s),) + Bv.shape))
    na = plant.n_actuators
    Gav = (plant.C_acc[None] @ X + plant.D_acc[None, :, :na]) * np.exp(-s * plant.delay)[:, None, None]
    return _controller_response(law, s) @ Gav


def _loop_response(KG: np.ndarray, r: int, others: str) -> np.ndarray:
    """L(jw) = -(controller output r)/(plant input r) with the loop broken at input r:
    plant input v = S vc + e u, vc = K a, a = Gav v; ``KG`` from :func:`_voltage_loop_gain`."""
    na = KG.shape[1]
    if others == "open":
        return -KG[:, r, r]
    e = np.eye(na)[:, r]
    S = np.eye(na) - np.outer(e, e)
    vc = np.linalg.solve(np.eye(na)[None] - KG @ S[None], KG[:, :, r][..., None])[..., 0]
    return -vc[:, r]


def grid_margins(L: np.ndarray, omega: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """Margins of a loop from its frequency response ``L`` on the grid ``omega`` (rad/s,
    increasing), with the reduction rules of python-control's ``stability_margins``:
    ``(gm, pm_deg, sm, w_pc, w_gc, w_sm)`` with gm the gain margin closest to 1 (factor;
    inf without a phase crossover), pm the phase margin of smallest magnitude (deg; inf
    without a gain crossover), sm the least |1 + L|. Crossings are interpolated between
    grid points (phase crossover: Im L = 0 with Re L < 0, linear in L; gain crossover:
    |L| = 1, linear in log |L| against log w), so a fine grid near them makes them exact;
    vectorised, unlike the spline root-finding of python-control (seconds per loop for a
    delayed loop whose phase wraps hundreds of times)."""
    L = np.asarray(L, dtype=complex)
    w = np.asarray(omega, dtype=float)
    a, b = L[:-1], L[1:]
    # phase crossovers: the Nyquist curve crosses the negative real axis
    cross = (np.sign(a.imag) != np.sign(b.imag)) & (a.imag != b.imag)
    t = np.where(cross, a.imag / np.where(cross, a.imag - b.imag, 1.0), 0.0)
    Lc = a + t * (b - a)
    phase_cross = cross & (Lc.real < 0)
    if np.any(phase_cross):
        with np.errstate(divide="ignore"):
            gms = 1.0 / np.abs(Lc.real[phase_cross])
        k = int(np.argmin(np.abs(np.log(gms))))
        wpc_all = (w[:-1] + t * (w[1:] - w[:-1]))[phase_cross]
        gm, wpc = float(gms[k]), float(wpc_all[k])
    else:
        gm, wpc = float("inf"), float("nan")
    # gain crossovers: |L| passes 1
    with np.errstate(divide="ignore"):
        la, lb = np.log(np.abs(a)), np.log(np.abs(b))
    gain_cross = (np.sign(la) != np.sign(lb)) & np.isfinite(la) & np.isfinite(lb)
    if np.any(gain_cross):
        tg = la[gain_cross] / (la[gain_cross] - lb[gain_cross])
        lw = np.log(w[:-1][gain_cross]) + tg * (np.log(w[1:][gain_cross]) - np.log(w[:-1][gain_cross]))
        Lg = a[gain_cross] + tg * (b[gain_cross] - a[gain_cross])
        pms = np.remainder(np.degrees(np.angle(Lg)), 360.0) - 180.0
        k = int(np.argmin(np.abs(pms)))
        pm, wgc = float(pms[k]), float(np.exp(lw[k]))
    else:
        pm, wgc = float("inf"), float("nan")
    distance = np.abs(1.0 + L)
    k = int(np.argmin(distance))
    return gm, pm, float(distance[k]), wpc, wgc, float(w[k])


def loop_margins(model, design, others: Literal["open", "closed"] = "open"
                 ) -> list[LoopMargins]:
    """Gain and phase margins of each actuator loop (:func:`grid_margins`) on the loop's
    frequency response over 1e-3 .. 1e5 rad/s, refined on a fine grid around each
    crossing (a voltage delay exactly). ``model`` and ``design`` as for
    :func:`closed_loop_continuous`."""
    if others not in ("open", "closed"):
        raise ValueError(f"others must be 'open' or 'closed', got {others!r}")
    plant, law = _loop(model, design)
    coarse = _voltage_loop_gain(plant, law, _MARGIN_OMEGA)
    out = []
    for r, name in enumerate(plant.actuators):
        # A coarse grid finds the crossovers; a dense grid around each refines them.
        omega, L = _MARGIN_OMEGA, _loop_response(coarse, r, others)
        margins = grid_margins(L, omega)
        near = [w for w in (margins[3], margins[4], margins[5]) if np.isfinite(w) and w > 0]
        if near:
            dense = np.concatenate([np.linspace(0.98 * w, 1.02 * w, 801) for w in near])
            L_dense = _loop_response(_voltage_loop_gain(plant, law, dense), r, others)
            omega, index = np.unique(np.concatenate([omega, dense]), return_index=True)
            L = np.concatenate([L, L_dense])[index]
            margins = grid_margins(L, omega)
        gm, pm, sm, wpc, wgc, _ = margins
        out.append(LoopMargins(name, others, float(gm), float(pm), float(sm),
                               float(wgc) / (2 * np.pi), float(wpc) / (2 * np.pi)))
    return out


def _is_decentralised(law: ControllerLaw) -> bool:
    """True if the law drives each actuator from its own accelerometer only."""
    K = _controller_response(law, 1j * np.array([1.0, 30.0, 700.0]))
    if K.shape[1] != K.shape[2]:
        return False
    off = K * (1 - np.eye(K.shape[1]))[None]
    return bool(np.max(np.abs(off)) <= 1e-12 * max(np.max(np.abs(K)), 1e-300))


# ----------------------------------------------------------------------------- report
@dataclass(frozen=True)
class StabilityReport:
    """Closed-loop poles (continuous, rad/s; discrete at step ``h`` s if given) and margins.

    ``delay_s``: the plant's voltage delay; the continuous poles then come from a Pade
    approximation of order :data:`PADE_ORDER` (margins and the sampled loop are exact).
    """

    design: str
    continuous_poles: np.ndarray
    continuous_stable: bool
    h: float | None = None
    ordering: str | None = None
    discrete_poles: np.ndarray | None = None
    discrete_stable: bool | None = None
    margins_others_open: list[LoopMargins] = field(default_factory=list)
    margins_others_closed: list[LoopMargins] = field(default_factory=list)
    delay_s: float = 0.0
    plant: str = ""

    @property
    def stable(self) -> bool:
        return self.continuous_stable and (self.discrete_stable is not False)

    @property
    def spectral_radius(self) -> float | None:
        return None if self.discrete_poles is None else float(np.max(np.abs(self.discrete_poles)))

    @property
    def max_real_part(self) -> float:
        """Largest real part of the continuous closed-loop poles (1/s)."""
        return float(np.max(self.continuous_poles.real)) if self.continuous_poles.size else -np.inf

    def verdict(self) -> str:
        """One line: stable or not, continuous and sampled."""
        parts = [f"continuous max Re(s) = {self.max_real_part:.4g} 1/s "
                 f"({'stable' if self.continuous_stable else 'UNSTABLE'})"]
        if self.discrete_poles is not None:
            parts.append(f"sampled at h = {self.h:g} s ({self.ordering}) max |z| = "
                         f"{self.spectral_radius:.6f} "
                         f"({'stable' if self.discrete_stable else 'UNSTABLE'})")
        return (f"design {self.design}: {'STABLE' if self.stable else 'UNSTABLE'}; "
                + "; ".join(parts))

    def to_dict(self) -> dict:
        """Plain data (JSON-ready)."""
        def margins(ms):
            return [{"actuator": m.actuator, "gain_margin_db": _finite_or_none(m.gain_margin_db),
                     "phase_margin_deg": _finite_or_none(m.phase_margin_deg),
                     "gain_crossover_hz": _finite_or_none(m.gain_crossover_hz),
                     "stability_margin": _finite_or_none(m.stability_margin)} for m in ms]

        return {"design": self.design, "plant": self.plant, "stable": self.stable,
                "continuous_stable": self.continuous_stable,
                "continuous_max_real_part_per_s": self.max_real_part,
                "h_s": self.h, "ordering": self.ordering, "discrete_stable": self.discrete_stable,
                "spectral_radius": self.spectral_radius, "delay_s": self.delay_s,
                "margins_others_open": margins(self.margins_others_open),
                "margins_others_closed": margins(self.margins_others_closed)}

    def __str__(self) -> str:
        lines = [f"design {self.design}: {'STABLE' if self.stable else 'UNSTABLE'}"]
        p = self.continuous_poles
        upper = p[p.imag >= -1e-9]
        upper = upper[np.argsort(np.abs(upper))]
        note = (f"; the {self.delay_s:g} s voltage delay as a Pade approximation of order "
                f"{PADE_ORDER}" if self.delay_s else "")
        lines.append(f"  continuous closed-loop poles ({len(p)}; max Re = {self.max_real_part:.4g} "
                     f"1/s{note}):")
        for lam in upper:
            wn = abs(lam)
            zeta = -lam.real / wn if wn > 0 else 1.0
            lines.append(f"    {lam.real:11.4f} {'+' if lam.imag >= 0 else '-'} {abs(lam.imag):10.4f}j"
                         f"   f_n = {wn / (2 * np.pi):8.3f} Hz   zeta = {zeta:6.3f}")
        if self.discrete_poles is not None:
            lines.append(f"  discrete loop at h = {self.h:g} s ({self.ordering}): "
                         f"max |z| = {self.spectral_radius:.6f} "
                         f"({'stable' if self.discrete_stable else 'UNSTABLE'})")
        for label, margins in (("other loops open", self.margins_others_open),
                               ("other loops closed", self.margins_others_closed)):
            if not margins:
                continue
            lines.append(f"  loop margins at each actuator input, {label}:")
            lines.append("    loop   GM (dB)   PM (deg)  f_gc (Hz)  min|1+L|")
            for m in margins:
                gm = "inf" if not np.isfinite(m.gain_margin_db) else f"{m.gain_margin_db:.2f}"
                pm = "inf" if not np.isfinite(m.phase_margin_deg) else f"{m.phase_margin_deg:.1f}"
                fgc = "-" if not np.isfinite(m.gain_crossover_hz) else f"{m.gain_crossover_hz:.2f}"
                lines.append(f"    {m.actuator:<5} {gm:>8} {pm:>10} {fgc:>10} {m.stability_margin:9.3f}")
        return "\n".join(lines)


def _finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def stability_report(model, design, h: float | None = None,
                     ordering: str = "jacobi", margins: bool = True) -> StabilityReport:
    """Closed-loop poles and (unless ``margins`` is false) loop margins of a design;
    with ``h`` (s) also the poles of the sampled co-simulation loop (see
    ``avis.controllers.sampled_loop``). ``model`` and ``design`` as for
    :func:`closed_loop_continuous`: a :class:`TableModel` (its effects included) or a
    python-control plant, and an avis design or a python-control controller."""
    plant, law = _loop(model, design)
    pade_plant = plant.with_pade(PADE_ORDER)
    Acl, *_ = _closed_loop_matrices(pade_plant, controller_law(law, pade_plant))
    poles = np.linalg.eigvals(Acl)
    stable = bool(np.all(poles.real < 0))
    d_poles = d_stable = None
    if h is not None:
        F = closed_loop_discrete(plant, law, h, ordering=ordering).A
        d_poles = np.linalg.eigvals(F)
        d_stable = bool(np.max(np.abs(d_poles)) < 1.0) if d_poles.size else True
    has_states = law.Ac.shape[0] > 0
    decentralised = isinstance(design, SisoDesign) or (has_states and _is_decentralised(law))
    m_open = loop_margins(plant, law, "open") if margins and decentralised else []
    m_closed = loop_margins(plant, law, "closed") if margins and has_states else []
    return StabilityReport(law.name, poles, stable, h, ordering if h is not None else None,
                           d_poles, d_stable, m_open, m_closed, plant.delay, plant.name)


def loop_check(model, controller, h: float = 1e-3, ordering: str = "jacobi") -> StabilityReport:
    """The stability report ``avis build-controller`` prints before it builds: continuous
    and sampled (step ``h`` s, ``ordering``) closed-loop poles and the loop margins of
    ``controller`` with ``model`` (a :class:`TableModel`, its effects included).

    ``controller``: a design, a python-control system, or the path of an ``.npz`` /
    ``.mat`` file with A, B, C, D (what ``--kind lti --matrices`` reads; named signals
    are matched by name, unnamed ones taken in the contract's order)."""

    if isinstance(controller, (str, Path)):

        (A, B, C, D), inputs, outputs = load_matrices(controller)
        controller = ct.ss(A, B, C, D, inputs=inputs, outputs=outputs,
                           name=Path(controller).stem)
    return stability_report(model, controller, h=h, ordering=ordering)
