"""The plant as a semi-explicit descriptor system, and its state-space realisation.

Every FMU backend steps the same linear model. The physics core writes it in the form

    E x' = A_xx x + A_xa a + B_x u + F_x f        (differential states x)
       0 = A_ax x + A_aa a + B_a u + F_a f        (algebraic variables a)
       y = C_x x + C_a a + D u + F_y f            (outputs)

with u the inputs, f the friction forces of the contacts (held over a sub-step, see
:mod:`.stepper`) and, per contact, the sliding velocity v = J_x x + J_u u. The algebraic
variables are the accelerations, the actuator forces and the sensor signals before
their filters: introducing them keeps every entry an affine function of each physical
parameter (a mass, a stiffness, a force constant, a length enters only one block), which
is what lets a native FMU rebuild its model from settable parameters exactly
(build_scripts/native). :meth:`Descriptor.to_state_space` is the one rule that turns it
into

    x' = A x + B u + B_f f,    y = C x + D u + D_f f,

eliminating a with ``A_aa`` (invertible) and dividing by ``E``; a native FMU applies the
same rule in C.

Input holds over a communication step (the contract of docs/interfaces.md): every input
is held constant, except the ``ramps``: a position input ``u_p`` moves as
``u_p(t_k) + (t - t_k) u_r(t_k)`` with its rate input ``u_r`` held. ``delayed_inputs``
reach the model ``delay`` seconds late.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Descriptor", "Realisation", "NUMERIC_FIELDS"]


def _shape_problems(obj, spec) -> list[str]:
    out = []
    for name, shape in spec.items():
        got = getattr(obj, name).shape
        if got != shape:
            out.append(f"{name} has shape {got}, expected {shape}")
    return out


@dataclass(frozen=True)
class Descriptor:
    """The descriptor form above (all arrays float; see the module docstring)."""

    E: np.ndarray          # (n, n)
    A_xx: np.ndarray       # (n, n)
    A_xa: np.ndarray       # (n, m)
    A_ax: np.ndarray       # (m, n)
    A_aa: np.ndarray       # (m, m)
    B_x: np.ndarray        # (n, p)
    B_a: np.ndarray        # (m, p)
    F_x: np.ndarray        # (n, k)
    F_a: np.ndarray        # (m, k)
    C_x: np.ndarray        # (q, n)
    C_a: np.ndarray        # (q, m)
    D: np.ndarray          # (q, p)
    F_y: np.ndarray        # (q, k)
    J_x: np.ndarray        # (k, n): contact sliding velocities
    J_u: np.ndarray        # (k, p)
    contact_force: np.ndarray   # (n_contacts,) N: Coulomb force F_c
    contact_scale: np.ndarray   # (n_contacts,) m/s: smoothing v_s of the Coulomb law
    delay: np.ndarray           # (1,) s: delay of the delayed inputs
    contact_dims: tuple[int, ...] = ()      # rows of J_x per contact (sum = k)
    delayed_inputs: tuple[int, ...] = ()
    ramps: tuple[tuple[int, int], ...] = ()  # (position input, rate input)
    state_names: tuple[str, ...] = ()
    algebraic_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    contact_names: tuple[str, ...] = field(default=())

    def __post_init__(self):
        n, m = self.A_xx.shape[0], self.A_aa.shape[0]
        p, q, k = self.B_x.shape[1], self.C_x.shape[0], self.F_x.shape[1]
        nc = len(self.contact_dims)
        problems = _shape_problems(self, {
            "E": (n, n), "A_xx": (n, n), "A_xa": (n, m), "A_ax": (m, n), "A_aa": (m, m),
            "B_x": (n, p), "B_a": (m, p), "F_x": (n, k), "F_a": (m, k), "C_x": (q, n),
            "C_a": (q, m), "D": (q, p), "F_y": (q, k), "J_x": (k, n), "J_u": (k, p),
            "contact_force": (nc,), "contact_scale": (nc,), "delay": (1,)})
        if sum(self.contact_dims) != k:
            problems.append(f"contact_dims {self.contact_dims} do not add up to {k} force rows")
        if problems:
            raise ValueError("inconsistent descriptor: " + "; ".join(problems))

    @property
    def sizes(self) -> dict[str, int]:
        """n (states), m (algebraic), p (inputs), q (outputs), k (friction force rows)."""
        return {"n": self.A_xx.shape[0], "m": self.A_aa.shape[0], "p": self.B_x.shape[1],
                "q": self.C_x.shape[0], "k": self.F_x.shape[1]}

    def numeric(self) -> dict[str, np.ndarray]:
        """Every numeric array by field name (what a parameter can change)."""
        return {name: getattr(self, name) for name in NUMERIC_FIELDS}

    def to_state_space(self) -> "Realisation":
        """Eliminate the algebraic variables and divide by E (one rule, see module doc)."""
        n, m, p, k = (self.sizes[s] for s in "nmpk")
        if m:
            S = np.linalg.solve(self.A_aa, np.hstack([self.A_ax, self.B_a, self.F_a]))
            Sx, Su, Sf = S[:, :n], S[:, n:n + p], S[:, n + p:]
            A = self.A_xx - self.A_xa @ Sx
            B = self.B_x - self.A_xa @ Su
            Bf = self.F_x - self.A_xa @ Sf
            C = self.C_x - self.C_a @ Sx
            D = self.D - self.C_a @ Su
            Df = self.F_y - self.C_a @ Sf
        else:
            A, B, Bf = self.A_xx.copy(), self.B_x.copy(), self.F_x.copy()
            C, D, Df = self.C_x.copy(), self.D.copy(), self.F_y.copy()
        if not np.array_equal(self.E, np.eye(n)):
            A, B, Bf = (np.linalg.solve(self.E, X) for X in (A, B, Bf))
        return Realisation(A=A, B=B, B_friction=Bf, C=C, D=D, D_friction=Df,
                           J_x=self.J_x.copy(), J_u=self.J_u.copy(),
                           contact_force=self.contact_force.copy(),
                           contact_scale=self.contact_scale.copy(),
                           contact_dims=self.contact_dims, delay=float(self.delay[0]),
                           delayed_inputs=self.delayed_inputs, ramps=self.ramps,
                           state_names=self.state_names, input_names=self.input_names,
                           output_names=self.output_names)


#: the numeric fields of a Descriptor, in a fixed order (the native generator's order)
NUMERIC_FIELDS = ("E", "A_xx", "A_xa", "A_ax", "A_aa", "B_x", "B_a", "F_x", "F_a", "C_x", "C_a",
                  "D", "F_y", "J_x", "J_u", "contact_force", "contact_scale", "delay")


@dataclass(frozen=True)
class Realisation:
    """The state-space model a stepper advances:
    ``x' = A x + B u + B_friction f``, ``y = C x + D u + D_friction f``; contact c's
    sliding velocity is its ``contact_dims[c]`` rows of ``J_x x + J_u u`` and its force
    the smoothed Coulomb law ``-F_c tanh(|v| / v_s) v / |v|``."""

    A: np.ndarray
    B: np.ndarray
    B_friction: np.ndarray
    C: np.ndarray
    D: np.ndarray
    D_friction: np.ndarray
    J_x: np.ndarray
    J_u: np.ndarray
    contact_force: np.ndarray
    contact_scale: np.ndarray
    contact_dims: tuple[int, ...] = ()
    delay: float = 0.0
    delayed_inputs: tuple[int, ...] = ()
    ramps: tuple[tuple[int, int], ...] = ()
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]

    @property
    def n_contacts(self) -> int:
        return len(self.contact_dims)

    def friction_forces(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Contact forces f (N, stacked) for state x and inputs u."""
        if not self.contact_dims:
            return np.zeros(0)
        v = self.J_x @ x + self.J_u @ u
        f = np.zeros_like(v)
        row = 0
        for c, dim in enumerate(self.contact_dims):
            vc = v[row:row + dim]
            speed = float(np.sqrt(vc @ vc))
            if speed > 0.0:
                f[row:row + dim] = (-self.contact_force[c]
                                    * np.tanh(speed / self.contact_scale[c]) / speed * vc)
            row += dim
        return f

    def friction_substep(self) -> float:
        """Longest sub-step (s) over which a held contact force stays stable: the stiff
        slope F_c / v_s of the tanh law against the contacts' inverse mass, bounded by the
        Frobenius norm of J_x B_friction (an upper bound of its spectral radius, which a
        C implementation computes the same way): h_max = 0.5 / (max slope * norm)."""
        if not self.contact_dims:
            return float("inf")
        norm = float(np.sqrt(np.sum((self.J_x @ self.B_friction) ** 2)))
        slope = float(np.max(self.contact_force / self.contact_scale))
        if norm == 0.0 or slope == 0.0:
            return float("inf")
        return 0.5 / (slope * norm)
