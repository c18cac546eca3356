"""TableModel: the linear model of a table, with or without effects (the one model class).

State x = [q, q', z] (coordinates, their rates, drive-path states: the six rigid-body
coordinates of the upper plate first, then whatever effects add); inputs
u = [v (one voltage per actuator, V), wd (6 base coordinates, m and rad), wd' (their
rates)]:

    x' = A x + B u,   for the rigid table (no effect)
    A = [[0, I], [-M^-1 K, -M^-1 D]],  B = [[0, 0, 0], [M^-1 E, M^-1 K, M^-1 D]]

(the paper's Eq. 3). Responses are absolute (inertial) motions of body points along a
direction. Frequency responses are solved for all frequencies at once (one stacked
``np.linalg.solve``) and the resolvent of the voltage inputs is cached per frequency
grid, so twelve tests on one grid cost one solve. The time-domain model a plant FMU
steps is :meth:`TableModel.descriptor` (see :mod:`.descriptor` and :mod:`.stepper`).
"""

from __future__ import annotations

import functools
from dataclasses import replace
import math
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .descriptor import Descriptor, Realisation
from .effects.base import Effect
from .effects.entries import EffectEntry, effect_parameter_names, parse_effects, table_effects
from .effects.system import ExtendedSystem, nominal_system
from .errors import EffectError, ModelError
from .plant_variables import plant_variables
from .responses import Modes, Response, base_pattern, drive_weights, response_geometry
from .rigid_body import COORDINATES
from .table import TableDescription

__all__ = ["TableModel"]

_MAX_CONTACT_DAMPING = 1e9  # N s/m: a contact whose sliding amplitude vanishes sticks


def _ellipse_mean_speed(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean of |v(t)| over a period for v(t) = Re(V e^{j w t}) (rows of V: complex
    2-vectors) and |V|^2. v traces an ellipse of semi-axes a >= b (the square roots of
    the eigenvalues of the Gram matrix of Re V, Im V), and its mean speed is
    (2 a / pi) E(1 - b^2 / a^2), E the complete elliptic integral of the second kind."""
    from scipy.special import ellipe  # lazily: the plant FMU never needs it

    p, q = V.real, V.imag
    gpp, gqq, gpq = np.sum(p * p, axis=1), np.sum(q * q, axis=1), np.sum(p * q, axis=1)
    mean = 0.5 * (gpp + gqq)
    spread = np.sqrt(0.25 * (gpp - gqq) ** 2 + gpq ** 2)
    a2, b2 = mean + spread, np.maximum(mean - spread, 0.0)
    a = np.sqrt(a2)
    with np.errstate(divide="ignore", invalid="ignore"):
        m = np.where(a2 > 0, 1.0 - b2 / a2, 0.0)
    return 2.0 * a / np.pi * ellipe(np.clip(m, 0.0, 1.0)), gpp + gqq


#: a response's quantity as the power of s that turns a displacement into it
_QUANTITY_POWER = {"displacement": 0, "velocity": 1, "acceleration": 2}

#: voltage weights by (actuator names, drive): pure, shared by every model
_DRIVES: dict[Any, np.ndarray] = {}


def _memo(cache: dict, key, compute, size: int = 64):
    """``compute(key)``, kept in ``cache`` (read-only arrays; at most ``size`` entries;
    an unhashable key is computed every time)."""
    try:
        hit = cache.get(key)
    except TypeError:
        return compute(key)
    if hit is None:
        if len(cache) >= size:
            cache.pop(next(iter(cache)))
        hit = compute(key)
        for a in (hit if isinstance(hit, tuple) else (hit,)):
            a.setflags(write=False)
        cache[key] = hit
    return hit


@functools.lru_cache(maxsize=4)
def _gaussian_norm_rule(d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quadrature of E[g(|v|)] for v = sum_i sqrt(l_i) z_i e_i, z standard normal in d
    (2 or 3) dimensions: |z| = sqrt(2 t) with t Gamma(d/2) (generalised Gauss-Laguerre)
    and the direction u uniform on the sphere (midpoint rule over the positive
    quadrant or octant, which the squares make enough): |v| = |z| sqrt(sum l_i u_i^2).
    Returns (radii, squared direction components (n_dir, d), weights (n_r, n_dir))."""
    from scipy.special import gamma, roots_genlaguerre  # lazily, as ellipe above

    alpha = d / 2.0 - 1.0
    t, wt = roots_genlaguerre(20, alpha)
    wt = wt / gamma(alpha + 1.0)
    radius = np.sqrt(2.0 * t)
    if d == 2:
        phi = (np.arange(16) + 0.5) * (0.5 * np.pi / 16)
        dirs = np.column_stack([np.cos(phi), np.sin(phi)])
        wd = np.full(len(phi), 1.0 / len(phi))
    elif d == 3:
        n = 8
        theta = (np.arange(n) + 0.5) * (0.5 * np.pi / n)
        phi = (np.arange(n) + 0.5) * (0.5 * np.pi / n)
        T, P = np.meshgrid(theta, phi, indexing="ij")
        dirs = np.column_stack([(np.sin(T) * np.cos(P)).ravel(), (np.sin(T) * np.sin(P)).ravel(),
                                np.cos(T).ravel()])
        wd = np.sin(T).ravel()
        wd = wd / wd.sum()
    else:
        raise ValueError(f"friction contacts slide in 2 or 3 dimensions, not {d}")
    return radius, dirs ** 2, wt[:, None] * wd[None, :]


class TableModel:
    """The linear model of a table and its effects. All matrices in SI units.

    Parameters
    ----------
    table : TableDescription
    effects : iterable, optional
        ``[(effect_id or Effect, {param: value}), ...]`` or TOML-style dicts
        ``{"id": ..., param: value}``, applied in the order of their stage, then of the
        list. ``None`` (default): the table's own ``[[effect]]`` entries (none for the
        reference table); ``()``: the rigid-body model even if the table lists effects.

    Examples
    --------
    >>> from avis.physics import TableModel, reference_table, Response
    >>> rigid = TableModel(reference_table())
    >>> model = rigid.with_effect("time_delay", tau=1e-3)
    >>> r = Response("M1", "z")
    >>> h0 = rigid.frequency_response([10.0], {"A1": 1}, r)
    >>> h1 = model.frequency_response([10.0], {"A1": 1}, r)
    >>> bool(abs(h1[0] / h0[0] - np.exp(-2j * np.pi * 10.0 * 1e-3)) < 1e-12)
    True
    """

    def __init__(self, table: TableDescription, effects: Iterable[Any] | None = None):
        self.table = table
        self.effects: tuple[EffectEntry, ...] = tuple(
            table_effects(table) if effects is None else parse_effects(effects))
        problems: list[tuple[str, str]] = []
        system = nominal_system(table)
        order = sorted(range(len(self.effects)), key=lambda i: self.effects[i][0].stage)
        for i in order:
            eff, values = self.effects[i]
            found = eff.check_table(system.table, values)
            if found:
                problems += [(f"effects[{i}] ({eff.id}).{f}", m) for f, m in found]
                continue
            if eff.is_off(values):
                continue
            system = eff.apply(system, system.table, values)
        if problems:
            raise EffectError(problems, source=table.name)
        self.system: ExtendedSystem = system
        self.effective_table: TableDescription = system.table
        self.n_actuators = system.n_actuators
        self._first_order()
        self._cache: dict[bytes, np.ndarray] = {}
        # per model: a fit evaluates twelve tests of a few drives and sensors on one grid
        self._actuator_names = tuple(table.actuator_names)
        self._rows: dict[Any, tuple[np.ndarray, np.ndarray]] = {}
        self._factors: dict[Any, np.ndarray] = {}

    @classmethod
    def from_table(cls, table: TableDescription) -> "TableModel":
        """The model with the table's own ``[[effect]]`` entries (the default)."""
        return cls(table)

    def with_effect(self, effect: str | Effect, **values: Any) -> "TableModel":
        """A new model with one more effect (``model.with_effect("time_delay", tau=1e-3)``)."""
        return TableModel(self.table, list(self.effects) + [(effect, values)])

    def with_parameters(self, table_values: Mapping[str, float] | None = None,
                        effect_values: Mapping[str, float] | None = None) -> "TableModel":
        """A new model with table parameters (Table 1 names) and/or effect parameters
        (FMU names ``<effect>_<param>``) changed."""
        table = self.table.with_parameters(table_values) if table_values else self.table
        entries = [(e, dict(v)) for e, v in self.effects]
        if effect_values:
            names = {n: (i, p) for n, i, p in effect_parameter_names(self.effects)}
            unknown = [k for k in effect_values if k not in names]
            if unknown:
                raise EffectError([(k, f"unknown effect parameter (known: {', '.join(names)})")
                                   for k in unknown])
            for k, v in effect_values.items():
                i, p = names[k]
                entries[i][1][p] = v
        return TableModel(table, entries)

    # -- first-order form ------------------------------------------------------------------
    def _first_order(self) -> None:
        s = self.system
        nq, nz, nv = s.n_coordinates, s.n_drive_states, s.n_actuators
        diag = np.diag(s.M)
        if np.array_equal(s.M, np.diag(diag)):
            Minv = np.diag(1.0 / diag)  # as TableModel, so the nominal case is bit-equal
        else:
            Minv = np.linalg.inv(s.M)
        self.Minv = Minv
        F = Minv @ (s.actuator_plate * s.actuator_gain)
        n = 2 * nq + nz
        A = np.zeros((n, n))
        A[:nq, nq:2 * nq] = np.eye(nq)
        A[nq:2 * nq, :nq] = -Minv @ s.K
        A[nq:2 * nq, nq:2 * nq] = -Minv @ s.D
        A[nq:2 * nq, 2 * nq:] = F @ s.drive_C
        A[2 * nq:, 2 * nq:] = s.drive_A
        Bv = np.zeros((n, nv))
        Bv[nq:2 * nq] = F @ s.drive_D
        Bv[2 * nq:] = s.drive_B
        Bb = np.zeros((n, 6))
        Bb[nq:2 * nq] = Minv @ s.K_ground
        Br = np.zeros((n, 6))
        Br[nq:2 * nq] = Minv @ s.D_ground
        self.A, self.B_voltage, self.B_base, self.B_base_rate = A, Bv, Bb, Br
        self.B = np.hstack([Bv, Bb, Br])
        self._nq = nq
        # friction contacts: relative sliding velocity rows over q' and wd'
        self._contacts = []
        for c in s.friction:
            J = c.directions @ (s.point_jacobian(c.position) - s.base_point_jacobian(c.position)[0])
            G = c.directions @ s.base_point_jacobian(c.position)[1]
            self._contacts.append((c, J, G))

    # -- matrices of Eq. 3 (extended by the effects) ----------------------------------------
    @property
    def M(self) -> np.ndarray:
        """Mass matrix over the coordinates (kg, kg m^2)."""
        return self.system.M

    @property
    def K(self) -> np.ndarray:
        """Stiffness matrix over the coordinates."""
        return self.system.K

    @property
    def D(self) -> np.ndarray:
        """Damping matrix over the coordinates."""
        return self.system.D

    @property
    def E(self) -> np.ndarray:
        """Actuator matrix (coordinates x actuators, N/V and N m/V): P diag(e)."""
        return self.system.actuator_plate * self.system.actuator_gain

    # -- names -----------------------------------------------------------------------------
    @property
    def input_names(self) -> list[str]:
        return ([f"v_{a}" for a in self.table.actuator_names]
                + [f"base_{c}" for c in COORDINATES] + [f"base_{c}_dot" for c in COORDINATES])

    @property
    def state_names(self) -> list[str]:
        return self.system.state_names

    @property
    def amplitude_dependent(self) -> bool:
        """True when the frequency response depends on the drive level (friction)."""
        return bool(self._contacts)

    # -- outputs ---------------------------------------------------------------------------
    def _point_and_direction(self, response: Response) -> tuple[np.ndarray, np.ndarray]:
        r, n = response_geometry(self.effective_table, response)
        for rot in self.system.sensor_rotations:
            if rot.applies(response, self.effective_table):
                n = rot.rotation @ n
        return r, n

    def response_row(self, response: Response) -> tuple[np.ndarray, np.ndarray]:
        """(C over the states, D over [v, wd, wd']) of the sensor's motion before any
        output filter (see :meth:`output_filters`)."""
        return _memo(self._rows, response, self._response_row)

    def _response_row(self, response: Response) -> tuple[np.ndarray, np.ndarray]:
        r, n = self._point_and_direction(response)
        p = n @ self.system.point_jacobian(r)
        nq, n_states, n_in = self._nq, self.A.shape[0], self.B.shape[1]
        C = np.zeros(n_states)
        if response.quantity == "displacement":
            C[:nq] = p
            return C, np.zeros(n_in)
        if response.quantity == "velocity":
            C[nq:2 * nq] = p
            return C, np.zeros(n_in)
        if response.quantity == "acceleration":
            return p @ self.A[nq:2 * nq], p @ self.B[nq:2 * nq]
        raise ValueError(f"unknown quantity {response.quantity!r} "
                         "(displacement, velocity or acceleration)")

    def output_filters(self, response: Response):
        """The sensor filters that apply to ``response``, in order."""
        return [f for f in self.system.output_filters if f.applies(response, self.effective_table)]

    def output_matrices(self, responses: Sequence[Response]) -> tuple[np.ndarray, np.ndarray]:
        rows = [self.response_row(r) for r in responses]
        return np.array([c for c, _ in rows]), np.array([d for _, d in rows])

    def accelerometer_responses(self) -> list[Response]:
        return [Response(s.name, s.direction, "acceleration") for s in self.table.accelerometers]

    def drive_vector(self, drive: Mapping[str, float] | Sequence[float]) -> np.ndarray:
        """Voltage weights per actuator from ``{"A1": 1, "A3": -1}`` or a full vector."""
        names = self._actuator_names
        key = (names, tuple(sorted(drive.items())) if hasattr(drive, "items")
               else tuple(np.ravel(drive).tolist()))
        return _memo(_DRIVES, key, lambda _: drive_weights(names, drive), size=256)

    # -- frequency responses ---------------------------------------------------------------
    def _signal_factor(self, s: np.ndarray, response: Response, delayed: bool) -> np.ndarray:
        return _memo(self._factors, (s.tobytes(), response, delayed),
                     lambda _: self._signal_factor_of(s, response, delayed))

    def _signal_factor_of(self, s: np.ndarray, response: Response, delayed: bool) -> np.ndarray:
        factor = np.ones(s.shape, dtype=complex)
        if delayed and self.system.voltage_delay:
            factor = factor * np.exp(-s * self.system.voltage_delay)
        for f in self.output_filters(response):
            factor = factor * f.factor(s)
        return factor

    def _voltage_resolvent(self, f: np.ndarray) -> np.ndarray:
        """(sI - A)^-1 B_voltage for every frequency, (n_f, n, n_v), cached per grid."""
        key = f.tobytes()
        X = self._cache.get(key)
        if X is None:
            X = self._mechanical_resolvent(2j * np.pi * f)
            if len(self._cache) >= 16:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = X
        return X

    def _mechanical_resolvent(self, s: np.ndarray) -> np.ndarray:
        """(sI - A)^-1 B_voltage from the second-order form: the drive path
        z = (sI - A_c)^-1 B_c v, u = C_c z + D_c v, then (s^2 M + s D + K) q = P diag(e) u
        and q' = s q. The same numbers as the first-order solve, from systems of nq (not
        2 nq + nz) unknowns."""
        sys_ = self.system
        nz, nv = sys_.n_drive_states, sys_.n_actuators
        nf = len(s)
        F = sys_.actuator_plate * sys_.actuator_gain
        if nz:
            Zc = s[:, None, None] * np.eye(nz)[None] - sys_.drive_A[None]
            Xz = np.linalg.solve(Zc, np.broadcast_to(sys_.drive_B, (nf, nz, nv)))
            G = sys_.drive_C[None] @ Xz + sys_.drive_D[None]
        else:
            Xz = np.zeros((nf, 0, nv), dtype=complex)
            G = np.broadcast_to(sys_.drive_D.astype(complex), (nf, nv, nv))
        Zm = (s[:, None, None] ** 2 * sys_.M[None] + s[:, None, None] * sys_.D[None]
              + sys_.K[None])
        q = np.linalg.solve(Zm, F[None] @ G)
        return np.concatenate([q, s[:, None, None] * q, Xz], axis=1)

    #: The modal form is used while its eigenvectors' condition number (1-norm) stays
    #: below this and no eigenvalue exceeds :data:`MODAL_SPREAD_LIMIT` times the grid's
    #: highest angular frequency. Beyond either its rounding grows: over 540 models of
    #: the catalog's effects with parameters drawn across their bounds (two draws), the
    #: largest error relative to the stacked solve was 3e-10 of the response within both
    #: limits (8 in 10 models), and up to 5e-4 beyond them (a base frame with a
    #: 7e10 rad/s mode; reaction masses on 1e9 N/m contacts). Beyond them the tests are
    #: solved one by one (tests/test_modal_responses.py checks both sides).
    MODAL_CONDITION_LIMIT = 1e5
    MODAL_SPREAD_LIMIT = 100.0

    def _modal_form(self):
        """``(eigenvalues of A, the rows of its eigenvectors over the coordinates,
        V^-1 B_voltage, the eigenvectors' condition number)``, or None where the
        eigen-decomposition fails."""
        if not hasattr(self, "_modal"):
            self._modal = None
            try:
                lam, V = np.linalg.eig(self.A)
                if np.all(np.isfinite(lam)):
                    Vinv = np.linalg.inv(V)
                    cond = float(np.linalg.norm(V, 1) * np.linalg.norm(Vinv, 1))
                    self._modal = (lam, V[: self._nq], Vinv @ self.B_voltage, cond)
            except np.linalg.LinAlgError:
                pass
        return self._modal

    def modal_form_applies(self, freqs_hz: Sequence[float]) -> bool:
        """Whether :meth:`frequency_responses` takes ``freqs_hz`` from the modal form
        (within :data:`MODAL_CONDITION_LIMIT` and :data:`MODAL_SPREAD_LIMIT`)."""
        modal = self._modal_form()
        top = self.MODAL_SPREAD_LIMIT * 2.0 * np.pi * float(np.max(freqs_hz, initial=0.0))
        return (modal is not None and modal[3] < self.MODAL_CONDITION_LIMIT
                and float(np.max(np.abs(modal[0]))) <= top)

    def frequency_responses(self, freqs_hz: Sequence[float],
                            tests: Sequence[tuple[Mapping[str, float] | Sequence[float], Response]],
                            modal: bool = True) -> np.ndarray:
        """The voltage responses of several ``(drive, response)`` pairs on one grid,
        ``(n_tests, n_f)``: the numbers of :meth:`frequency_response` (to rounding), for
        a model without amplitude-dependent effects.

        ``modal=False``: :meth:`frequency_response` test by test (the stacked solve, its
        resolvent kept per grid), so bit for bit its numbers.

        From the modal form of A: ``(sI - A)^-1 B = V diag(1 / (s - lambda)) V^-1 B``,
        one eigen-decomposition per model, then one matrix product for every test and
        frequency (a fit evaluates twelve tests of one model; the stacked solve of
        :meth:`frequency_response` costs a small system per frequency). Velocities and
        accelerations are s and s^2 times the displacement (q' is a state: exact), so no
        feedthrough cancels. Where A's eigenvectors are ill-conditioned, or a mode lies
        far above the grid (:data:`MODAL_CONDITION_LIMIT`), the tests are solved one by
        one with :meth:`frequency_response`."""
        if self._contacts:
            raise ValueError("frequency_responses is for linear models: this one has "
                             "friction (use frequency_response with a level)")
        f = np.ascontiguousarray(freqs_hz, dtype=float)
        if not modal or not self.modal_form_applies(f):
            return np.array([self.frequency_response(f, d, r) for d, r in tests],
                            dtype=complex).reshape(len(tests), len(f))
        lam, Vq, G, _ = self._modal_form()
        s = 2j * np.pi * f
        gap = s[:, None] - lam[None, :]
        if np.any(gap == 0.0):
            raise np.linalg.LinAlgError("an undamped mode lies on a frequency of the grid")
        coef = np.empty((len(tests), len(lam)), dtype=complex)
        powers = np.empty(len(tests), dtype=int)
        for k, (drive, response) in enumerate(tests):
            coef[k] = (self._displacement_row(response) @ Vq) * (G @ self.drive_vector(drive))
            powers[k] = _QUANTITY_POWER[response.quantity]
        y = (coef @ (1.0 / gap).T) * s[None, :] ** powers[:, None]
        if self.system.voltage_delay or self.system.output_filters:
            for k, (_, response) in enumerate(tests):
                y[k] *= self._signal_factor(s, response, delayed=True)
        return y

    def _displacement_row(self, response: Response) -> np.ndarray:
        """The sensor's displacement over the coordinates (its point and direction): the
        displacement row of :meth:`response_row`."""
        if response.quantity not in _QUANTITY_POWER:
            raise ValueError(f"unknown quantity {response.quantity!r} "
                             "(displacement, velocity or acceleration)")
        return self.response_row(replace(response, quantity="displacement"))[0][: self._nq]

    def _need_level(self, level: float | None) -> float:
        if level is None:
            raise ValueError(
                "this model has friction (amplitude dependent): give the drive level "
                "(rms volts per unit weight, or rms metres of base motion) as level=")
        level = float(level)
        if not (np.isfinite(level) and level > 0.0):
            raise ValueError(f"level must be positive and finite, got {level!r}")
        return level

    def frequency_response(self, freqs_hz: Sequence[float], drive: Mapping[str, float] | Sequence[float],
                           response: Response, level: float | None = None, *,
                           excitation: str = "sine",
                           drive_band_hz: tuple[float, float] | None = None,
                           contact_damping_start: Sequence[float] | None = None) -> np.ndarray:
        """Complex response per volt of the drive pattern (m/V, m/s/V or m/s^2/V).

        ``level`` is the rms voltage of a unit weight of the drive; only
        amplitude-dependent effects (friction) use it, and they require it.
        ``excitation`` says what the drive is:

        * ``"sine"`` (default): a sine of amplitude sqrt(2) level w_r on actuator r at
          each frequency; the response is the first harmonic per volt (describing
          function, iterated to a fixed point per frequency);
        * ``"random"``: a Gaussian random drive of rms ``level`` with a flat spectrum over
          ``drive_band_hz`` (what ``avis measure`` applies); the response is the H1 a
          spectrum analyser estimates, the equivalent linearisation: each contact is the
          viscous damper dissipating the same mean power, c = F_c E|v| / E|v|^2 over the
          Gaussian sliding velocity (= F_c sqrt(2/pi) / sigma_v for straight sliding),
          one value for all frequencies, iterated to a fixed point
          (``contact_damping_start``: a first guess of c per contact, N s/m, or the
          ``last_contact_state`` of a previous call, whose Newton Jacobian is then
          reused; after the call ``last_contact_damping`` holds the solution).
        """
        f = np.ascontiguousarray(freqs_hz, dtype=float)
        w = self.drive_vector(drive)
        C, Dout = self.response_row(response)
        s = 2j * np.pi * f
        if excitation not in ("sine", "random"):
            raise ValueError(f"excitation must be 'sine' or 'random', got {excitation!r}")
        if self._contacts and excitation == "random":
            if drive_band_hz is None:
                raise ValueError("excitation='random' needs the drive's band as drive_band_hz=(f_lo, f_hi)")
            X = self._random_describing_solve(s, self.B_voltage @ w, self._need_level(level),
                                              drive_band_hz, start=contact_damping_start,
                                              drive=w)
        elif self._contacts:
            amp = np.sqrt(2.0) * self._need_level(level)
            X = self._describing_solve(s, self.B_voltage @ w * amp, np.zeros((len(f), 6))) / amp
        else:
            X = self._voltage_resolvent(f) @ w
        y = X @ C + Dout[: self.n_actuators] @ w
        return y * self._signal_factor(s, response, delayed=True)

    def base_frequency_response(self, freqs_hz: Sequence[float], base_motion: Sequence[float] | str,
                                response: Response, level: float | None = None) -> np.ndarray:
        """Response per unit base displacement along a base pattern (6 weights or a
        coordinate name), with wd' = s wd; ``level`` (rms m or rad of the pattern) only
        for friction."""
        f = np.ascontiguousarray(freqs_hz, dtype=float)
        g = base_pattern(base_motion)
        s = 2j * np.pi * f
        C, Dout = self.response_row(response)
        n_a = self.n_actuators
        b = (self.B_base @ g)[None, :] + s[:, None] * (self.B_base_rate @ g)[None, :]
        if self._contacts:
            amp = np.sqrt(2.0) * self._need_level(level)
            X = self._describing_solve(s, b * amp, s[:, None] * g[None, :] * amp) / amp
        else:
            Z = s[:, None, None] * np.eye(self.A.shape[0])[None] - self.A[None]
            X = np.linalg.solve(Z, b[..., None])[..., 0]
        y = X @ C + Dout[n_a:n_a + 6] @ g + s * (Dout[n_a + 6:] @ g)
        return y * self._signal_factor(s, response, delayed=False)

    def transmissibility(self, freqs_hz: Sequence[float], point: str = "M1", axis: str = "z",
                         level: float | None = None) -> np.ndarray:
        return self.base_frequency_response(freqs_hz, axis, Response(point, axis, "displacement"),
                                            level=level)

    def _describing_solve(self, s: np.ndarray, b: np.ndarray, base_rate: np.ndarray,
                          tol: float = 1e-10, max_iter: int = 500) -> np.ndarray:
        """States (n_f, n) of the first harmonic with each Coulomb contact replaced by
        its equivalent viscous damping c = 2 F_c mean|v| / |V|^2 (equal dissipated power
        over a period; 4 F_c / (pi |V|) for straight-line sliding), iterated to a
        fixed point per frequency. ``b``: forcing amplitudes (n_f, n) or (n,);
        ``base_rate``: base velocity amplitudes (n_f, 6)."""
        nq, n = self._nq, self.A.shape[0]
        nf = len(s)
        b = np.broadcast_to(b, (nf, n))
        Z0 = s[:, None, None] * np.eye(n)[None] - self.A[None]
        # Per contact: damping rows M^-1 J^T J on q', ground forcing M^-1 J^T G wd'.
        Q = [self.Minv @ J.T @ J for _, J, _ in self._contacts]
        R = [self.Minv @ J.T @ G for _, J, G in self._contacts]
        c = np.zeros((nf, len(self._contacts)))
        X = None
        for it in range(max_iter):
            Z = Z0.copy()
            rhs = b.copy()
            for k in range(len(self._contacts)):
                Z[:, nq:2 * nq, nq:2 * nq] += c[:, k, None, None] * Q[k][None]
                rhs[:, nq:2 * nq] += c[:, k, None] * (base_rate @ R[k].T)
            X = np.linalg.solve(Z, rhs[..., None])[..., 0]
            target = np.empty_like(c)
            for k, (contact, J, G) in enumerate(self._contacts):
                V = X[:, nq:2 * nq] @ J.T - base_rate @ G.T  # (nf, 2) sliding velocity
                mean_speed, power = _ellipse_mean_speed(V)
                with np.errstate(divide="ignore", invalid="ignore"):
                    ck = 2.0 * contact.force * mean_speed / power
                target[:, k] = np.where(np.isfinite(ck), np.minimum(ck, _MAX_CONTACT_DAMPING),
                                        _MAX_CONTACT_DAMPING)
            new = target if it == 0 else np.sqrt(c * target)  # geometric relaxation
            done = np.all(np.abs(new - c) <= tol * np.maximum(new, 1e-300))
            c = new
            if done:
                break
        self.last_contact_damping = c  # N s/m per frequency and contact, for inspection
        return X

    def _random_describing_solve(self, s: np.ndarray, b: np.ndarray, level: float,
                                 band: tuple[float, float], start: np.ndarray | None = None,
                                 n_grid: int = 240, tol: float = 1e-9,
                                 max_iter: int = 50,
                                 drive: np.ndarray | None = None) -> np.ndarray:
        """States (n_f, n) per volt for a Gaussian random drive of rms ``level`` (V per
        unit weight) flat over ``band`` (Hz), each contact replaced by its equivalent
        linearisation c = E[F . v] / E|v|^2 (equal mean dissipated power, constant
        over frequency) for the contact law the plant FMU integrates, F = F_c
        tanh(|v| / v_s) v / |v|: c = F_c E[|v| tanh(|v| / v_s)] / E|v|^2, which is
        F_c E|v| / E|v|^2 (= F_c sqrt(2/pi) / sigma for straight sliding) when the
        sliding speed is well above v_s, and F_c / v_s (no more) when the contact
        barely moves. The expectation over the zero-mean Gaussian sliding velocity
        (covariance eigenvalues l1, l2) is a Gauss-Laguerre x midpoint quadrature in
        polar coordinates. The covariance is the integral of Re(V V^H) S_u over a
        geometric grid of ``band``, S_u = level^2 / (f_hi - f_lo) V^2/Hz. Base motion
        is not counted in the sliding velocity.

        The fixed point is solved by Newton's method on ln c (finite-difference
        Jacobian, one solve per contact): plain iteration crawls where the contacts
        nearly stick (c proportional to its own target). ``start``: initial c per
        contact (e.g. the previous fit evaluation's ``last_contact_damping[0]``).
        ``drive``: the voltage weights behind ``b`` (``b = B_voltage @ drive``); with it
        the solves use the second-order form (systems of nq unknowns, not 2 nq + nz)."""
        f_lo, f_hi = float(band[0]), float(band[1])
        if not (0 < f_lo < f_hi):
            raise ValueError(f"drive_band_hz must be (f_lo, f_hi) with 0 < f_lo < f_hi, got {band!r}")
        nq, n = self._nq, self.A.shape[0]
        fg = np.geomspace(f_lo, f_hi, n_grid)
        wg = np.empty(n_grid)  # trapezoid weights (Hz)
        d = np.diff(fg)
        wg[0], wg[-1] = d[0] / 2, d[-1] / 2
        wg[1:-1] = (d[:-1] + d[1:]) / 2
        psd = level ** 2 / (f_hi - f_lo)
        Zg = 2j * np.pi * fg[:, None, None] * np.eye(n)[None] - self.A[None]
        Q = [self.Minv @ J.T @ J for _, J, _ in self._contacts]
        forces = np.array([c.force for c, _, _ in self._contacts])
        scales = np.array([c.velocity_scale for c, _, _ in self._contacts])
        nc = len(Q)
        rules = {J.shape[0]: _gaussian_norm_rule(J.shape[0]) for _, J, _ in self._contacts}

        if drive is not None:
            sys_ = self.system
            nz = sys_.n_drive_states
            F = sys_.actuator_plate * sys_.actuator_gain
            JJ = [J.T @ J for _, J, _ in self._contacts]

            def prepare(sv):
                if nz:
                    Zc = sv[:, None, None] * np.eye(nz)[None] - sys_.drive_A[None]
                    xz = np.linalg.solve(Zc, np.broadcast_to(sys_.drive_B @ drive, (len(sv), nz))
                                         [..., None])[..., 0]
                    u = xz @ sys_.drive_C.T + sys_.drive_D @ drive
                else:
                    xz = np.zeros((len(sv), 0), dtype=complex)
                    u = np.broadcast_to((sys_.drive_D @ drive).astype(complex), (len(sv), len(drive)))
                Zm = sv[:, None, None] ** 2 * sys_.M[None] + sv[:, None, None] * sys_.D[None] + sys_.K[None]
                return sv, Zm, u @ F.T, xz

            grids = {"grid": prepare(2j * np.pi * fg), "out": prepare(s)}

            def solve(which, c):
                sv, Zm, rhs, xz = grids[which]
                extra = sum(ck * jj for ck, jj in zip(c, JJ))
                q = np.linalg.solve(Zm + sv[:, None, None] * extra[None], rhs[..., None])[..., 0]
                return np.concatenate([q, sv[:, None] * q, xz], axis=1)
        else:
            Zs = s[:, None, None] * np.eye(n)[None] - self.A[None]

            def solve(which, c):
                Z = (Zg if which == "grid" else Zs).copy()
                for k, q in enumerate(Q):
                    Z[:, nq:2 * nq, nq:2 * nq] += c[k] * q[None]
                return np.linalg.solve(Z, np.broadcast_to(b, (len(Z), n))[..., None])[..., 0]

        # the contacts' sliding rows stacked, and per dimension the contacts that have it
        J_all = np.vstack([J for _, J, _ in self._contacts])
        starts_at = np.cumsum([0] + [J.shape[0] for _, J, _ in self._contacts])
        groups = {}
        for k, (_, J, _) in enumerate(self._contacts):
            groups.setdefault(J.shape[0], []).append(k)

        def log_target(u):
            X = solve("grid", np.exp(u))
            V = X[:, nq:2 * nq] @ J_all.T  # (n_grid, rows) sliding velocity per volt
            cov = psd * ((V.T * wg) @ V.conj()).real
            out = np.empty(nc)
            for dim, ks in groups.items():
                blocks = np.array([cov[starts_at[k]:starts_at[k] + dim, starts_at[k]:starts_at[k] + dim]
                                   for k in ks])
                lam = np.clip(np.linalg.eigvalsh(blocks), 0.0, None)   # (n_k, dim)
                radius, dirs2, weights = rules[dim]
                speed = radius[None, :, None] * np.sqrt(lam @ dirs2.T)[:, None, :]  # (n_k, r, dir)
                sc = scales[ks][:, None, None]
                power = forces[ks] * np.sum(weights[None] * speed * np.tanh(speed / sc), axis=(1, 2))
                total = lam.sum(axis=1)
                stuck = total <= 0.0
                with np.errstate(divide="ignore", invalid="ignore"):
                    c = np.where(stuck, forces[ks] / scales[ks], power / np.where(stuck, 1.0, total))
                out[ks] = np.log(np.clip(c, 1e-12, _MAX_CONTACT_DAMPING))
            return out

        Jg = None
        if isinstance(start, tuple):  # (c, Jacobian) of a previous call: reuse both
            start, Jg = start
        if start is not None and len(start) == nc and np.all(np.asarray(start) > 0):
            u = np.log(np.asarray(start, dtype=float))
        else:
            u = log_target(np.full(nc, math.log(1e-3)))  # from (nearly) free sliding
            Jg = None
        lo, hi = math.log(1e-12), math.log(_MAX_CONTACT_DAMPING)
        g = log_target(u) - u
        fresh = False
        for _ in range(max_iter):
            if np.max(np.abs(g)) < tol:
                break
            if Jg is None or fresh is None:
                h = 1e-6
                Jg = np.empty((nc, nc))
                for k in range(nc):
                    du = np.zeros(nc)
                    du[k] = h
                    Jg[:, k] = (log_target(u + du) - (u + du) - g) / h
                fresh = True
            try:
                step = np.linalg.solve(Jg, -g)
            except np.linalg.LinAlgError:
                step, Jg = 0.5 * g, None
            # damped: halve the step until the residual falls (at most 6 times); a reused
            # Jacobian that does not help is recomputed
            for _ in range(6):
                u_new = np.clip(u + step, lo, hi)
                g_new = log_target(u_new) - u_new
                if np.max(np.abs(g_new)) < 0.5 * np.max(np.abs(g)) or (
                        fresh and np.max(np.abs(g_new)) < np.max(np.abs(g))):
                    break
                if not fresh:
                    break
                step = step / 2
            if np.max(np.abs(g_new)) >= np.max(np.abs(g)) or (
                    not fresh and np.max(np.abs(g_new)) >= 0.5 * np.max(np.abs(g))):
                if not fresh:
                    fresh = None  # recompute the Jacobian at u and try again
                    continue
            u, g = u_new, g_new
        c = np.exp(u)
        self.last_contact_damping = np.broadcast_to(c, (len(s), nc))
        #: (c, Jacobian of the fixed-point equations): pass as ``contact_damping_start``
        #: to start a nearby model's solve here
        self.last_contact_state = (c.copy(), None if Jg is None else Jg.copy())
        return solve("out", c)

    # -- time domain -----------------------------------------------------------------------
    def descriptor(self, outputs: Sequence[Response | int],
                   output_names: Sequence[str] | None = None) -> Descriptor:
        """The time-domain model of ``outputs`` (Responses, or an int: that state) in the
        descriptor form of :mod:`.descriptor`: states [q, q', z, sensor-filter states],
        algebraic variables [accelerations q'', actuator forces, sensor signals before
        their filters], inputs [v, wd, wd'], friction force rows: one per sliding
        direction of each contact (2 for a contact sliding in a plane, 3 in space). Each
        block holds one kind of physical quantity, so each entry is affine in each
        parameter that builds it."""
        s = self.system
        nq, nz, nv = s.n_coordinates, s.n_drive_states, s.n_actuators
        chains = [[] if isinstance(o, (int, np.integer)) else self.output_filters(o)
                  for o in outputs]
        nf = sum(f.a.shape[0] for chain in chains for f in chain)
        n0 = 2 * nq + nz
        n = n0 + nf
        n_sig = sum(len(chain) for chain in chains)
        m = nq + nv + n_sig
        p = nv + 12
        dims = tuple(int(J.shape[0]) for _, J, _ in self._contacts)
        k = int(sum(dims))
        q_out = len(outputs)
        Q, V, Z = slice(0, nq), slice(nq, 2 * nq), slice(2 * nq, n0)
        ACC, FORCE = slice(0, nq), slice(nq, nq + nv)
        VOLT, BASE, RATE = slice(0, nv), slice(nv, nv + 6), slice(nv + 6, nv + 12)
        A_xx, A_xa = np.zeros((n, n)), np.zeros((n, m))
        A_ax, A_aa = np.zeros((m, n)), np.zeros((m, m))
        B_x, B_a = np.zeros((n, p)), np.zeros((m, p))
        F_x, F_a = np.zeros((n, k)), np.zeros((m, k))
        C_x, C_a = np.zeros((q_out, n)), np.zeros((q_out, m))
        D, F_y = np.zeros((q_out, p)), np.zeros((q_out, k))
        # kinematics q' = q', (q')' = q''; the drive path
        A_xx[Q, V] = np.eye(nq)
        A_xa[V, ACC] = np.eye(nq)
        A_xx[Z, Z] = s.drive_A
        B_x[Z, VOLT] = s.drive_B
        # equation of motion: 0 = -M q'' - D q' - K q + K_g wd + D_g wd' + P F + J^T f
        A_aa[ACC, ACC] = -s.M
        A_ax[ACC, V] = -s.D
        A_ax[ACC, Q] = -s.K
        B_a[ACC, BASE] = s.K_ground
        B_a[ACC, RATE] = s.D_ground
        A_aa[ACC, FORCE] = s.actuator_plate
        # actuator forces: 0 = -F + diag(e) (C_c z + D_c v)
        A_aa[FORCE, FORCE] = -np.eye(nv)
        A_ax[FORCE, Z] = s.actuator_gain[:, None] * s.drive_C
        B_a[FORCE, VOLT] = s.actuator_gain[:, None] * s.drive_D
        J_x, J_u = np.zeros((k, n)), np.zeros((k, p))
        row = 0
        for _, J, G in self._contacts:
            rows = slice(row, row + J.shape[0])
            F_a[ACC, rows] = J.T
            J_x[rows, V] = J
            J_u[rows, RATE] = -G
            row += J.shape[0]
        state_names = list(self.state_names)
        algebraic = ([f"{c}_ddot" for c in s.coordinates]
                     + [f"force_{a}" for a in self.table.actuator_names])
        z_at, a_at = n0, nq + nv
        for i, (out, chain) in enumerate(zip(outputs, chains)):
            if isinstance(out, (int, np.integer)):
                C_x[i, int(out)] = 1.0
                continue
            _, direction = self._point_and_direction(out)
            row = direction @ self.system.point_jacobian(self._point_and_direction(out)[0])
            target = {"displacement": (A_ax, Q), "velocity": (A_ax, V),
                      "acceleration": (A_aa, ACC)}.get(out.quantity)
            if target is None:
                raise ValueError(f"unknown quantity {out.quantity!r} "
                                 "(displacement, velocity or acceleration)")
            if not chain:
                (C_x if target[0] is A_ax else C_a)[i, target[1]] = row
                continue
            label = out.point if isinstance(out.point, str) else "point"
            # sensor signal s0 = row . (q | q' | q''), then each filter stage
            target[0][a_at, target[1]] = row
            A_aa[a_at, a_at] = -1.0
            algebraic.append(f"signal_{label}_{i}")
            for j, f in enumerate(chain):
                kf = f.a.shape[0]
                zs = slice(z_at, z_at + kf)
                A_xx[zs, zs] = f.a
                A_xa[zs, a_at] = f.b
                state_names += [f"{f.name}_{label}_{i}_{r}" for r in range(kf)]
                if j + 1 < len(chain):  # the stage's output is the next stage's input
                    A_ax[a_at + 1, zs] = f.c
                    A_aa[a_at + 1, a_at] = f.d
                    A_aa[a_at + 1, a_at + 1] = -1.0
                    algebraic.append(f"signal_{label}_{i}_{j + 1}")
                else:
                    C_x[i, zs] = f.c
                    C_a[i, a_at] = f.d
                a_at += 1
                z_at += kf
        names = tuple(output_names) if output_names is not None else tuple(
            f"state_{o}" if isinstance(o, (int, np.integer)) else
            f"{o.quantity}_{o.point}_{o.direction}" for o in outputs)
        contact_force = np.array([c.force for c, _, _ in self._contacts], dtype=float)
        contact_scale = np.array([c.velocity_scale for c, _, _ in self._contacts], dtype=float)
        return Descriptor(
            E=np.eye(n), A_xx=A_xx, A_xa=A_xa, A_ax=A_ax, A_aa=A_aa, B_x=B_x, B_a=B_a,
            F_x=F_x, F_a=F_a, C_x=C_x, C_a=C_a, D=D, F_y=F_y, J_x=J_x, J_u=J_u,
            contact_force=contact_force, contact_scale=contact_scale,
            delay=np.array([float(s.voltage_delay)]), contact_dims=dims,
            delayed_inputs=tuple(range(nv)) if s.voltage_delay else (),
            ramps=tuple((nv + i, nv + 6 + i) for i in range(6)),
            state_names=tuple(state_names), algebraic_names=tuple(algebraic),
            input_names=tuple(self.input_names), output_names=names,
            contact_names=tuple(c.name for c, _, _ in self._contacts))

    def realisation(self, outputs: Sequence[Response | int],
                    output_names: Sequence[str] | None = None) -> Realisation:
        """The state-space model of ``outputs`` a stepper advances
        (:meth:`descriptor` turned into x' = A x + B u + B_f f, y = C x + D u + D_f f)."""
        return self.descriptor(outputs, output_names).to_state_space()

    # -- validity --------------------------------------------------------------------------
    #: Poles outside this range (rad/s) are not an isolation table a step of 1e-6-1 s can
    #: follow: they come from values in the wrong unit (a mass of 1e-300 kg)
    POLE_RANGE = (1e-6, 1e9)

    def check(self) -> "TableModel":
        """Raise :class:`~avis.errors.ModelError` when the model is not physical: a
        non-finite matrix, a mass matrix that is not positive definite, non-finite poles
        or poles outside :attr:`POLE_RANGE` (zero poles of free bodies are allowed).
        Returns the model, so ``TableModel(t).check()`` chains."""
        problems: list[tuple[str, str]] = []
        for name in ("A", "B"):
            X = getattr(self, name)
            if not np.all(np.isfinite(X)):
                problems.append((name, "has non-finite entries (overflow from a parameter far "
                                       "out of range?)"))
        M = self.system.M
        if np.all(np.isfinite(M)):
            low = float(np.linalg.eigvalsh(0.5 * (M + M.T)).min())
            if not low > 0.0:
                problems.append(("mass matrix", f"is not positive definite (smallest "
                                                f"eigenvalue {low:.3g}): check the masses, "
                                                "inertias and offsets"))
        if not problems:
            poles = np.linalg.eigvals(self.A)
            mag = np.abs(poles)
            if not np.all(np.isfinite(poles)):
                problems.append(("poles", "are not finite"))
            else:
                lo, hi = self.POLE_RANGE
                fast, slow = mag > hi, (mag > 0) & (mag < lo)
                if fast.any():
                    problems.append(("poles", f"{fast.sum()} pole(s) faster than {hi:.0e} rad/s "
                                              f"(up to {mag.max():.3g} rad/s): a mass or inertia "
                                              "far too small for its stiffness or damping (units?)"))
                if slow.any():
                    problems.append(("poles", f"{slow.sum()} pole(s) slower than {lo:.0e} rad/s "
                                              f"(down to {mag[mag > 0].min():.3g} rad/s): a mass or "
                                              "inertia far too large (units?)"))
        if problems:
            params = self.table.parameters()
            problems.append(("parameters", "m = {m:.6g} kg, Ixx = {Ixx:.6g}, Iyy = {Iyy:.6g}, "
                                           "Izz = {Izz:.6g} kg m^2, ks = {ks:.6g} N/m".format(**params)))
            raise ModelError(problems, source=self.table.name)
        return self

    def linear_realisation(self, outputs: Sequence[Response | int | str] | None = None,
                           output_names: Sequence[str] | None = None, *,
                           friction: str = "refuse") -> Realisation:
        """:meth:`realisation` with the friction contacts folded into the matrices, so the
        result is linear (no ``B_friction`` columns, no contacts); the voltage delay stays in
        ``delay``/``delayed_inputs``.

        ``outputs``: Responses, state indices or names of the plant FMU's outputs
        (``"acc1"``, ``"disp_M1_z"``, ``"acc_M2_x"``, ``"phi_z"``; docs/interfaces.md);
        default: every output of the plant FMU, in its order and with its names.
        ``friction``: ``"refuse"`` (default) raises :class:`ModelError` when the model
        has friction contacts: they make it amplitude dependent, and no linear model is
        right at every level. ``"linearise"``: the small-signal model at zero sliding
        velocity, each contact the viscous damper F_c / v_s of the tanh law's slope (a
        stuck contact: right while the sliding speed stays well below v_s).
        """
        if friction not in ("refuse", "linearise"):
            raise ValueError(f"friction must be 'refuse' or 'linearise', got {friction!r}")
        targets, names = self._named_outputs(outputs, output_names)
        r = self.realisation(targets, names)
        if not r.contact_dims:
            return r
        if friction == "refuse":
            raise ModelError([(f"effect friction ({', '.join(c.name for c, _, _ in self._contacts)})",
                               "the friction contacts make the model amplitude dependent: no "
                               "linear state space is exact; pass friction='linearise' for the "
                               "small-signal model (stuck contacts, viscous F_c/v_s each) or "
                               "remove the friction effect")], source=self.table.name)
        slopes = np.repeat(-r.contact_force / r.contact_scale, r.contact_dims)
        Kx, Ku = slopes[:, None] * r.J_x, slopes[:, None] * r.J_u
        empty = np.zeros((0,))
        return Realisation(A=r.A + r.B_friction @ Kx, B=r.B + r.B_friction @ Ku,
                           B_friction=np.zeros((r.n_states, 0)), C=r.C + r.D_friction @ Kx,
                           D=r.D + r.D_friction @ Ku, D_friction=np.zeros((r.n_outputs, 0)),
                           J_x=np.zeros((0, r.n_states)), J_u=np.zeros((0, r.n_inputs)),
                           contact_force=empty, contact_scale=empty, contact_dims=(),
                           delay=r.delay, delayed_inputs=r.delayed_inputs, ramps=r.ramps,
                           state_names=r.state_names, input_names=r.input_names,
                           output_names=r.output_names)

    def _named_outputs(self, outputs, output_names):
        """(targets for :meth:`descriptor`, names) from Responses, state indices or FMU
        output names; default every FMU output."""
        by_name = {v.name: v.output for v in plant_variables(self.table) if v.causality == "output"}
        if outputs is None:
            return list(by_name.values()), list(by_name) if output_names is None else output_names
        targets, names = [], []
        for i, out in enumerate(outputs):
            if isinstance(out, str):
                if out not in by_name:
                    raise ModelError([(f"outputs[{i}]", f"{out!r} is not an output of the plant "
                                       f"FMU (known: {', '.join(by_name)})")],
                                     source=self.table.name)
                targets.append(by_name[out])
                names.append(out)
            else:
                targets.append(out)
                names.append(f"state_{out}" if isinstance(out, (int, np.integer))
                             else f"{out.quantity}_{out.point}_{out.direction}")
        return targets, names if output_names is None else list(output_names)

    def state_space(self, outputs: Sequence[Response | int | str] | None = None,
                    output_names: Sequence[str] | None = None, *, friction: str = "refuse",
                    delay_order: int | None = None):
        """The model as a python-control ``StateSpace`` (continuous time, SI units).

        Inputs are the plant FMU's: ``v_<actuator>`` (V), ``base_<c>`` (m, rad) and
        ``base_<c>_dot`` (m/s, rad/s) for c in x, y, z, phi_x, phi_y, phi_z. The base rate
        is an independent input (the FMU's ramp hold needs both); for a physical base
        motion feed s times the position. Outputs: as :meth:`linear_realisation` (default
        every FMU output: ``acc1`` .. ``acc8`` m/s2, ``disp_M1_x`` .. m, ``acc_M1_x`` ..
        m/s2, ``x`` .. ``phi_z``), sensor filters included. States are named.
        ``friction``: see :meth:`linear_realisation`.

        ``delay_order``: a ``time_delay`` on the voltages has no finite state space.
        None (default) raises :class:`ModelError` for such a model; an order N >= 1
        puts ``control.pade(tau, N)`` in series with each voltage input (phase right
        to a few degrees while 2 pi f tau < N).

        >>> from avis.physics import TableModel, reference_table
        >>> plant = TableModel(reference_table()).state_space(["acc1", "disp_M1_z"])
        >>> plant.ninputs, plant.noutputs, plant.nstates, plant.output_labels
        (20, 2, 12, ['acc1', 'disp_M1_z'])
        """
        import control as ct  # lazily: the core the plant FMU embeds needs only numpy/scipy

        r = self.linear_realisation(outputs, output_names, friction=friction)
        A, B, C, D = r.A, r.B, r.C, r.D
        states = list(r.state_names)
        if r.delay and r.delayed_inputs:
            if delay_order is None:
                raise ModelError([("effect time_delay", f"a delay of {r.delay:g} s on the "
                                   "voltages has no finite state space; pass delay_order=N for "
                                   "a Pade approximation of order N")], source=self.table.name)
            if int(delay_order) < 1:
                raise ValueError(f"delay_order must be a positive integer, got {delay_order!r}")
            num, den = ct.pade(r.delay, int(delay_order))
            pade = ct.ss(ct.tf(num, den))
            a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in
                          (pade.A, pade.B, pade.C, pade.D))
            delayed = list(r.delayed_inputs)
            k, q, n = len(delayed), a.shape[0], A.shape[0]
            # u_delayed = C_p z + D_p u for the delayed columns; z' = A_p z + B_p u
            Ap, Bp = np.kron(np.eye(k), a), np.zeros((k * q, B.shape[1]))
            Cp = np.kron(np.eye(k), c)
            for j, col in enumerate(delayed):
                Bp[j * q:(j + 1) * q, col] = b[:, 0]
            Bd, Dd = B[:, delayed], D[:, delayed]
            Dp = np.zeros((k, B.shape[1]))
            for j, col in enumerate(delayed):
                Dp[j, col] = d[0, 0]
            B_rest, D_rest = B.copy(), D.copy()
            B_rest[:, delayed] = 0.0
            D_rest[:, delayed] = 0.0
            A = np.block([[A, Bd @ Cp], [np.zeros((k * q, n)), Ap]])
            B = np.vstack([B_rest + Bd @ Dp, Bp])
            C = np.hstack([C, Dd @ Cp])
            D = D_rest + Dd @ Dp
            states += [f"pade_{r.input_names[col]}_{i + 1}" for col in delayed for i in range(q)]
        return ct.ss(A, B, C, D, inputs=list(r.input_names), outputs=list(r.output_names),
                     states=states, name=self.table.name)

    # -- modes -----------------------------------------------------------------------------
    def modes(self) -> Modes:
        """Undamped modes from (K, M) and damped frequencies and ratios from A (one per
        conjugate pair of poles, sorted by |pole|; real poles are left out). The model is
        checked first (:meth:`check`)."""
        self.check()
        M, K = self.system.M, self.system.K
        diag = np.diag(M)
        if np.array_equal(M, np.diag(diag)):
            m_half = np.diag(1.0 / np.sqrt(diag))
            lam, vec = np.linalg.eigh(m_half @ K @ m_half)
            order = np.argsort(lam)
            lam, shapes = lam[order], m_half @ vec[:, order]
        else:
            from scipy.linalg import eigh  # generalised problem for a coupled mass matrix

            lam, shapes = eigh(K, M)
        undamped = np.sqrt(np.clip(lam, 0.0, None)) / (2 * np.pi)
        poles = np.linalg.eigvals(self.A)
        upper = poles[poles.imag > 0]
        upper = upper[np.argsort(np.abs(upper))]
        wn = np.abs(upper)
        modes = Modes(undamped, shapes, wn / (2 * np.pi), upper.imag / (2 * np.pi), -upper.real / wn)
        bad = [(f"mode {i + 1}", f"undamped frequency {v!r} Hz is not finite")
               for i, v in enumerate(modes.undamped_hz) if not np.isfinite(v)]
        bad += [(f"mode {i + 1}", f"damping ratio {v!r} is not finite")
                for i, v in enumerate(modes.damping_ratios) if not np.isfinite(v)]
        if bad:
            raise ModelError(bad, source=self.table.name)
        return modes

    # -- poles -----------------------------------------------------------------------------
    def poles(self) -> np.ndarray:
        """Eigenvalues of A (1/s), friction contacts left out (free sliding)."""
        return np.linalg.eigvals(self.A)

    def __repr__(self) -> str:
        ids = ", ".join(e.id for e, v in self.effects) or "no effects"
        return f"TableModel({self.table.name!r}: {ids})"
