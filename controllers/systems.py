"""python-control systems in avis loops: the plant as a loop sees it, controllers given as
``control.StateSpace`` / ``TransferFunction``, and state-space files for exchange.

Every loop function of :mod:`.design` and :mod:`.sampled_loop` takes

* a **plant**: an :class:`avis.physics.TableModel` (its effects included: filters,
  extra bodies, drive lags, a voltage delay; friction refused) or a continuous-time
  ``control.StateSpace`` whose signals are named as the plant FMU's
  (docs/interfaces.md): inputs ``v_<actuator>`` and, for base motion, ``base_<c>`` and
  ``base_<c>_dot``; outputs the accelerometers (``acc1`` ..) and the recorded
  displacements ``disp_<point>_<axis>``. :meth:`TableModel.state_space` makes exactly
  such a system, and :func:`save_state_space` / :func:`load_state_space` carry it in
  ``.npz`` or MATLAB ``.mat`` files;
* a **controller**: a design of :mod:`.design` or a continuous-time python-control
  system from the accelerometers to the voltages. Named inputs and outputs
  (``acc1`` .., ``v_A1`` ..) are matched by name; unnamed ones (python-control's
  ``u[i]``, ``y[i]``) are taken in the plant's order.

:func:`loop_plant` and :func:`controller_law` turn both into plain matrices; the loop
functions call them, so each accepts either form.

Examples
--------
>>> import control as ct
>>> from avis.physics import TableModel, reference_table
>>> plant = loop_plant(TableModel(reference_table()))
>>> plant.accelerometers[:2], plant.voltages[:2], plant.displacements[:2]
(('acc1', 'acc2'), ('v_A1', 'v_A2'), ('M1_x', 'M1_y'))
>>> law = controller_law(ct.append(*[ct.tf([-1.0], [1.0, 1.0])] * 8), plant)
>>> law.matrices()[0].shape
(8, 8)
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from avis.errors import ControllerFileError, DesignError, InputError
from avis.physics import COORDINATES, TableModel

from . import laws

__all__ = ["LoopPlant", "loop_plant", "ControllerLaw", "controller_law", "is_control_system",
           "zoh_to_continuous", "save_state_space", "load_state_space",
           "save_plant_state_space", "PLANT_LOOP_OUTPUTS", "load_matrices", "base_input_names",
           "tf_matrices"]

_DEFAULT_LABEL = re.compile(r"^[uyx]\[\d+\]$")
_DISPLACEMENT = re.compile(r"^disp_(?P<point>.+)_(?P<axis>[xyz])$")
BASE_INPUTS = tuple(f"base_{c}" for c in COORDINATES) + tuple(f"base_{c}_dot" for c in COORDINATES)
#: the plant outputs a loop uses, besides the accelerometers: displacements of points
PLANT_LOOP_OUTPUTS = "accelerometers and disp_<point>_<axis> of every measurement point"


def is_control_system(obj: Any) -> bool:
    """True for a python-control LTI system (StateSpace, TransferFunction, ...)."""
    return type(obj).__module__.startswith("control.") and hasattr(obj, "ninputs")


# ----------------------------------------------------------------------------- the plant
@dataclass(frozen=True)
class LoopPlant:
    """The plant of a loop, linear and continuous in time:

        x' = A x + B_voltage v~ + B_base wd + B_base_rate wd'
        a  = C_acc x + D_acc [v~, wd, wd'],    d = C_disp x + D_disp [v~, wd, wd']

    with ``v~(t) = v(t - delay)`` (the voltages reach the plant ``delay`` seconds
    late; 0 for no delay). ``a``: accelerometers (m/s2), ``d``: displacements of
    ``displacements`` (``"M1_z"``: point M1 along z, m). Inputs a system does not
    have (no base inputs) are zero columns.
    """

    A: np.ndarray
    B_voltage: np.ndarray
    B_base: np.ndarray
    B_base_rate: np.ndarray
    C_acc: np.ndarray
    D_acc: np.ndarray
    C_disp: np.ndarray
    D_disp: np.ndarray
    actuators: tuple[str, ...]
    accelerometers: tuple[str, ...]
    displacements: tuple[str, ...]
    state_names: tuple[str, ...] = ()
    delay: float = 0.0
    name: str = "plant"
    has_base: bool = True

    @property
    def voltages(self) -> tuple[str, ...]:
        return tuple(f"v_{a}" for a in self.actuators)

    @property
    def n_actuators(self) -> int:
        return len(self.actuators)

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def B(self) -> np.ndarray:
        return np.hstack([self.B_voltage, self.B_base, self.B_base_rate])

    def displacement_row(self, point: str, axis: str) -> tuple[np.ndarray, np.ndarray]:
        """(C row, D row) of the displacement of ``point`` along ``axis``."""
        key = f"{point}_{axis}"
        if key not in self.displacements:
            raise DesignError(f"the plant {self.name!r} has no displacement output of {point} "
                              f"along {axis} (it has: {', '.join(self.displacements) or 'none'}; "
                              "a python-control plant needs an output named "
                              f"disp_{point}_{axis})")
        i = self.displacements.index(key)
        return self.C_disp[i], self.D_disp[i]

    def with_pade(self, order: int = 6) -> LoopPlant:
        """The plant with its voltage delay replaced by ``control.pade(delay, order)``
        in series with each voltage (itself when there is no delay): for continuous-time
        poles and margins, which a pure delay does not allow as a finite state space."""
        if not self.delay:
            return self
        import control as ct

        num, den = ct.pade(self.delay, int(order))
        p = ct.ss(ct.tf(num, den))
        a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (p.A, p.B, p.C, p.D))
        nv, q, n = self.n_actuators, a.shape[0], self.n_states
        Ap, Bp, Cp, Dp = (np.kron(np.eye(nv), m) for m in (a, b, c, d))
        A = np.block([[self.A, self.B_voltage @ Cp], [np.zeros((nv * q, n)), Ap]])
        zeros = np.zeros((nv * q, 6))

        def rows(C, D):
            return np.hstack([C, D[:, :nv] @ Cp]), np.hstack([D[:, :nv] @ Dp, D[:, nv:]])

        C_acc, D_acc = rows(self.C_acc, self.D_acc)
        C_disp, D_disp = rows(self.C_disp, self.D_disp)
        states = tuple(self.state_names) + tuple(f"pade_{v}_{i + 1}" for v in self.voltages
                                                 for i in range(q))
        return replace(self, A=A, B_voltage=np.vstack([self.B_voltage @ Dp, Bp]),
                       B_base=np.vstack([self.B_base, zeros]),
                       B_base_rate=np.vstack([self.B_base_rate, zeros]), C_acc=C_acc,
                       D_acc=D_acc, C_disp=C_disp, D_disp=D_disp, state_names=states, delay=0.0)


def loop_plant(plant, *, friction: str = "refuse") -> LoopPlant:
    """A :class:`LoopPlant` from a :class:`TableModel` (every effect but friction,
    which is refused unless ``friction="linearise"``), a python-control ``StateSpace``
    named as the plant FMU (see the module docstring) or a :class:`LoopPlant`."""
    if isinstance(plant, LoopPlant):
        return plant
    if isinstance(plant, TableModel):
        return _from_model(plant, friction)
    if is_control_system(plant):
        return _from_system(plant)
    raise DesignError(f"the plant must be an avis.physics.TableModel or a python-control "
                      f"StateSpace named as the plant FMU; got {type(plant).__name__}")


def _from_model(model: TableModel, friction: str) -> LoopPlant:
    table = model.table
    points = [f"{p}_{axis}" for p in table.point_names for axis in "xyz"]
    outputs = list(table.accelerometer_names) + [f"disp_{p}" for p in points]
    try:
        r = model.linear_realisation(outputs, friction=friction)
    except InputError as exc:
        raise DesignError(f"plant model of table {table.name!r}: {exc}") from None
    na, nv = len(table.accelerometer_names), model.n_actuators
    if r.ramps != tuple((nv + i, nv + 6 + i) for i in range(6)):
        raise DesignError("unexpected input layout of the table model (voltages, base, rates)")
    return LoopPlant(A=r.A, B_voltage=r.B[:, :nv], B_base=r.B[:, nv:nv + 6],
                     B_base_rate=r.B[:, nv + 6:nv + 12], C_acc=r.C[:na], D_acc=r.D[:na],
                     C_disp=r.C[na:], D_disp=r.D[na:], actuators=tuple(table.actuator_names),
                     accelerometers=tuple(table.accelerometer_names), displacements=tuple(points),
                     state_names=tuple(r.state_names),
                     delay=float(r.delay) if r.delayed_inputs else 0.0, name=table.name)


def _from_system(system) -> LoopPlant:
    import control as ct

    name = getattr(system, "name", None) or "plant"
    if system.isdtime(strict=True):
        raise DesignError(f"plant {name!r} is discrete-time (dt = {system.dt}); the loop "
                          "functions need the continuous plant (they discretise it exactly "
                          "for the master's step)")
    ss = ct.ss(system)
    inputs, outputs = list(ss.input_labels), list(ss.output_labels)
    voltages = [n for n in inputs if n.startswith("v_")]
    accelerometers = [n for n in outputs if not n.startswith("disp_") and not n.startswith("acc_")
                      and not _DEFAULT_LABEL.match(n) and n not in COORDINATES]
    displacements = [n for n in outputs if _DISPLACEMENT.match(n)]
    problems = []
    if not voltages:
        problems.append(f"no input named v_<actuator> (inputs: {', '.join(inputs)})")
    if not accelerometers:
        problems.append(f"no accelerometer output (outputs: {', '.join(outputs)})")
    if problems:
        raise DesignError(f"plant {name!r}: " + "; ".join(problems) + ". Name the signals as the "
                          "plant FMU does (docs/interfaces.md), e.g. "
                          "TableModel(table).state_space()")
    A, B, C, D = (np.asarray(m, dtype=float) for m in (ss.A, ss.B, ss.C, ss.D))

    def columns(names):
        out = np.zeros((B.shape[0], len(names))), np.zeros((C.shape[0], len(names)))
        for j, n in enumerate(names):
            if n in inputs:
                out[0][:, j], out[1][:, j] = B[:, inputs.index(n)], D[:, inputs.index(n)]
        return out

    Bv, Dv = columns(voltages)
    Bb, Db = columns(BASE_INPUTS[:6])
    Br, Dr = columns(BASE_INPUTS[6:])
    Dall = np.hstack([Dv, Db, Dr])
    ia = [outputs.index(n) for n in accelerometers]
    idisp = [outputs.index(n) for n in displacements]
    return LoopPlant(A=A, B_voltage=Bv, B_base=Bb, B_base_rate=Br, C_acc=C[ia], D_acc=Dall[ia],
                     C_disp=C[idisp], D_disp=Dall[idisp],
                     actuators=tuple(v[2:] for v in voltages), accelerometers=tuple(accelerometers),
                     displacements=tuple(n[5:] for n in displacements),
                     state_names=tuple(ss.state_labels), name=name,
                     has_base=any(n in inputs for n in BASE_INPUTS))


# ----------------------------------------------------------------------------- controllers
@dataclass(frozen=True)
class ControllerLaw:
    """A continuous LTI controller ``xc' = Ac xc + Bc a, v = Cc xc + Dc a`` in a plant's
    accelerometer and voltage order (what the loop functions use)."""

    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    name: str = "controller"
    source: str = field(default="design", compare=False)

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.Ac, self.Bc, self.Cc, self.Dc


def controller_law(controller, plant: LoopPlant | None = None) -> ControllerLaw:
    """The controller as a :class:`ControllerLaw` ordered for ``plant``.

    ``controller``: an object with ``matrices()`` and ``name`` (the designs of
    :mod:`.design`; taken in the plant's order), or a continuous-time python-control
    system (StateSpace or TransferFunction; a MIMO transfer function is realised entry
    by entry, without slycot). Raises :class:`DesignError` for a discrete-time system,
    wrong sizes or names that do not match, with a hint for a 1x1 law.
    """
    if isinstance(controller, ControllerLaw):
        law = controller
    elif is_control_system(controller):
        law = _law_from_system(controller, plant)
    elif hasattr(controller, "matrices"):
        Ac, Bc, Cc, Dc = (np.atleast_2d(np.asarray(m, dtype=float)) for m in controller.matrices())
        law = ControllerLaw(Ac.reshape(Ac.shape[0], -1) if Ac.size else np.zeros((0, 0)),
                            Bc.reshape(Ac.shape[0], -1) if Ac.size else np.zeros((0, Dc.shape[1])),
                            Cc.reshape(Dc.shape[0], -1) if Ac.size else np.zeros((Dc.shape[0], 0)),
                            Dc, getattr(controller, "name", "controller"))
    else:
        raise DesignError(f"a controller must be an avis design (with matrices()) or a "
                          f"python-control system; got {type(controller).__name__}")
    if plant is not None:
        n_acc, n_act = len(plant.accelerometers), plant.n_actuators
        if law.Bc.shape[1] != n_acc or law.Dc.shape != (n_act, n_acc) or law.Cc.shape[0] != n_act:
            raise DesignError(
                f"controller {law.name!r} has {law.Dc.shape[1]} inputs and {law.Dc.shape[0]} "
                f"outputs; the plant has {n_acc} accelerometers ({', '.join(plant.accelerometers)}) "
                f"and {n_act} actuators ({', '.join(plant.voltages)})"
                + (_ONE_CHANNEL_HINT if law.Dc.shape == (1, 1) else ""))
    return law


_ONE_CHANNEL_HINT = (". A 1x1 law is one channel: for a decentralised controller (each actuator "
                     "driven from its own accelerometer) put one copy per actuator on the "
                     "diagonal, control.append(*[law] * 8), which maps acc1 .. acc8 to "
                     "v_A1 .. v_A8 in order")

_DISCRETE_HINT = ("neither python-control (it has control.sample_system / c2d, continuous to "
                  "discrete only) nor scipy (scipy.signal.cont2discrete) converts back; for a "
                  "zero-order-hold discretisation avis.controllers.systems.zoh_to_continuous "
                  "inverts it exactly (matrix logarithm), or design in continuous time")


def _law_from_system(system, plant: LoopPlant | None) -> ControllerLaw:
    import control as ct

    name = getattr(system, "name", None) or "controller"
    if system.isdtime(strict=True):
        raise DesignError(f"controller {name!r} is discrete-time (dt = {system.dt}); the loop "
                          "needs its continuous-time law (the controller FMU and the sampled "
                          f"loop discretise it exactly for the step); {_DISCRETE_HINT}")
    if isinstance(system, ct.TransferFunction) and (system.ninputs > 1 or system.noutputs > 1):
        A, B, C, D = tf_matrices(system)
    else:
        ss = ct.ss(system)
        A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (ss.A, ss.B, ss.C, ss.D))
        if ss.nstates == 0:
            A, B, C = np.zeros((0, 0)), np.zeros((0, ss.ninputs)), np.zeros((ss.noutputs, 0))
    inputs, outputs = list(system.input_labels), list(system.output_labels)
    if plant is not None and not all(_DEFAULT_LABEL.match(n) for n in inputs + outputs):
        problems = []
        missing_in = [n for n in plant.accelerometers if n not in inputs]
        missing_out = [n for n in plant.voltages if n not in outputs]
        if missing_in:
            problems.append(f"inputs {', '.join(inputs)} lack {', '.join(missing_in)}")
        if missing_out:
            problems.append(f"outputs {', '.join(outputs)} lack {', '.join(missing_out)}")
        if problems:
            raise DesignError(f"controller {name!r}: " + "; ".join(problems) + " (named signals "
                              "are matched by name: the accelerometers in, the voltages out)"
                              + (_ONE_CHANNEL_HINT if D.shape == (1, 1) else ""))
        col = [inputs.index(n) for n in plant.accelerometers]
        row = [outputs.index(n) for n in plant.voltages]
        B, C, D = B[:, col], C[row, :], D[np.ix_(row, col)]
    return ControllerLaw(A, B, C, D, name, "python-control")


def tf_matrices(system):
    """(A, B, C, D) of a MIMO python-control TransferFunction, realised without slycot
    entry by entry: each G_ij by ``control.ss``, the realisations put block-diagonally,
    input j feeding the blocks of column j and output i summing the blocks of row i
    (exact, not minimal: the states are the sum of the entries' orders)."""
    import control as ct

    blocks = []
    for i in range(system.noutputs):
        for j in range(system.ninputs):
            blocks.append((i, j, ct.ss(ct.tf(system.num[i][j], system.den[i][j]))))
    n = sum(b.nstates for _, _, b in blocks)
    p, m = system.noutputs, system.ninputs
    A, B, C, D = np.zeros((n, n)), np.zeros((n, m)), np.zeros((p, n)), np.zeros((p, m))
    k = 0
    for i, j, s in blocks:
        q = s.nstates
        A[k:k + q, k:k + q] = s.A
        B[k:k + q, j] = np.asarray(s.B).ravel()
        C[i, k:k + q] = np.asarray(s.C).ravel()
        D[i, j] = float(np.asarray(s.D).ravel()[0])
        k += q
    return A, B, C, D


def zoh_to_continuous(system):
    """The continuous-time system whose zero-order-hold discretisation is ``system``
    (the inverse of ``control.sample_system(sys, dt, "zoh")``; python-control and scipy
    convert only the other way).

    ``A = logm(Ad) / dt``, ``B = A (Ad - I)^-1 Bd`` (``Bd = int_0^dt e^{A s} ds B``),
    C and D unchanged. Needs ``Ad`` without eigenvalues on the closed negative real
    axis (no continuous equivalent exists then) and ``Ad - I`` invertible (no pole at
    z = 1, i.e. no integrator); :class:`DesignError` otherwise.

    >>> import control as ct
    >>> sysd = ct.sample_system(ct.ss(ct.tf([2.0], [1.0, 3.0])), 0.01)
    >>> sysc = zoh_to_continuous(sysd)
    >>> round(float(sysc.A[0, 0]), 9), sysc.dt
    (-3.0, 0)
    """
    import control as ct
    from scipy.linalg import logm

    if not system.isdtime(strict=True):
        raise DesignError("zoh_to_continuous needs a discrete-time system (dt > 0)")
    ss = ct.ss(system)
    dt = float(ss.dt) if ss.dt is not True else None
    if dt is None:
        raise DesignError("the system's sample time is unspecified (dt=True); give dt in s")
    Ad, Bd = np.asarray(ss.A, dtype=float), np.asarray(ss.B, dtype=float)
    n = Ad.shape[0]
    if n:
        lam = np.linalg.eigvals(Ad)
        bad = lam[(np.abs(lam.imag) < 1e-12) & (lam.real <= 0)]
        if bad.size:
            raise DesignError(f"Ad has the eigenvalue(s) {', '.join(f'{float(v.real):.6g}' for v in bad)}"
                              " on the negative real axis: no continuous system has this "
                              "zero-order-hold discretisation")
        if np.min(np.abs(lam - 1.0)) < 1e-12:
            raise DesignError("Ad has an eigenvalue at z = 1 (an integrator); B cannot be "
                              "recovered from Bd this way")
        A = np.real_if_close(logm(Ad), tol=1e6) / dt
        if np.iscomplexobj(A):
            raise DesignError("logm(Ad) is not real: no real continuous equivalent")
        B = A @ np.linalg.solve(Ad - np.eye(n), Bd)
    else:
        A, B = np.zeros((0, 0)), np.zeros((0, Bd.shape[1]))
    return ct.ss(A, B, ss.C, ss.D, inputs=list(ss.input_labels), outputs=list(ss.output_labels),
                 name=ss.name)


# ----------------------------------------------------------------------------- files
def save_state_space(system, path: str | Path) -> Path:
    """Write a python-control system as ``.npz`` or MATLAB ``.mat``: arrays ``A, B, C, D``,
    ``dt`` (0: continuous) and the signal names ``input_names``, ``output_names``,
    ``state_names`` (a controller file of this form is what ``avis build-controller
    --kind lti --matrices`` reads). Returns the path."""
    import control as ct

    path = Path(path)
    ss = ct.ss(system)
    arrays = {"A": np.asarray(ss.A, dtype=float), "B": np.asarray(ss.B, dtype=float),
              "C": np.asarray(ss.C, dtype=float), "D": np.asarray(ss.D, dtype=float),
              "dt": np.array(0.0 if not ss.isdtime(strict=True) else float(ss.dt)),
              "input_names": np.array(list(ss.input_labels)),
              "output_names": np.array(list(ss.output_labels)),
              "state_names": np.array(list(ss.state_labels))}
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".npz":
        np.savez(path, **arrays)
    elif path.suffix == ".mat":
        from scipy.io import savemat

        # MATLAB char matrices pad names with blanks; cell arrays keep them exact
        cells = {k: np.array(list(v), dtype=object) for k, v in arrays.items() if k.endswith("names")}
        savemat(path, {**{k: v for k, v in arrays.items() if not k.endswith("names")}, **cells})
    else:
        raise InputError(f"{path}: write .npz or .mat (got {path.suffix or 'no suffix'!r})")
    return path


def load_state_space(path: str | Path):
    """Read a file written by :func:`save_state_space` (or any .npz / .mat with A, B, C, D;
    names optional) as a python-control ``StateSpace``."""
    import control as ct

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as data:
            raw = {k: data[k] for k in data.files}
    elif path.suffix == ".mat":
        from scipy.io import loadmat

        raw = {k: v for k, v in loadmat(path).items() if not k.startswith("__")}
    else:
        raise InputError(f"{path}: read .npz or .mat (got {path.suffix or 'no suffix'!r})")
    missing = [k for k in "ABCD" if k not in raw]
    if missing:
        raise InputError(f"{path}: missing {', '.join(missing)} (found {', '.join(sorted(raw))})")
    A, B, C, D = (np.atleast_2d(np.asarray(raw[k], dtype=float)) for k in "ABCD")
    if A.size == 0:
        A = np.zeros((0, 0))
    names = {}
    for key in ("input_names", "output_names", "state_names"):
        if key in raw:
            names[key] = [str(np.asarray(v).ravel()[0]) if np.asarray(v).size else ""
                          for v in np.asarray(raw[key]).ravel()] if raw[key].dtype == object \
                else [str(v).strip() for v in np.asarray(raw[key]).ravel()]
    dt = float(np.asarray(raw.get("dt", 0.0)).ravel()[0]) if "dt" in raw else 0.0
    try:
        return ct.ss(A, B, C, D, dt if dt > 0 else 0, inputs=names.get("input_names"),
                     outputs=names.get("output_names"), states=names.get("state_names"),
                     name=path.stem)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from None


def save_plant_state_space(model: TableModel, path: str | Path,
                           outputs: Sequence[str] | None = None, *, friction: str = "refuse",
                           delay_order: int | None = 6) -> Path:
    """The plant state space of ``model`` (:meth:`TableModel.state_space`, default every
    output of the plant FMU; a voltage delay as a Pade approximation of ``delay_order``)
    written by :func:`save_state_space`. Returns the path."""
    return save_state_space(model.state_space(outputs, friction=friction, delay_order=delay_order),
                            path)


def load_matrices(path: str | Path) -> tuple[laws.Matrices, list[str] | None, list[str] | None]:
    """(A, B, C, D) and optional input/output names from an .npz or .mat file.

    Raises :class:`ControllerFileError` naming the file and every missing field, or
    the misshaped one.
    """
    path = Path(path)
    if not path.is_file():
        raise ControllerFileError(f"{path}: no such file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npz":
            with np.load(path, allow_pickle=False) as npz:
                raw = {k: npz[k] for k in npz.files}
        elif suffix == ".mat":
            from scipy.io import loadmat

            raw = {k: v for k, v in loadmat(path).items() if not k.startswith("__")}
        else:
            raise ControllerFileError(f"{path}: unknown file type {suffix!r}; give an .npz "
                                      "(arrays A, B, C, D) or a MATLAB .mat file")
    except ControllerFileError:
        raise
    except Exception as exc:  # noqa: BLE001 - any reader failure means a bad file
        raise ControllerFileError(f"{path}: cannot be read as {suffix[1:]}: {exc}") from None
    missing = [k for k in "ABCD" if k not in raw]
    if missing:
        raise ControllerFileError(f"{path}: missing field(s) {', '.join(missing)} "
                                  f"(found: {', '.join(sorted(raw)) or 'nothing'}); "
                                  "a controller file holds A, B, C and D")
    try:
        matrices = tuple(np.atleast_2d(np.asarray(raw[k], dtype=float)) for k in "ABCD")
    except (TypeError, ValueError) as exc:
        raise ControllerFileError(f"{path}: A, B, C, D must be numeric arrays: {exc}") from None
    try:
        matrices = laws.lti_matrices(*matrices)
    except laws.LawError as exc:
        raise ControllerFileError(f"{path}: {exc}") from None
    names = []
    for key, count in (("input_names", matrices[3].shape[1]),
                       ("output_names", matrices[3].shape[0])):
        value = raw.get(key)
        if value is None:
            names.append(None)
            continue
        value = [str(v).strip() for v in np.asarray(value).ravel()]
        if len(value) != count:
            raise ControllerFileError(f"{path}: {key} has {len(value)} names, D has {count} "
                                      f"{'columns' if key == 'input_names' else 'rows'}")
        names.append(value)
    return matrices, names[0], names[1]


def base_input_names() -> list[str]:
    """The plant's base inputs: the six coordinates, then their rates."""
    return [f"base_{c}" for c in COORDINATES] + [f"base_{c}_dot" for c in COORDINATES]
