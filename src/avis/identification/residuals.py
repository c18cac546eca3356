"""Residuals of a campaign against a parametrised model, and the measurement weighting.

The fitting methods (:mod:`.fit`) minimise sums of squares of the vectors built here.
The model comes from a *model factory*: a callable that takes the fitted parameter
values (a mapping name -> SI value) and returns an object with
``frequency_response(freqs_hz, drive, response) -> complex array``, the response per
volt of the drive pattern. :func:`table_model_factory` gives the rigid-body model of
the paper; issue 5 (extra effects) plugs its own factory into the same residuals.

Weighting
---------
A point of a measured FRF H1 estimated from ``n`` Welch averages with coherence
``g2`` (the magnitude-squared coherence, as analysers and ``scipy.signal.coherence``
report it) has the normalised random error (Bendat & Piersol, eq. 9.73)

    eps = sqrt((1 - g2) / (2 n g2)),

the same in magnitude and (in radians) in phase, so the real and imaginary parts of
the error each have the standard deviation ``sigma = |H| eps`` (m/V). A perfect
point (``g2 = 1``) would get infinite weight, so ``eps`` is floored at
``relative_floor`` (default 1e-3: no FRF point is trusted to better than 0.1 %), and
``sigma`` at ``absolute_floor`` times the test's largest ``|H|`` (default 1e-6,
against antiresonances where ``|H|`` nearly vanishes).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Mapping, Protocol, Sequence

import numpy as np

from ..physics import Response, TableDescription
from ..physics.responses import response_geometry
from ..physics.rigid_body import (actuator_matrix, damping_matrix, mass_matrix,
                                  point_jacobian, stiffness_matrix)
from .campaign import Campaign, FrfTest

__all__ = [
    "FrequencyResponseModel", "ModelFactory", "RigidBodyFrf", "RigidBodyFactory", "table_model_factory",
    "MeasurementWeights", "measurement_sigma", "ResidualFunction", "residual_function",
]


class FrequencyResponseModel(Protocol):
    """What a model factory returns: responses per volt of a drive pattern."""

    def frequency_response(self, freqs_hz: Sequence[float], drive: Mapping[str, float],
                           response: Response) -> np.ndarray: ...


ModelFactory = Callable[[Mapping[str, float]], FrequencyResponseModel]


class RigidBodyFrf:
    """The rigid-body model of Eq. 3 evaluated fast for fitting.

    Gives the same numbers as :meth:`avis.physics.TableModel.frequency_response`
    (displacement, velocity or acceleration per volt, zero base motion) but solves the
    6 x 6 dynamic-stiffness system ``(K - w^2 M + j w D) q = E`` once for all actuators
    at all frequencies of a grid (one batched ``np.linalg.solve``) and reuses it for
    every test on that grid.
    """

    def __init__(self, table: TableDescription, matrices: tuple[np.ndarray, ...] | None = None,
                 output_rows: dict | None = None):
        self.table = table
        if matrices is None:
            matrices = (mass_matrix(table), stiffness_matrix(table), damping_matrix(table),
                        actuator_matrix(table))
        self.M, self.K, self.D, self.E = matrices
        self._names = table.actuator_names
        self._rows = {} if output_rows is None else output_rows
        self._cache: dict[bytes, np.ndarray] = {}

    def _receptance(self, f: np.ndarray) -> np.ndarray:
        """Generalised displacement per volt of each actuator, shape (n_f, 6, n_actuators)."""
        key = f.tobytes()
        q = self._cache.get(key)
        if q is None:
            w = 2 * np.pi * f
            Z = (self.K[None] - (w ** 2)[:, None, None] * self.M[None]
                 + 1j * w[:, None, None] * self.D[None])
            q = np.linalg.solve(Z, np.broadcast_to(self.E, (len(f),) + self.E.shape))
            self._cache[key] = q
        return q

    def _output_row(self, response: Response) -> np.ndarray:
        key = (response.point if isinstance(response.point, str) else tuple(response.point),
               response.direction if response.direction is None or isinstance(response.direction, str)
               else tuple(response.direction))
        row = self._rows.get(key)
        if row is None:
            row = self._rows[key] = _output_row(self.table, response)
        return row

    def frequency_response(self, freqs_hz: Sequence[float], drive: Mapping[str, float],
                           response: Response) -> np.ndarray:
        f = np.ascontiguousarray(freqs_hz, dtype=float)
        unknown = [k for k in drive if k not in self._names]
        if unknown:
            raise ValueError(f"unknown actuator(s) {', '.join(map(repr, unknown))} in drive "
                             f"(known: {', '.join(self._names)})")
        weights = np.array([float(drive.get(n, 0.0)) for n in self._names])
        h = self._receptance(f) @ weights @ self._output_row(response)
        jw = 2j * np.pi * f
        if response.quantity == "displacement":
            return h
        if response.quantity == "velocity":
            return jw * h
        if response.quantity == "acceleration":
            return jw ** 2 * h
        raise ValueError(f"unknown quantity {response.quantity!r}")


def _output_row(table: TableDescription, response: Response) -> np.ndarray:
    """n . T(r): the response's row on the coordinates w (as TableModel.response_row)."""
    r, n = response_geometry(table, response)
    return n @ point_jacobian(r)


class RigidBodyFactory:
    """Rigid-body models of ``table`` with some flat parameters replaced.

    Fitting evaluates the model thousands of times, and evaluating the length
    expressions of every position is most of the cost of building one. The matrices
    are linear in the parameters other than lengths (``K = ks K_s + kt K_t + kr K_r``,
    column r of ``E`` is ``e_r`` times its unit column, M and D diagonal), so the unit
    matrices and output rows are computed once per set of lengths (with the physics
    core's own functions) and combined per call. Values are not validated here
    (positivity comes from the fit's ln p); :meth:`TableDescription.with_parameters`
    validates the final table.
    """

    def __init__(self, table: TableDescription, cache_size: int = 16):
        self.table = table
        self._base = table.parameters()
        self._lengths = tuple(table.lengths)
        self._n = len(table.actuators)
        self._geometry: dict[tuple[float, ...], tuple] = {}
        self._cache_size = cache_size

    def _geometry_for(self, lengths: tuple[float, ...]):
        geo = self._geometry.get(lengths)
        if geo is None:
            t = self.table.with_parameters(dict(zip(self._lengths, lengths)))
            s = t.suspension

            def k(ks, kt, kr):
                return stiffness_matrix(replace(t, suspension=replace(s, ks=ks, kt=kt, kr=kr)))

            unit_e = actuator_matrix(replace(t, actuators=tuple(replace(a, e=1.0) for a in t.actuators)))
            geo = (t, k(1.0, 0.0, 0.0), k(0.0, 1.0, 0.0), k(0.0, 0.0, 1.0), unit_e, {})
            if len(self._geometry) >= self._cache_size:
                self._geometry.pop(next(iter(self._geometry)))
            self._geometry[lengths] = geo
        return geo

    def __call__(self, values: Mapping[str, float]) -> RigidBodyFrf:
        unknown = [k for k in values if k not in self._base]
        if unknown:
            raise ValueError(f"unknown parameter(s) {', '.join(unknown)}")
        p = {**self._base, **{k: float(v) for k, v in values.items()}}
        t, Ks, Kt, Kr, unit_e, rows = self._geometry_for(tuple(p[k] for k in self._lengths))
        M = np.diag([p["m"], p["m"], p["m"], p["Ixx"], p["Iyy"], p["Izz"]])
        K = p["ks"] * Ks + p["kt"] * Kt + p["kr"] * Kr
        D = np.diag([p[f"d{i}"] for i in range(1, 7)])
        E = unit_e * np.array([p[f"e{i}"] for i in range(1, self._n + 1)])
        return RigidBodyFrf(t, (M, K, D, E), rows)


def table_model_factory(table: TableDescription) -> ModelFactory:
    """Factory of rigid-body models: ``values`` replace the named flat parameters of
    ``table`` (see :class:`RigidBodyFactory`)."""
    return RigidBodyFactory(table)


@dataclass(frozen=True)
class MeasurementWeights:
    """Floors of the measurement standard deviation (see the module docstring)."""

    relative_floor: float = 1e-3
    absolute_floor: float = 1e-6


def measurement_sigma(test: FrfTest, weights: MeasurementWeights = MeasurementWeights()
                      ) -> tuple[np.ndarray, bool]:
    """Standard deviation (units of ``H``) of the real and of the imaginary part of each
    point, and whether it is absolute (coherence and averages known).

    Without coherence every point gets the relative floor, without averages ``n = 1``:
    the weights are then only relative and the fit scales the covariance by the
    residual variance.
    """
    mag = np.abs(test.H)
    absolute = test.coherence is not None and test.averages is not None
    if test.coherence is None:
        eps = np.zeros_like(mag)
    else:
        g2 = np.clip(np.asarray(test.coherence, dtype=float), 1e-12, 1.0)
        n = float(test.averages) if test.averages else 1.0
        eps = np.sqrt((1.0 - g2) / (2.0 * n * g2))
    eps = np.maximum(eps, weights.relative_floor)
    floor = weights.absolute_floor * (mag.max() if mag.size else 0.0)
    return np.maximum(mag * eps, max(floor, np.finfo(float).tiny)), absolute


class ResidualFunction:
    """``r(p)``: the real and imaginary parts of ``(H_model - H_meas) / sigma`` of every
    test in the band, stacked test by test (real parts then imaginary parts).

    ``p`` is the vector of the parameters ``parameter_names`` in SI units.
    ``sigma`` is the measurement standard deviation (``weighting="measurement"``) or
    one constant for all points (``weighting="none"``: the paper's Eq. 4, scaled by
    the campaign's median ``|H|`` only so that the numbers are of order one).
    """

    def __init__(self, tests: Sequence[FrfTest], model_factory: ModelFactory,
                 parameter_names: Sequence[str], sigma: Sequence[np.ndarray],
                 absolute: bool):
        self.tests = tuple(tests)
        self.model_factory = model_factory
        self.parameter_names = tuple(parameter_names)
        self.sigma = tuple(np.asarray(s, dtype=float) for s in sigma)
        self.absolute = absolute
        sizes = [2 * len(t.frequency_hz) for t in self.tests]
        self.slices = tuple(slice(a, b) for a, b in zip(np.cumsum([0] + sizes[:-1]), np.cumsum(sizes)))
        self.n_residuals = int(sum(sizes))
        self.n_evaluations = 0

    def values(self, p: np.ndarray) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.parameter_names, p)}

    def model_responses(self, p: np.ndarray) -> list[np.ndarray]:
        """The model FRF of every test at its measured frequencies."""
        model = self.model_factory(self.values(p))
        self.n_evaluations += 1
        return [model.frequency_response(t.frequency_hz, t.drive, t.response) for t in self.tests]

    def __call__(self, p: np.ndarray) -> np.ndarray:
        out = np.empty(self.n_residuals)
        for t, s, sl, h in zip(self.tests, self.sigma, self.slices, self.model_responses(p)):
            d = (h - t.H) / s
            n = len(d)
            out[sl.start:sl.start + n] = d.real
            out[sl.start + n:sl.stop] = d.imag
        return out

    def rows_of(self, test_indices: Sequence[int]) -> np.ndarray:
        """Indices of the residuals that belong to the given tests."""
        return np.concatenate([np.arange(self.slices[i].start, self.slices[i].stop)
                               for i in test_indices]) if len(test_indices) else np.array([], int)

    def jacobian(self, p: np.ndarray, relative_step: float = 1e-6) -> np.ndarray:
        """Central-difference Jacobian d r / d ln p (columns scaled by p), for the
        covariance at the optimum; the fit itself uses least_squares' own."""
        p = np.asarray(p, dtype=float)
        J = np.empty((self.n_residuals, len(p)))
        for k in range(len(p)):
            h = relative_step
            up, down = p.copy(), p.copy()
            up[k] *= np.exp(h)
            down[k] *= np.exp(-h)
            J[:, k] = (self(up) - self(down)) / (2 * h)
        return J


def residual_function(campaign: Campaign | Sequence[FrfTest], model_factory: ModelFactory,
                      parameter_names: Sequence[str], *, band: tuple[float, float] = (2.5, 20.0),
                      weighting: str = "measurement",
                      weights: MeasurementWeights = MeasurementWeights()) -> ResidualFunction:
    """The residual function of a campaign's tests restricted to ``band`` (Hz).

    ``weighting`` is ``"measurement"`` (divide by each point's standard deviation from
    coherence and averages) or ``"none"`` (the paper's unweighted Eq. 4).
    """
    tests_in = campaign.tests if isinstance(campaign, Campaign) else tuple(campaign)
    tests = [t.band(*band) for t in tests_in]
    empty = [t.id for t in tests if len(t.frequency_hz) == 0]
    if empty:
        raise ValueError(f"no frequencies in the band {band[0]:g}-{band[1]:g} Hz for test(s) "
                         f"{', '.join(empty)}")
    if weighting == "measurement":
        pairs = [measurement_sigma(t, weights) for t in tests]
        sigma = [s for s, _ in pairs]
        absolute = all(a for _, a in pairs)
    elif weighting == "none":
        scale = float(np.median(np.concatenate([np.abs(t.H) for t in tests])))
        sigma = [np.full(len(t.frequency_hz), scale) for t in tests]
        absolute = False
    else:
        raise ValueError(f"unknown weighting {weighting!r} (use 'measurement' or 'none')")
    return ResidualFunction(tests, model_factory, parameter_names, sigma, absolute)
