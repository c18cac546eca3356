"""The lower plate as a rigid body of its own on a compliant floor."""

from __future__ import annotations

import numpy as np

from ..rigid_body import point_jacobian
from .base import Effect, ParameterSpec, Stage, register_effect

__all__ = ["BaseCompliance", "FLOOR_DIRECTIONS"]

#: Floor stiffness parameters, the coordinates (at the elastic centre) each acts on, and
#: the loss parameter of its damping (shear or compression of the supports).
FLOOR_DIRECTIONS = (("k_h", (0, 1), "beta_h"), ("k_z", (2,), "beta_v"),
                    ("k_rx", (3,), "beta_v"), ("k_ry", (4,), "beta_v"),
                    ("k_rz", (5,), "beta_h"))


@register_effect
class BaseCompliance(Effect):
    """The lower plate (base frame) is a rigid body on a compliant floor, not a given motion.

    The paper takes the lower plate's motion as given (zero in the identification
    tests). A real base frame of mass m_b stands on a floor (feet, a slab, a bench) of
    finite stiffness in every direction, and it carries the reactions of everything
    between it and the plate: the springs, the dashpots and the actuators, which sit
    between the base frame and the plate. So it moves, in translation and in rotation,
    and the plate's response per volt changes, most at low frequencies and near the
    frame's own modes on the floor.

    Model change: six coordinates, the frame's rigid-body coordinates (taken at G's
    origin like the given base motion they replace); every coupling to the lower plate
    (spring and damping matrices, the actuators' reactions, back-EMF, a reaction
    mass's tie, friction contacts) acts on them. The frame: mass m_b at its centre of
    mass, which lies below the centre of the springs by ``depth``, radii of gyration
    ``r_x``, ``r_y``, ``r_z`` about it. The floor: a stiffness in each of the six
    directions at its elastic centre, ``h_e`` below the frame's centre of mass (any
    symmetric set of supports is diagonal there: four feet at (+-A, +-B) have k_h = 4
    k_foot,h, k_rx = 4 k_foot,z B^2, ...): ``k_h`` in x and in y, ``k_z``, ``k_rx``,
    ``k_ry``, ``k_rz``; damping proportional to the stiffness, beta_h for shear (x, y,
    rotation about z) and beta_v for compression (z, rocking): a damping ratio
    beta w / 2 at w. The base inputs wd move the floor. ``m_b = 0`` turns the effect
    off; very stiff floors give the nominal model (tested), a very soft one the free
    two-body system (tested).
    """

    id = "base_compliance"
    title = "lower plate as a rigid body on a compliant floor"
    stage = Stage.BASE
    parameters = (
        # 0.5 kg is a floor: a massless frame on the floor is a softer suspension (not off)
        ParameterSpec("m_b", "kg", 0.0, (0.5, 2000.0), "mass of the base frame (0: given motion)",
                      typical=20.0, floor=True),
        *(ParameterSpec(f"r_{axis}", "m", r, (0.01, 1.0),
                        f"radius of gyration of the frame about {axis}", typical=r)
          for axis, r in (("x", 0.1), ("y", 0.12), ("z", 0.15))),
        ParameterSpec("depth", "m", 0.0, (-0.3, 0.3), "height of the springs above the frame's "
                      "centre of mass", typical=0.02),
        ParameterSpec("k_h", "N/m", 1e9, (1e3, 1e11), "floor stiffness in x and in y (each)",
                      typical=1e6),
        ParameterSpec("k_z", "N/m", 1e9, (1e3, 1e11), "floor stiffness in z", typical=1e6),
        *(ParameterSpec(f"k_r{axis}", "N m/rad", 1e8, (10.0, 1e10),
                        f"floor stiffness in rotation about {axis}", typical=3e4)
          for axis in "xyz"),
        ParameterSpec("h_e", "m", 0.0, (-0.3, 0.3), "depth of the floor's elastic centre below "
                      "the frame's centre of mass", typical=0.02),
        ParameterSpec("beta_h", "s", 0.0, (0.0, 0.02), "floor damping over stiffness in shear "
                      "(x, y, rotation about z)", typical=3e-4, dissipative=True),
        ParameterSpec("beta_v", "s", 0.0, (0.0, 0.02), "floor damping over stiffness in "
                      "compression (z, rocking)", typical=3e-4, dissipative=True),
    )
    # the frame's own mass must be there: a massless frame on a compliant floor is a
    # softer suspension, which the refitted stiffnesses absorb
    claim_groups = (("m_b",),)

    def is_off(self, values):
        return values["m_b"] == 0.0

    def implausible(self, values, table):
        floor = [name for name, _, _ in FLOOR_DIRECTIONS]
        if all(values[n] >= 0.99 * self.parameter(n).bounds[1] for n in floor):
            return ["the floor is rigid in every direction: the frame does not move"]
        return []

    def apply(self, system, table, values):
        if np.any(system.base_from_coordinates):
            raise ValueError("base_compliance can be applied only once")
        springs = np.array([table.position(p) for p in table.suspension.spring_positions])
        cm = np.array([0.0, 0.0, float(np.mean(springs[:, 2])) - values["depth"]])
        elastic = cm - np.array([0.0, 0.0, values["h_e"]])

        def at(point):  # frame coordinates at G's origin -> rigid coordinates at point
            S = np.zeros((6, 6))
            S[:3] = point_jacobian(point)
            S[3:, 3:] = np.eye(3)
            return S

        m_b = values["m_b"]
        inertia = np.diag([m_b, m_b, m_b, m_b * values["r_x"] ** 2, m_b * values["r_y"] ** 2,
                           m_b * values["r_z"] ** 2])
        Sc, Se = at(cm), at(elastic)
        Mb = Sc.T @ inertia @ Sc
        k_local, c_local = np.zeros(6), np.zeros(6)
        for name, axes, beta in FLOOR_DIRECTIONS:
            k_local[list(axes)] = values[name]
            c_local[list(axes)] = values[beta] * values[name]
        Kf = Se.T @ np.diag(k_local) @ Se
        Cf = Se.T @ np.diag(c_local) @ Se
        nq = system.n_coordinates
        Kg, Dg = system.K_ground, system.D_ground
        Kgg, Dgg = system.K_ground_self, system.D_ground_self
        R = system.actuator_ground
        s = system.with_coordinates([f"base_{c}" for c in ("x", "y", "z", "phi_x", "phi_y", "phi_z")],
                                    ["m", "m", "m", "rad", "rad", "rad"], Mb)
        K, D = s.K.copy(), s.D.copy()
        for X, G, GG, floor in ((K, Kg, Kgg, Kf), (D, Dg, Dgg, Cf)):
            X[:nq, nq:] = -G
            X[nq:, :nq] = -G.T
            X[nq:, nq:] = GG + floor
        zeros = np.zeros((nq, 6))
        P = np.vstack([system.actuator_plate, R])
        base_map = np.zeros((nq + 6, 6))
        base_map[nq:] = np.eye(6)
        return s.marked(self.id, K=K, D=D, K_ground=np.vstack([zeros, Kf]),
                        D_ground=np.vstack([zeros, Cf]), K_ground_self=Kf, D_ground_self=Cf,
                        actuator_plate=P, actuator_ground=np.zeros_like(R),
                        base_from_coordinates=base_map, base_from_ground=np.zeros((6, 6)))
