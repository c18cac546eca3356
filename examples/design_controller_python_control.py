"""Design a controller in python-control on the avis plant and exchange it as a file and an
FMU: decentralised sky-hook damping (each actuator from its own accelerometer), checked
continuous and sampled, written as controller.npz / .mat, built into a controller FMU,
checked against the contract and co-simulated. docs/howto/controller-python-control.md
explains each step.

    python examples/design_controller_python_control.py [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="folder for the files")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="avis_example_"))
    out.mkdir(parents=True, exist_ok=True)

    import control as ct

    from avis.controllers.build import build_controller_fmu
    from avis.controllers.contract import check_controller_fmu, error_count
    from avis.controllers.design import (closed_loop_transmissibility, passive_design,
                                         stability_report)
    from avis.controllers.sampled_loop import sampled_transmissibility
    from avis.controllers.systems import load_state_space, save_state_space
    from avis.physics import TableModel, reference_table

    # 1. The plant as a python-control StateSpace, signals named as the plant FMU's.
    model = TableModel(reference_table())
    plant = model.state_space()
    print(f"plant: {plant.nstates} states, inputs {plant.input_labels[:2]} .., "
          f"outputs {plant.output_labels[:2]} .., {plant.output_labels[8]} ..")
    save_state_space(plant, out / "plant.mat")          # for MATLAB users: load plant.mat

    # 2. The law, per channel: v_r = -g_r a_r / (s + wc): a leaky integral of the
    #    acceleration is the absolute velocity, so each actuator is a sky-hook damper of
    #    e_r g_r N s/m. g_r from the force constants e_r for 200 N s/m per vertical
    #    actuator and 400 N s/m per horizontal one.
    wc = 2 * np.pi * 0.5
    channels = []
    for actuator in model.table.actuators:
        damping = 200.0 if abs(actuator.direction[2]) > 0.5 else 400.0      # N s/m
        channels.append(ct.ss(ct.tf([-damping / actuator.e], [1.0, wc])))
    law = ct.append(*channels)   # 8 x 8, acc1 .. acc8 -> v_A1 .. v_A8 in order
    law = ct.ss(law.A, law.B, law.C, law.D, inputs=list(model.table.accelerometer_names),
                outputs=[f"v_{a}" for a in model.table.actuator_names], name="skyhook")

    # 3. Check it as the co-simulation will run it: continuous, and sampled at 1 ms.
    report = stability_report(plant, law, h=1e-3, ordering="jacobi")
    print(report.verdict())
    if not report.stable:
        return 1
    f = np.array([1.0, 3.0, 6.3, 10.0, 30.0])
    passive = np.abs(closed_loop_transmissibility(plant, passive_design(model), f))
    active = np.abs(closed_loop_transmissibility(plant, law, f))
    for fi, p, a in zip(f, passive, active):
        print(f"  |Z2/Z1| at {fi:5.1f} Hz: passive {20 * np.log10(p):+6.1f} dB, "
              f"sky-hook {20 * np.log10(a):+6.1f} dB")

    # 4. Exchange: the law as a file (.npz with names; .mat for MATLAB) and as an FMU.
    path = save_state_space(law, out / "controller.npz")
    save_state_space(law, out / "controller.mat")
    fmu = build_controller_fmu(path, out / "SkyhookController.fmu", name="SkyhookController")
    problems = check_controller_fmu(fmu)
    print(f"{fmu}: {error_count(problems)} contract error(s)")
    if error_count(problems):
        return 1
    again = load_state_space(out / "controller.mat")   # what a MATLAB user sends back
    assert np.allclose(again.D, law.D) and again.input_labels == law.input_labels

    # 5. Co-simulate plant FMU + controller FMU under a VC-C floor; the H1 estimate is
    #    the sampled loop of step 3.
    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.harness.cosim import CosimOptions, cosimulate, floor, load_system, write_run

    plant_fmu = build_plant_fmu(None, out / "IsolationTable.fmu")
    system, _ = load_system(plant=plant_fmu, controller=fmu)
    run = cosimulate(system, floor("VC-C", 10.0, 1e-3, seed=1),
                     CosimOptions(stop_time=10.0, step=1e-3, segment_s=2.0, progress=False))
    write_run(run, out / "cosim")
    print(run.text())
    z = run.axes["z"]
    keep = (z.frequency_hz >= 2.0) & (z.frequency_hz <= 40.0)
    sampled = sampled_transmissibility(plant, law, 1e-3, z.frequency_hz[keep], base_rate="secant")
    error = np.max(np.abs(20 * np.log10(np.abs(z.transmissibility[keep]) / np.abs(sampled))))
    print(f"co-simulation against the sampled loop, 2-40 Hz: max {error:.3f} dB")
    return 0 if error < 0.5 else 1


if __name__ == "__main__":
    sys.exit(main())
