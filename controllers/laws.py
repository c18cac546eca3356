"""Controller laws from FMU parameter values, and their exact zero-order-hold step.

This module is embedded in every controller FMU (under a hashed module name), so it
imports nothing but numpy and scipy: no python-control, no other avis module. Each
law returns the continuous-time matrices of

    xc' = Ac xc + Bc a,    v = Cc xc + Dc a

(``a``: accelerometer inputs, m/s2; ``v``: actuator voltages, V).

* :func:`passive_matrices` -- no control, ``v = 0``.
* :func:`siso_matrices` -- per actuator r, ``v_r = -(kp_r + kd_r s) / (s + wc)^2 a_r``,
  realised per channel in controllable canonical form (states q, q'; the same
  realisation as ``avis.controllers.design.SisoDesign``).
* :func:`mimo_matrices` -- state feedback ``v = -K xhat`` with a full-order observer
  (gain L) on the design model (A, B, C, D):
  ``Ac = A - B K - L (C - D K)``, ``Bc = L``, ``Cc = -K``, ``Dc = 0``.
* :func:`lti_matrices` -- any (A, B, C, D), checked for shape and finiteness.

:class:`ZohStep` discretises a law exactly for a step h (s), with the input held
over the step, and caches the result per step size.

Descriptor forms (for the native controller FMUs, whose gains must stay settable):
:func:`descriptor_from_parameters` writes each law as

    xc' = A_xx xc + A_xa w + B_x a,   0 = A_ax xc + A_aa w + B_a a,   v = C_x xc + C_a w + D a

with algebraic variables w chosen so that every entry is an affine function of one
parameter: SISO as two cascaded leaky integrators and an algebraic rate
(``q1' = -wc q1 + a``, ``q2' = -wc q2 + q1``, ``0 = q1 - wc q2 - r``,
``v = -kp q2 - kd r``: ``r = s q2``), MIMO with the control as the algebraic variable
(``0 = -v - K xhat``, ``xhat' = (A - L C) xhat + (B - L D) v + L a``, ``y = v``). Eliminating
w gives the same law as the ``*_matrices`` functions (another realisation for SISO).

Example
-------
>>> import numpy as np
>>> Ac, Bc, Cc, Dc = siso_matrices([2.0], [0.5], 3.0)
>>> Ac
array([[ 0.,  1.],
       [-9., -6.]])
>>> F, G = ZohStep(Ac, Bc).matrices(1e-3)
>>> F.shape, G.shape
((2, 2), (2, 1))
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.linalg import expm

__all__ = ["LawError", "KINDS", "passive_matrices", "siso_matrices", "mimo_matrices",
           "lti_matrices", "siso_parameter_names", "mimo_parameter_names",
           "matrices_from_parameters", "descriptor_from_parameters", "DESCRIPTOR_BLOCKS",
           "ZohStep", "zoh_matrices"]

#: The controller kinds an avis controller FMU can carry.
KINDS = ("passive", "siso", "mimo", "lti")

Matrices = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


try:  # inside avis: the project's error base
    from avis.errors import LawError
except ImportError:  # embedded in a controller FMU, where avis is not installed
    class LawError(ValueError):
        """Parameter values or matrices that do not make a controller law."""


def _matrix(value, name: str, shape: tuple[int | None, int | None] | None = None) -> np.ndarray:
    """``value`` as a finite 2-D float array; ``shape`` entries None are free."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2:
        raise LawError(f"{name} must be a 2-D array, got shape {arr.shape}")
    if shape is not None:
        for axis, (got, want) in enumerate(zip(arr.shape, shape)):
            if want is not None and got != want:
                raise LawError(f"{name} must have shape "
                               f"({'n' if shape[0] is None else shape[0]}, "
                               f"{'n' if shape[1] is None else shape[1]}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        i, j = np.argwhere(~np.isfinite(arr))[0]
        raise LawError(f"{name}[{i + 1},{j + 1}] = {float(arr[i, j])!r} is not a finite number")
    return arr


def passive_matrices(n_inputs: int, n_outputs: int) -> Matrices:
    """No state and ``Dc = 0``: every output is zero."""
    return (np.zeros((0, 0)), np.zeros((0, n_inputs)), np.zeros((n_outputs, 0)),
            np.zeros((n_outputs, n_inputs)))


def siso_matrices(kp: Sequence[float], kd: Sequence[float], wc: float) -> Matrices:
    """Decentralized law ``v_r = -(kp_r + kd_r s)/(s + wc)^2 a_r``; kp (V/m), kd
    (V s/m), wc (rad/s, > 0). Channel r has states (q, q') at rows 2r, 2r+1."""
    kp = np.asarray(kp, dtype=float).ravel()
    kd = np.asarray(kd, dtype=float).ravel()
    if kp.shape != kd.shape:
        raise LawError(f"kp and kd must have the same length, got {kp.size} and {kd.size}")
    wc = float(wc)
    if not (math.isfinite(wc) and wc > 0):
        raise LawError(f"wc = {wc!r} rad/s must be positive and finite")
    n = kp.size
    Ac, Bc = np.zeros((2 * n, 2 * n)), np.zeros((2 * n, n))
    Cc, Dc = np.zeros((n, 2 * n)), np.zeros((n, n))
    for r in range(n):
        i = 2 * r
        Ac[i, i + 1] = 1.0
        Ac[i + 1, i], Ac[i + 1, i + 1] = -wc ** 2, -2.0 * wc
        Bc[i + 1, r] = 1.0
        Cc[r, i], Cc[r, i + 1] = -kp[r], -kd[r]
    return Ac, Bc, Cc, Dc


def mimo_matrices(A, B, C, D, K, L) -> Matrices:
    """Observer-based state feedback on the design model; shapes A (n, n), B (n, m),
    C (p, n), D (p, m), K (m, n), L (n, p)."""
    A = _matrix(A, "A")
    n = A.shape[0]
    A = _matrix(A, "A", (n, n))
    B = _matrix(B, "B", (n, None))
    m = B.shape[1]
    C = _matrix(C, "C", (None, n))
    p = C.shape[0]
    D = _matrix(D, "D", (p, m))
    K = _matrix(K, "K", (m, n))
    L = _matrix(L, "L", (n, p))
    return A - B @ K - L @ (C - D @ K), L.copy(), -K, np.zeros((m, p))


def lti_matrices(A, B, C, D, n_inputs: int | None = None,
                 n_outputs: int | None = None) -> Matrices:
    """A generic LTI law, checked: A (n, n), B (n, n_inputs), C (n_outputs, n),
    D (n_outputs, n_inputs); n = 0 (a static gain D) is allowed."""
    D = _matrix(D, "D", (n_outputs, n_inputs))
    p, m = D.shape
    A, B, C = (np.asarray(x, dtype=float) for x in (A, B, C))
    if A.size == 0:  # a static gain; .mat files store empty matrices as 0 x 0
        if B.size or C.size:
            raise LawError(f"A is empty (no states) but B has shape {B.shape} and C "
                           f"{C.shape}; without states both must be empty")
        return np.zeros((0, 0)), np.zeros((0, m)), np.zeros((p, 0)), D
    A = _matrix(A, "A")
    n = A.shape[0]
    A = _matrix(A, "A", (n, n))
    B = _matrix(B, "B", (n, m))
    C = _matrix(C, "C", (p, n))
    return A, B, C, D


# ----------------------------------------------------------------------------- parameters
def siso_parameter_names(actuators: Sequence[str]) -> list[tuple[str, str, str]]:
    """(name, unit, description) of the SISO parameters: kp_<actuator> (V/m),
    kd_<actuator> (V s/m) in actuator order, then wc (rad/s)."""
    out = [(f"kp_{a}", "V/m", f"proportional (sky-hook spring) gain of actuator {a}")
           for a in actuators]
    out += [(f"kd_{a}", "V s/m", f"derivative (sky-hook damper) gain of actuator {a}")
            for a in actuators]
    out.append(("wc", "rad/s", "leak frequency of the double integrators"))
    return out


def _rate_unit(unit: str) -> str:
    return f"{unit}/s"


def mimo_parameter_names(state_units: Sequence[str], n_outputs: int,
                         n_inputs: int) -> list[tuple[str, str, str]]:
    """(name, unit, description) of K[i,j] (row-major, 1-based; V per unit of state j)
    then L[i,j] (state-i rate per m/s2 of accelerometer j).

    A state unit is ``m``, ``rad``, ``m/s`` or ``rad/s``; K[i,j] has unit V/m, V/rad,
    V s/m or V s/rad, L[i,j] the state unit times s/m (``s``, ``rad s/m``, ``1``,
    ``rad/m``).
    """
    def per(unit: str) -> str:
        return {"m": "V/m", "rad": "V/rad", "m/s": "V s/m", "rad/s": "V s/rad"}[unit]

    def gain(unit: str) -> str:
        return {"m": "s", "rad": "rad s/m", "m/s": "1", "rad/s": "rad/m"}[unit]

    n = len(state_units)
    out = [(f"K[{i + 1},{j + 1}]", per(state_units[j]),
            f"state feedback gain from state {j + 1} to output {i + 1}")
           for i in range(n_outputs) for j in range(n)]
    out += [(f"L[{i + 1},{j + 1}]", gain(state_units[i]),
             f"observer gain from innovation {j + 1} to state {i + 1}")
            for i in range(n) for j in range(n_inputs)]
    return out


def matrices_from_parameters(kind: str, values: Mapping[str, float],
                             data: Mapping[str, np.ndarray], n_inputs: int,
                             n_outputs: int) -> Matrices:
    """The law of ``kind`` from parameter values (by name) and fixed data.

    ``data`` holds what is not a parameter: ``actuators`` (siso), the design model
    ``A, B, C, D`` (mimo) or the matrices ``A, B, C, D`` (lti). Non-finite parameter
    values raise :class:`LawError` naming every one.
    """
    bad = [f"{name} = {value!r}" for name, value in values.items()
           if not math.isfinite(value)]
    if bad:
        raise LawError("parameters are not finite numbers: " + ", ".join(bad))
    if kind == "passive":
        return passive_matrices(n_inputs, n_outputs)
    if kind == "siso":
        acts = [str(a) for a in data["actuators"]]
        return siso_matrices([values[f"kp_{a}"] for a in acts],
                             [values[f"kd_{a}"] for a in acts], values["wc"])
    if kind == "mimo":
        n = np.asarray(data["A"]).shape[0]
        K = np.array([[values[f"K[{i + 1},{j + 1}]"] for j in range(n)]
                      for i in range(n_outputs)])
        L = np.array([[values[f"L[{i + 1},{j + 1}]"] for j in range(n_inputs)]
                      for i in range(n)])
        return mimo_matrices(data["A"], data["B"], data["C"], data["D"], K, L)
    if kind == "lti":
        return lti_matrices(data["A"], data["B"], data["C"], data["D"], n_inputs, n_outputs)
    raise LawError(f"unknown controller kind {kind!r}; known: {', '.join(KINDS)}")


# ----------------------------------------------------------------------------- descriptor forms
#: the blocks :func:`descriptor_from_parameters` returns
DESCRIPTOR_BLOCKS = ("A_xx", "A_xa", "A_ax", "A_aa", "B_x", "B_a", "C_x", "C_a", "D")


def _blocks(n: int, m: int, p: int, q: int) -> dict[str, np.ndarray]:
    shapes = {"A_xx": (n, n), "A_xa": (n, m), "A_ax": (m, n), "A_aa": (m, m), "B_x": (n, p),
              "B_a": (m, p), "C_x": (q, n), "C_a": (q, m), "D": (q, p)}
    return {k: np.zeros(v) for k, v in shapes.items()}


def descriptor_from_parameters(kind: str, values: Mapping[str, float],
                               data: Mapping[str, np.ndarray], n_inputs: int,
                               n_outputs: int) -> dict[str, np.ndarray]:
    """The law of ``kind`` in the descriptor form of the module docstring, as the blocks
    of :data:`DESCRIPTOR_BLOCKS` (arguments as :func:`matrices_from_parameters`; the
    same checks and errors)."""
    Ac, Bc, Cc, Dc = matrices_from_parameters(kind, values, data, n_inputs, n_outputs)
    if kind == "siso":
        acts = [str(a) for a in data["actuators"]]
        kp = [values[f"kp_{a}"] for a in acts]
        kd = [values[f"kd_{a}"] for a in acts]
        wc = float(values["wc"])
        r = len(acts)
        out = _blocks(2 * r, r, n_inputs, n_outputs)
        for c in range(r):  # channel c: states q1 = 2c, q2 = 2c + 1, rate c
            q1, q2 = 2 * c, 2 * c + 1
            out["A_xx"][q1, q1] = -wc
            out["A_xx"][q2, q2] = -wc
            out["A_xx"][q2, q1] = 1.0
            out["B_x"][q1, c] = 1.0
            out["A_ax"][c, q1] = 1.0
            out["A_ax"][c, q2] = -wc
            out["A_aa"][c, c] = -1.0
            out["C_x"][c, q2] = -kp[c]
            out["C_a"][c, c] = -kd[c]
        return out
    if kind == "mimo":
        A, B, C, D = (np.asarray(data[k], dtype=float) for k in "ABCD")
        n, m = A.shape[0], B.shape[1]
        K, L = -Cc, Bc  # as checked by mimo_matrices
        out = _blocks(n, m, n_inputs, n_outputs)
        out["A_xx"] = A - L @ C
        out["A_xa"] = B - L @ D
        out["B_x"] = L.copy()
        out["A_ax"] = -K
        out["A_aa"] = -np.eye(m)
        out["C_a"] = np.eye(m)
        return out
    out = _blocks(Ac.shape[0], 0, n_inputs, n_outputs)  # passive, lti: no algebraic part
    out.update(A_xx=Ac, B_x=Bc, C_x=Cc, D=Dc)
    return out


# ----------------------------------------------------------------------------- discretisation
def zoh_matrices(Ac: np.ndarray, Bc: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold step of ``xc' = Ac xc + Bc u`` over h (s):
    ``F = e^{Ac h}``, ``G = int_0^h e^{Ac s} ds Bc``, from one matrix exponential of
    the augmented matrix ``[[Ac, Bc], [0, 0]] h``."""
    n, m = Bc.shape
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, m))
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = Ac, Bc
    E = expm(aug * h)
    return E[:n, :n], E[:n, n:]


class ZohStep:
    """The step ``[xc+; v+] = S [xc; u]`` of a law for each step size, cached.

    ``S = [[F, G], [Cc F, Cc G + Dc]]``: the new state, and the output at the end of
    the step from the new state and the input held over it. ``Cc, Dc`` may be omitted
    to get only (F, G) from :meth:`matrices`.
    """

    def __init__(self, Ac: np.ndarray, Bc: np.ndarray, Cc: np.ndarray | None = None,
                 Dc: np.ndarray | None = None, max_cached: int = 64):
        self.Ac, self.Bc = np.asarray(Ac, dtype=float), np.asarray(Bc, dtype=float)
        self.Cc = None if Cc is None else np.asarray(Cc, dtype=float)
        self.Dc = None if Dc is None else np.asarray(Dc, dtype=float)
        self._max = max_cached
        self._fg: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._s: dict[float, np.ndarray] = {}

    def matrices(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(F, G) for step h (s)."""
        h = float(h)
        fg = self._fg.get(h)
        if fg is None:
            if not (math.isfinite(h) and h > 0):
                raise LawError(f"step size h = {h!r} s must be positive and finite")
            fg = zoh_matrices(self.Ac, self.Bc, h)
            if len(self._fg) >= self._max:
                self._fg.pop(next(iter(self._fg)))
            self._fg[h] = fg
        return fg

    def step_matrix(self, h: float) -> np.ndarray:
        """S for step h (s), (n + p) x (n + m)."""
        S = self._s.get(h)
        if S is None:
            if self.Cc is None or self.Dc is None:
                raise LawError("step_matrix needs Cc and Dc")
            F, G = self.matrices(h)
            S = np.block([[F, G], [self.Cc @ F, self.Cc @ G + self.Dc]])
            if len(self._s) >= self._max:
                self._s.pop(next(iter(self._s)))
            self._s[float(h)] = S
        return S
