"""Effects on the signal path: sensor high-pass, actuator lag, pure time delay."""

from __future__ import annotations


import numpy as np

from .base import Effect, OptionSpec, ParameterSpec, Stage, register_effect
from .system import OutputFilter

__all__ = ["SensorHighpass", "ActuatorLag", "TimeDelay", "highpass_realisation",
           "first_order_highpass_realisation"]


def highpass_realisation(f_hp: float, zeta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(a, b, c, d) of H(s) = s^2 / (s^2 + 2 zeta w s + w^2), w = 2 pi f_hp:
    H = 1 - (2 zeta w s + w^2) / (s^2 + 2 zeta w s + w^2), controllable canonical form."""
    w = 2 * np.pi * f_hp
    a = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
    b = np.array([0.0, 1.0])
    c = np.array([-w * w, -2 * zeta * w])
    return a, b, c, 1.0


def first_order_highpass_realisation(f_hp: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(a, b, c, d) of H(s) = s / (s + w) = 1 - w / (s + w), w = 2 pi f_hp."""
    w = 2 * np.pi * f_hp
    return np.array([[-w]]), np.array([1.0]), np.array([-w]), 1.0


def _sensor_selector(which: str):
    def applies(response, table) -> bool:
        built_in = isinstance(response.point, str) and response.point in table.accelerometer_names
        return which == "all" or (which == "built_in") == built_in
    return applies


@register_effect
class SensorHighpass(Effect):
    """Low-frequency roll-off of the accelerometer and its signal conditioner.

    A piezoelectric accelerometer with a charge amplifier (the paper's B&K 4381 and the
    conditioner that integrates acceleration to displacement) does not pass DC. A
    conditioner's AC coupling is one RC stage, a first-order high-pass s / (s + w)
    (magnitude falling as f below the corner, phase lead up to 90 degrees); a
    conditioner with a second-order input filter, or an RC stage and the transducer's
    own time constant at one corner, gives s^2 / (s^2 + 2 zeta w s + w^2) (falling as
    f^2, lead up to 180 degrees). The paper blames its low-frequency misfit on this and
    on ground motion (section 3.2).

    Model change: every measured response (built-in accelerometers and the external
    accelerometer at measurement points, in whatever quantity the conditioner
    delivers) is multiplied by H(s), w = 2 pi f_hp, of the chosen ``order``. The plant
    FMU's sensor outputs carry one or two filter states each; its rigid-body
    coordinate outputs (``x`` .. ``phi_z``) are not sensors and are not filtered.
    """

    id = "sensor_highpass"
    title = "accelerometer and signal-conditioner low-frequency roll-off"
    stage = Stage.SIGNAL
    parameters = (
        ParameterSpec("f_hp", "Hz", 0.0, (0.02, 20.0), "corner frequency of the high-pass "
                      "(0: no roll-off)", typical=1.0),
        ParameterSpec("zeta_hp", "1", 0.7071067811865476, (0.2, 2.0),
                      "damping ratio of the second-order high-pass (1/sqrt 2: Butterworth; "
                      "unused at order 1)", typical=0.707),
    )
    options = (OptionSpec("sensors", "all", "which sensors roll off: all, built_in "
                          "(the table's accelerometers) or external (measurement points)",
                          ("all", "built_in", "external")),
               OptionSpec("order", "2", "1: s / (s + w) (one RC stage); 2: s^2 / (s^2 + "
                          "2 zeta w s + w^2)", ("1", "2")))
    claim_groups = (("f_hp",),)
    time_domain = "one or two filter states per sensor output in the FMU's state space (exact)"

    def fitted_parameters(self, options=None):
        if (options or {}).get("order", "2") == "1":
            return (self.parameters[0],)
        return self.parameters

    def is_off(self, values) -> bool:
        return values["f_hp"] == 0.0

    #: The least damping ratio of a second-order roll-off of this chain: RC stages in
    #: cascade give 1 or more (two at one corner: critically damped), an active
    #: Butterworth input filter 0.707, a Bessel 0.87; below 0.5 the roll-off peaks by
    #: more than 1.25 dB, which no accelerometer conditioner is built to do.
    LEAST_DAMPING = 0.5

    def implausible(self, values, table):
        zeta = float(values.get("zeta_hp", 1.0))   # not fitted at order 1
        if str(values.get("order", "2")) == "1" or zeta >= self.LEAST_DAMPING:
            return []
        peak_db = 20 * np.log10(1.0 / (2 * zeta * np.sqrt(1 - zeta ** 2)))
        return [f"a second-order roll-off with damping ratio {zeta:.3g} peaks by "
                f"{peak_db:.1f} dB near {float(values['f_hp']):.3g} Hz: an accelerometer's "
                "conditioner does not (RC stages: 1 or more, Butterworth 0.707, Bessel "
                f"0.87; below {self.LEAST_DAMPING} over 1.25 dB); a roll-off that peaks is "
                "a resonance in the drive path (a reaction mass on every actuator) or a "
                "sensor outside this effect (a geophone's)"]

    def apply(self, system, table, values):
        if values["order"] == "1":
            a, b, c, d = first_order_highpass_realisation(values["f_hp"])
        else:
            a, b, c, d = highpass_realisation(values["f_hp"], values["zeta_hp"])
        f = OutputFilter("highpass", a, b, c, d, _sensor_selector(values["sensors"]))
        return system.marked(self.id, output_filters=system.output_filters + (f,))


#: The coils a per-coil lag has a time constant for (``tau_1`` .. ``tau_8``: the
#: actuators in the table's order); the reference table has eight.
MAX_LAGGED_COILS = 8


@register_effect
class ActuatorLag(Effect):
    """First-order lag between voltage and force.

    With voltage drive the coil current follows the voltage through the coil's L/R
    time constant, and the power amplifier has a finite bandwidth; both appear as a
    first-order lag tau on each actuator's force, F_r = e_r v_r / (1 + s tau): a
    magnitude loss and a phase lag growing with frequency (-45 degrees at
    1 / (2 pi tau)). Coils and amplifier channels of one table differ by their
    tolerances (a tenth is usual), so ``coils = "each"`` gives every actuator its own
    time constant ``tau_1`` .. ``tau_8`` (in the table's order; 0: no lag on that one).

    Model change: one drive state per lagged actuator, z' = (v - z) / tau, force e_r z_r.
    """

    id = "actuator_lag"
    title = "coil inductance / amplifier bandwidth (first-order lag)"
    stage = Stage.DRIVE
    parameters = (ParameterSpec("tau", "s", 0.0, (1e-5, 0.05), "time constant of the lag "
                                "(0: none)", typical=1e-3),
                  *(ParameterSpec(f"tau_{k}", "s", 0.0, (1e-5, 0.05),
                                  f"time constant of the lag of the table's actuator {k} "
                                  "(coils = each; 0: none)", typical=1e-3)
                    for k in range(1, MAX_LAGGED_COILS + 1)))
    options = (OptionSpec("coils", "shared", "shared: one time constant for every actuator; "
                          "each: one per actuator (tau_1 .. tau_8)", ("shared", "each")),)

    def fitted_parameters(self, options=None):
        if (options or {}).get("coils", "shared") == "each":
            return self.parameters[1:]
        return self.parameters[:1]

    def is_off(self, values) -> bool:
        return all(float(values[p.name]) == 0.0 for p in self.fitted_parameters(values))

    def check_table(self, table, values):
        n = len(table.actuators)
        if values.get("coils") == "each" and n > MAX_LAGGED_COILS:
            return [("coils", f"a lag per coil covers {MAX_LAGGED_COILS} actuators; the "
                              f"table has {n}")]
        return []

    def time_constants(self, values, n_actuators: int) -> np.ndarray:
        """Each actuator's tau (s), in the table's order."""
        if values.get("coils", "shared") == "each":
            return np.array([float(values[f"tau_{k + 1}"]) for k in range(n_actuators)])
        return np.full(n_actuators, float(values["tau"]))

    def apply(self, system, table, values):
        nv, nz = system.n_actuators, system.n_drive_states
        tau = self.time_constants(values, nv)
        lagged = np.flatnonzero(tau > 0.0)
        other = np.flatnonzero(tau <= 0.0)
        nl, t = len(lagged), tau[lagged]
        # New states z_new' = (u_old - z_new) / tau with u_old = C z + D v for the lagged
        # actuators; u_new = z_new there and u_old elsewhere.
        A = np.zeros((nz + nl, nz + nl))
        A[:nz, :nz] = system.drive_A
        A[nz:, :nz] = system.drive_C[lagged] / t[:, None]
        A[nz:, nz:] = -np.diag(1.0 / t)
        B = np.vstack([system.drive_B, system.drive_D[lagged] / t[:, None]])
        C = np.zeros((nv, nz + nl))
        C[other, :nz] = system.drive_C[other]
        C[lagged, nz + np.arange(nl)] = 1.0
        D = np.zeros((nv, nv))
        D[other] = system.drive_D[other]
        names = tuple(f"lag_{table.actuator_names[i]}" for i in lagged)
        return system.marked(self.id, drive_A=A, drive_B=B, drive_C=C, drive_D=D,
                             drive_states=system.drive_states + names)


@register_effect
class TimeDelay(Effect):
    """Pure time delay on the drive.

    Digital signal generation, anti-alias filters and converters delay the voltage
    that reaches the actuators relative to the one the analyser records: the
    magnitude is unchanged and the phase falls linearly, -360 f tau degrees.

    Model change: the frequency response is multiplied by e^{-s tau}. Time domain
    (plant FMU): a delay line on the voltage inputs. The voltages are held over each
    step, so the delayed input is a staircase shifted by tau; the FMU splits a step at
    the shifted switching instants and advances the exact discretisation over each
    piece, which is exact for any tau (not only multiples of the step).
    """

    id = "time_delay"
    title = "pure delay on the drive"
    stage = Stage.SIGNAL
    parameters = (ParameterSpec("tau", "s", 0.0, (1e-5, 0.02), "delay (0: none)",
                                typical=5e-4),)
    time_domain = "delay line on the voltage inputs inside the FMU, exact for any tau"

    def apply(self, system, table, values):
        return system.marked(self.id, voltage_delay=system.voltage_delay + values["tau"])
