"""PlantStepper: the plant's communication step, the contract of docs/interfaces.md.

Every FMU backend is an adapter over this class (the pythonfmu slave calls it; the native
C FMU is generated to do exactly what it does, and a test holds the two to 1e-12).

Step semantics
--------------
* ``step(t_k, h, u)`` advances the exact discretisation of the linear model over
  ``[t_k, t_k + h]`` with the inputs ``u`` held as the :class:`~.descriptor.Realisation`
  says: every input constant, except the ramps (a base position moves as
  ``u_p + (t - t_k) u_r`` with its rate held). The step matrices come from one matrix
  exponential of the augmented system and are cached per step size, so a variable
  step is exact.
* It returns the outputs at ``t_k + h``, computed from the new state and the inputs as
  held over the step (a ramped position at its end ``u_p + h u_r``). Outputs do not
  change when inputs are set between steps: there is no direct feedthrough at a
  communication point.
* :meth:`initial_outputs` are the outputs at the zero initial state with the start
  inputs.
* Delayed inputs (``time_delay``): a delay line. The inputs are held over each step, so
  the delayed input is a staircase shifted by tau; the step is split at the shifted
  switching instants and the exact step advanced over each piece (exact for any tau and
  any step sizes). The line starts empty (0 before t0 + tau). A step repeated from the
  same time (an importer retrying) replaces the line's last entry.
* Friction contacts: the smoothed Coulomb forces are held over sub-steps of the exact
  step, each at most :meth:`~.descriptor.Realisation.friction_substep` long.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from .descriptor import Realisation
from .discretization import held_input_step

__all__ = ["PlantStepper", "StepperState", "StepMatrices"]


@dataclass(frozen=True)
class StepMatrices:
    """One step of length h: ``x+ = Phi x + G u + G_f f``; ``end`` maps the held inputs
    to their values at the end of the step (ramped positions advanced by h)."""

    h: float
    Phi: np.ndarray
    G: np.ndarray
    G_friction: np.ndarray
    end: np.ndarray


@dataclass(frozen=True)
class StepperState:
    """Everything a stepper remembers: the state vector, the time of the last step's end
    and the delay line ``((start time, delayed input values), ...)``."""

    x: np.ndarray
    time: float
    history: tuple[tuple[float, np.ndarray], ...]


class PlantStepper:
    """Steps a :class:`~.descriptor.Realisation` (see the module docstring).

    >>> from avis.physics import TableModel, Response, reference_table
    >>> model = TableModel(reference_table())
    >>> stepper = PlantStepper(model.realisation([Response("M1", "z")]))
    >>> u = np.zeros(stepper.n_inputs); u[0] = 1.0          # 1 V on A1
    >>> y = [stepper.step(k * 1e-3, 1e-3, u)[0] for k in range(2000)]
    >>> bool(abs(y[-1] - model.frequency_response([0.0], {"A1": 1}, Response("M1", "z"))[0].real) < 1e-6)
    True
    """

    def __init__(self, realisation: Realisation, max_cached: int = 64,
                 substep: float | None = None):
        """``substep``: the longest friction sub-step (s); default (None), and never more
        than, the stability bound :meth:`~.descriptor.Realisation.friction_substep`. The held contact force
        makes the friction integration first order in it: shorter sub-steps, closer to
        the smoothed law (and slower). Ignored without friction contacts."""
        self.model = r = realisation
        self.n_states, self.n_inputs, self.n_outputs = r.n_states, r.n_inputs, r.n_outputs
        self._max_cached = max_cached
        self._steps: dict[float, StepMatrices] = {}
        self._fused: dict[float, np.ndarray] = {}
        rate = np.zeros((self.n_inputs, self.n_inputs))
        for pos, rt in r.ramps:
            rate[pos, rt] = 1.0
        self._rate_map = rate  # d(held inputs)/dt: a ramped position's rate
        self._delayed = np.array(r.delayed_inputs, dtype=int)
        self._delay = float(r.delay) if len(self._delayed) else 0.0
        bound = r.friction_substep()
        if substep is not None and not (math.isfinite(substep) and substep > 0):
            raise ValueError(f"substep = {substep!r} s must be a positive number")
        self._substep = bound if substep is None else min(float(substep), bound)
        self._has_friction = bool(r.contact_dims)
        self.reset()

    # -- state -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Zero state, empty delay line."""
        self._x = np.zeros(self.n_states)
        self._history: list[tuple[float, np.ndarray]] = []
        self._time = 0.0

    @property
    def x(self) -> np.ndarray:
        """The state vector (a copy)."""
        return self._x.copy()

    def snapshot(self) -> StepperState:
        """Everything needed to continue from here later (FMU state get/set)."""
        return StepperState(self._x.copy(), self._time,
                            tuple((t, v.copy()) for t, v in self._history))

    def restore(self, state: StepperState) -> None:
        if state.x.shape != (self.n_states,):
            raise ValueError(f"state has {state.x.shape} entries, this model {self.n_states}")
        self._x = np.array(state.x, dtype=float)
        self._time = float(state.time)
        self._history = [(float(t), np.array(v, dtype=float)) for t, v in state.history]

    # -- step matrices ---------------------------------------------------------------------
    def step_matrices(self, h: float) -> StepMatrices:
        """Exact step matrices for length h (s), cached."""
        key = float(h)
        hit = self._steps.get(key)
        if hit is None:
            r = self.model
            p, k = self.n_inputs, r.B_friction.shape[1]
            rate = np.zeros((p + k, p + k))
            rate[:p, :p] = self._rate_map  # friction forces are held like the voltages
            Phi, G = held_input_step(r.A, np.hstack([r.B, r.B_friction]), rate, key)
            hit = StepMatrices(key, Phi, G[:, :p], G[:, p:], np.eye(p) + key * self._rate_map)
            if len(self._steps) >= self._max_cached:
                self._steps.pop(next(iter(self._steps)))
            self._steps[key] = hit
        return hit

    def _fused_matrix(self, h: float) -> np.ndarray:
        """``[x+; y+] = S [x; u]``: the step and the outputs in one matrix (no delay, no
        friction)."""
        S = self._fused.get(h)
        if S is None:
            m = self.step_matrices(h)
            C, D = self.model.C, self.model.D
            S = np.block([[m.Phi, m.G], [C @ m.Phi, C @ m.G + D @ m.end]])
            if len(self._fused) >= self._max_cached:
                self._fused.pop(next(iter(self._fused)))
            self._fused[h] = S
        return S

    # -- outputs ---------------------------------------------------------------------------
    def outputs(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """y = C x + D u + D_f f(x, u) for inputs u as they act (delayed values in place)."""
        r = self.model
        y = r.C @ x + r.D @ u
        if self._has_friction:
            y = y + r.D_friction @ r.friction_forces(x, u)
        return y

    def initial_outputs(self, u: np.ndarray) -> np.ndarray:
        """Outputs at the zero state with the start inputs (an empty delay line holds 0)."""
        u = np.array(u, dtype=float)
        if self._delay:
            u[self._delayed] = 0.0
        return self.outputs(np.zeros(self.n_states), u)

    # -- the step --------------------------------------------------------------------------
    def step(self, t: float, h: float, u: np.ndarray) -> np.ndarray:
        """Advance from t to t + h with inputs u held (see the module docstring); returns
        the outputs at t + h."""
        h = float(h)
        u = np.asarray(u, dtype=float)
        if not self._delay and not self._has_friction:
            S = self._fused_matrix(h)
            new = S @ np.concatenate((self._x, u))
            self._x = new[:self.n_states]
            self._time = float(t) + h
            return new[self.n_states:]
        return self._piecewise_step(float(t), h, u)

    def _delayed_pieces(self, t: float, h: float, u: np.ndarray) -> list[tuple[float, np.ndarray]]:
        """[(length, delayed input values)] over [t, t + h]: the held inputs form a
        staircase that starts at the step times; shifted by tau its switching instants
        fall inside the step."""
        now = u[self._delayed].copy()
        hist = self._history
        while hist and hist[-1][0] >= t:  # a repeated step from the same time
            hist.pop()
        hist.append((t, now))
        tau = self._delay
        while len(hist) > 1 and hist[1][0] <= t - tau:  # keep the entry in force at t - tau
            hist.pop(0)
        pieces: list[tuple[float, np.ndarray]] = []
        start = t
        for i, (t0, v) in enumerate(hist):
            seg_start = t0 + tau
            seg_end = hist[i + 1][0] + tau if i + 1 < len(hist) else math.inf
            if seg_end <= start:
                continue
            if seg_start > start:  # before the line's first entry: empty line, 0
                end = min(seg_start, t + h)
                pieces.append((end - start, np.zeros_like(now)))
                start = end
                if start >= t + h:
                    break
            end = min(seg_end, t + h)
            if end > start:
                pieces.append((end - start, v))
                start = end
            if start >= t + h:
                break
        # Switching instants that should coincide with the step's ends (tau a multiple of
        # the step) miss them by rounding; a sliver that short joins its neighbour so the
        # pieces still add up to h.
        merged: list[tuple[float, np.ndarray]] = []
        carry = 0.0
        for length, v in pieces:
            if length <= 1e-9 * h:
                if merged:
                    merged[-1] = (merged[-1][0] + length, merged[-1][1])
                else:
                    carry += length
                continue
            merged.append((length + carry, v))
            carry = 0.0
        return merged

    def _piecewise_step(self, t: float, h: float, u: np.ndarray) -> np.ndarray:
        """Exact sub-steps: pieces of constant delayed inputs, each cut into sub-steps
        short enough for the friction law (forces held over each); ramps continue
        across the pieces."""
        r = self.model
        x = self._x.copy()
        held = u.copy()
        pieces = self._delayed_pieces(t, h, u) if self._delay else [(h, None)]
        elapsed = 0.0
        for length, v in pieces:
            if v is not None:
                held[self._delayed] = v
            n_sub = (max(1, math.ceil(length / self._substep - 1e-9))
                     if self._has_friction else 1)
            dt = round(length / n_sub, 15)  # stable cache keys for the step matrices
            m = self.step_matrices(dt)
            for _ in range(n_sub):
                now = held + elapsed * (self._rate_map @ held)
                x_new = m.Phi @ x + m.G @ now
                if self._has_friction:  # the force at the sub-step's start, held over it
                    x_new = x_new + m.G_friction @ r.friction_forces(x, now)
                x = x_new
                elapsed += dt
        self._x = x
        self._time = t + h
        end = held + h * (self._rate_map @ held)
        return self.outputs(x, end)
