"""The descriptor as an affine function of the settable parameters, verified.

A native FMU rebuilds its model in C as ``X(p) = X0 + sum_j (p_j - p0_j) X_j`` over every
numeric field of the descriptor (and of the positive-definite checks). That is exact only
if the physics core's descriptor is jointly affine in the parameters the FMU lets a user
set, so :func:`affine_model` measures it instead of assuming it:

1. each parameter alone: its sensitivity ``X_j = (X(p0 + d e_j) - X0) / d`` from one
   point of its sample range, checked at a second point; a parameter whose descriptor
   fails there, changes the model's structure (sizes, contacts, delays) or is not affine
   (a length that enters the stiffness quadratically, a 1/tau) becomes *structural*:
   fixed at build time;
2. jointly: random points moving every remaining parameter at once within its sample
   range must be reproduced to ``tolerance`` relative to each field's largest entry; if
   not, pairs are tested and the parameter with the most interactions becomes structural
   (lengths first, then effect parameters), until the joint test passes;
3. an effect's off value outside its bounds (``tau = 0``) is accepted in C only if the
   affine model reproduces it too; otherwise the C code refuses it with the reason.

The physics core stays the one source of every number: this module only calls
``spec.descriptor(values)`` and finite-differences it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from avis.errors import InputError
from avis.physics.descriptor import NUMERIC_FIELDS, Descriptor

from .spec import NativeModelSpec

__all__ = ["AffineModel", "affine_model", "flatten", "TOLERANCE"]

#: relative agreement (of each field's largest entry) the affine model must reach
TOLERANCE = 1e-12


def flatten(descriptor: Descriptor) -> tuple[np.ndarray, tuple[int, ...]]:
    """Every numeric field row-major in NUMERIC_FIELDS order, and the field offsets."""
    parts = [np.asarray(getattr(descriptor, f), dtype=float).ravel() for f in NUMERIC_FIELDS]
    offsets = np.concatenate([[0], np.cumsum([p.size for p in parts])]).astype(int)
    return np.concatenate(parts), tuple(int(o) for o in offsets)


def _structure(d: Descriptor) -> tuple:
    return (tuple(sorted(d.sizes.items())), d.contact_dims, d.ramps, d.delayed_inputs)


def _compatible(base: tuple, other: tuple, other_delay: float) -> bool:
    """Same structure; a zero delay is compatible with any delayed inputs (C then runs
    no delay line, as PlantStepper does)."""
    return base[:3] == other[:3] and (base[3] == other[3] or other_delay == 0.0)


@dataclass
class AffineModel:
    """The verified affine model (see the module docstring)."""

    spec: NativeModelSpec
    nominal: Descriptor
    offsets: tuple[int, ...]                  # descriptor fields in the flat vector
    check_offsets: tuple[int, ...]            # then each check matrix
    vector0: np.ndarray                       # descriptor fields then check matrices
    settable: list[str]
    structural: dict[str, str]                # name -> why it is fixed at build time
    sensitivities: dict[str, np.ndarray]      # settable name -> d vector / d p
    off_problems: dict[str, str] = field(default_factory=dict)
    max_error: float = 0.0                    # worst relative error of the joint trials
    trials: int = 0

    @property
    def n_descriptor(self) -> int:
        return self.offsets[-1]

    def predict(self, values: Mapping[str, float]) -> np.ndarray:
        start = {v.name: v.start for v in self.spec.parameters}
        out = self.vector0.copy()
        for name, value in values.items():
            if name in self.sensitivities:
                out += (float(value) - start[name]) * self.sensitivities[name]
        return out


class _Evaluator:
    """spec.descriptor and the checks as one flat vector, with the structure key."""

    def __init__(self, spec: NativeModelSpec):
        self.spec = spec
        self.calls = 0

    def __call__(self, values: Mapping[str, float]):
        self.calls += 1
        d = self.spec.descriptor(values)
        vec, offsets = flatten(d)
        checks = [np.asarray(c.matrix(values), dtype=float).ravel() for c in self.spec.checks]
        return np.concatenate([vec, *checks]) if checks else vec, offsets, d, \
            [c.size for c in checks]


def _relative_error(pred: np.ndarray, got: np.ndarray, ref: np.ndarray,
                    bounds: Sequence[int]) -> float:
    """Largest |pred - got| per field relative to that field's largest entry."""
    worst = 0.0
    for a, b in zip(bounds[:-1], bounds[1:]):
        if a == b:
            continue
        scale = max(np.max(np.abs(got[a:b])), np.max(np.abs(ref[a:b])))
        err = np.max(np.abs(pred[a:b] - got[a:b]))
        if err == 0.0:
            continue
        worst = max(worst, err / scale if scale > 0 else np.inf)
    return worst


def affine_model(spec: NativeModelSpec, *, seed: int = 0, trials: int = 6,
                 tolerance: float = TOLERANCE) -> AffineModel:
    """Split the parameters into settable (affine, verified) and structural ones."""
    evaluate = _Evaluator(spec)
    params = spec.parameters
    start = {v.name: float(v.start) for v in params}
    vec0, offsets, nominal, check_sizes = evaluate({})
    bounds = list(offsets) + [offsets[-1] + s for s in np.cumsum(check_sizes).astype(int)]
    key0 = _structure(nominal)
    structural: dict[str, str] = {}
    sens: dict[str, np.ndarray] = {}
    probe: dict[str, float] = {}

    def attempt(values):
        try:
            vec, _, d, _ = evaluate(values)
        except (InputError, ValueError) as exc:
            return None, f"the model does not build at {values}: {exc}".splitlines()[0]
        if vec.shape != vec0.shape or not _compatible(key0, _structure(d), float(d.delay[0])):
            return None, "changes the model's structure (states, contacts or delays)"
        return vec, None

    for v in params:
        lo, hi = v.sample_range()
        p0 = start[v.name]
        pa, pb = lo + 0.3 * (hi - lo), lo + 0.85 * (hi - lo)
        if pa == p0 or pb == p0 or hi <= lo:
            pa, pb = p0 + 0.25 * (abs(p0) or 1.0), p0 + 0.6 * (abs(p0) or 1.0)
        va, why = attempt({v.name: pa})
        if va is None:
            structural[v.name] = why
            continue
        vb, why = attempt({v.name: pb})
        if vb is None:
            structural[v.name] = why
            continue
        s = (va - vec0) / (pa - p0)
        err = _relative_error(vec0 + (pb - p0) * s, vb, vec0, bounds)
        if err > tolerance:
            structural[v.name] = (f"not affine: the model at {v.name} = {pb:g} differs from the "
                                  f"straight line through {p0:g} and {pa:g} by {err:.1e} of its "
                                  "largest entry")
            continue
        sens[v.name] = s
        probe[v.name] = pa

    rng = np.random.default_rng(seed)
    candidates = [v.name for v in params if v.name in sens]
    ranges = {v.name: v.sample_range() for v in params}
    priority = {v.name: _priority(v.name, spec) for v in params}

    def joint_error(names: list[str]) -> tuple[float, int]:
        worst, done = 0.0, 0
        for _ in range(trials):
            for _attempt in range(20):
                point = {n: float(rng.uniform(*ranges[n])) for n in names}
                got, why = attempt(point)
                if got is not None:
                    break
            else:
                continue
            pred = vec0 + sum((point[n] - start[n]) * sens[n] for n in names)
            worst = max(worst, _relative_error(pred, got, vec0, bounds))
            done += 1
        return worst, done

    worst, done = joint_error(candidates) if candidates else (0.0, 0)
    while candidates and worst > tolerance:
        edges = _interactions(candidates, sens, probe, start, vec0, bounds, attempt, tolerance)
        if edges:
            degree = {n: sum(n in e for e in edges) for n in candidates}
            drop = max(candidates, key=lambda n: (degree[n], -priority[n]))
            partners = sorted({b if a == drop else a for a, b in edges if drop in (a, b)})
            structural[drop] = ("not jointly affine with " + ", ".join(partners)
                                + " (their product enters the model)")
        else:  # a higher-order interaction: give up the least important parameter
            drop = min(candidates, key=lambda n: priority[n])
            structural[drop] = "not jointly affine with the other parameters"
        candidates.remove(drop)
        sens.pop(drop)
        worst, done = joint_error(candidates) if candidates else (0.0, 0)

    off_problems: dict[str, str] = {}
    for v in params:
        if v.name not in sens or v.off_value is None or v.off_value == start[v.name]:
            continue
        got, why = attempt({v.name: v.off_value})
        if got is None:
            off_problems[v.name] = (f"{v.off_value:g} (off) {why}; rebuild with avis build "
                                    "--table to switch it off")
            continue
        err = _relative_error(vec0 + (v.off_value - start[v.name]) * sens[v.name], got, vec0,
                              bounds)
        if err > tolerance:
            off_problems[v.name] = (f"{v.off_value:g} (off) is not on the affine model "
                                    f"(error {err:.1e}); rebuild with avis build --table to "
                                    "switch it off")

    order = [v.name for v in params]
    return AffineModel(spec, nominal, offsets, tuple(bounds[len(offsets) - 1:]), vec0,
                       [n for n in order if n in sens],
                       {n: structural[n] for n in order if n in structural},
                       {n: sens[n] for n in order if n in sens}, off_problems, worst, done)


def _priority(name: str, spec: NativeModelSpec) -> int:
    """Which parameter to keep settable when two interact (higher is kept): geometry
    lengths first to go, then effect parameters, then the rest."""
    hint = spec.notes.get(f"priority:{name}")
    return int(hint) if hint is not None else 2


def _interactions(names, sens, probe, start, vec0, bounds, attempt, tolerance):
    """Pairs (a, b) whose joint perturbation is not the sum of their own."""
    edges = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            got, _ = attempt({a: probe[a], b: probe[b]})
            if got is None:
                edges.append((a, b))
                continue
            pred = vec0 + (probe[a] - start[a]) * sens[a] + (probe[b] - start[b]) * sens[b]
            if _relative_error(pred, got, vec0, bounds) > tolerance:
                edges.append((a, b))
    return edges
