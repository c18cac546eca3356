"""Where the master applies external inputs at t0, on a simple loop derived by hand.

Loop: the low-pass plant (``y <- a y + c u``, a = exp(-h/tau), c = (1 - a) gain, y0 = 0) and
a proportional controller that also evaluates its law when initialisation ends
(``u = k (r - y)``, tests/fmu_toys.py ``avis_toy_gain_init``); the reference ``r`` is an
external input, 1 from t0 on. Jacobi: ``y_{n+1} = a y_n + c u_n``, ``u_{n+1} = k (1 - y_n)``.

* ``inputs_at_start="after-outputs"`` (default): the outputs at t0 are read after
  initialisation with the start values (r = 0, y = 0), so ``u_0 = 0``;
* ``"before-outputs"`` (OMSimulator's and fmusim's order): r = 1 is set in initialisation
  mode, so ``u_0 = k``.

Everything after t0 follows the same recursion, from a different ``u_0``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from avis.harness.master import run
from avis.harness.system import Component, Connection, ExternalInput, System

from fmu_toys import build_toy

H, TAU, GAIN, K, N = 1e-3, 0.004, 2.0, 0.8, 200
A = math.exp(-H / TAU)
C = (1.0 - A) * GAIN


def expected(u0: float) -> tuple[np.ndarray, np.ndarray]:
    y, u = np.zeros(N + 1), np.zeros(N + 1)
    u[0] = u0
    for n in range(N):
        y[n + 1] = A * y[n] + C * u[n]
        u[n + 1] = K * (1.0 - y[n])
    return y, u


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    folder = tmp_path_factory.mktemp("start_toys")
    plant = build_toy("avis_toy_lowpass", folder)
    controller = build_toy("avis_toy_gain_init", folder)
    return System(
        [Component("plant", plant, {"tau": TAU, "gain": GAIN, "y0": 0.0}),
         Component("controller", controller, {"k": K})],
        [Connection("plant.y", "controller.y"), Connection("controller.u", "plant.u")],
        external_inputs=[ExternalInput("controller.r", np.ones(N + 1))])


@pytest.mark.parametrize("order, u0", [("after-outputs", 0.0), ("before-outputs", K)])
def test_the_two_orders_follow_their_hand_derived_sequences(loop, order, u0):
    result = run(loop, N * H, H, record=["plant.y", "controller.u"], inputs_at_start=order)
    y, u = expected(u0)
    np.testing.assert_allclose(result["plant.y"], y, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(result["controller.u"], u, rtol=1e-12, atol=1e-15)
    assert result.metadata["inputs_at_start"] == order


def test_the_orders_differ_by_the_first_control_value(loop):
    after = run(loop, N * H, H, record=["plant.y"])
    before = run(loop, N * H, H, record=["plant.y"], inputs_at_start="before-outputs")
    difference = before["plant.y"] - after["plant.y"]
    assert difference[0] == 0.0
    assert difference[1] == pytest.approx(C * K, rel=1e-12)  # y_1 = a y_0 + c u_0
    assert np.max(np.abs(difference)) > 0.05 * np.max(np.abs(before["plant.y"]))
