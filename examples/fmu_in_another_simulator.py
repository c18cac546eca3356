"""Drop the plant FMU into another simulator: FMPy's own ``simulate_fmu`` (not the avis
master) shakes the base with a sine; the steady-state table-top amplitude is the model's
transmissibility. docs/howto/fmu-in-another-simulator.md explains each step.

    python examples/fmu_in_another_simulator.py [--fmu dist/IsolationTable.fmu] [--out DIR]

Without --fmu the plant FMU of the reference table is built into DIR first (~2 s).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu", type=Path, default=None, help="plant FMU (default: build one)")
    parser.add_argument("--out", type=Path, default=None, help="folder for the FMU and results")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="avis_example_"))
    out.mkdir(parents=True, exist_ok=True)

    from fmpy import read_model_description, simulate_fmu

    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.physics import TableModel, reference_table

    fmu = args.fmu or build_plant_fmu(None, out / "IsolationTable.fmu")

    # 1. What the FMU offers: its inputs and outputs (docs/interfaces.md lists them all).
    md = read_model_description(str(fmu))
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    print(f"{fmu}: FMI {md.fmiVersion} co-simulation, {len(inputs)} inputs, e.g. {inputs[:3]}")

    # 2. The base moves vertically as a sine; the FMU holds the base position as a ramp
    #    over each step, so it takes the position AND its rate (base_z, base_z_dot).
    #    Every other input (voltages, other base coordinates) is given as zero.
    frequency, amplitude, step, stop = 4.0, 1e-6, 1e-3, 6.0   # Hz, m, s, s
    time = np.arange(0.0, stop + step / 2, step)
    signals = np.zeros(time.size, dtype=[("time", float)] + [(name, float) for name in inputs])
    signals["time"] = time
    signals["base_z"] = amplitude * np.sin(2 * np.pi * frequency * time)
    signals["base_z_dot"] = amplitude * 2 * np.pi * frequency * np.cos(2 * np.pi * frequency * time)

    # 3. Any FMI 2.0 co-simulation importer runs it; here FMPy, with a fixed step.
    result = simulate_fmu(str(fmu), stop_time=stop, step_size=step, output_interval=step,
                          input=signals, output=["disp_M1_z", "acc1"], fmi_type="CoSimulation")

    # 4. Steady state after 3 s: amplitude ratio against the model's transmissibility.
    steady = result["time"] >= 3.0
    t = result["time"][steady]
    basis = np.column_stack([np.sin(2 * np.pi * frequency * t), np.cos(2 * np.pi * frequency * t)])
    coefficients, *_ = np.linalg.lstsq(basis, result["disp_M1_z"][steady], rcond=None)
    measured = np.hypot(*coefficients) / amplitude
    model = abs(TableModel(reference_table()).transmissibility([frequency], point="M1", axis="z")[0])
    print(f"|Z2/Z1| at {frequency:g} Hz: FMPy run {measured:.4f}, model {model:.4f} "
          f"({100 * (measured / model - 1):+.2f} %)")
    np.savetxt(out / "fmpy_run.csv", np.column_stack([result["time"], result["disp_M1_z"]]),
               delimiter=",", header="time_s,disp_M1_z_m", comments="")
    print(f"wrote {out / 'fmpy_run.csv'}")
    # The FMU's step is exact; feeding the exact rate makes each step's ramp a tangent, which
    # costs 0.2 % at 4 Hz and 1 ms (docs/interfaces.md, harness/transmissibility.py).
    if abs(measured / model - 1) > 0.01:
        print("the FMPy run departs from the model by more than 1 %", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
