"""Generate docs/interfaces.md from a built plant FMU's modelDescription.xml.

The variable tables are read from the FMU itself, so the contract other teams build
against never drifts from what the build writes; a test compares the committed file
with this script's output.

Usage: ``python -m avis.build_scripts.interfaces_doc [--fmu PATH] [--out docs/interfaces.md]``
(without ``--fmu`` the reference plant is built into a temporary folder first).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Sequence

from .build_plant import build_plant_fmu
from .model_description import read_model_description_xml

__all__ = ["interfaces_markdown", "main"]

_INTRO = """\
# Plant FMU interfaces

`dist/IsolationTable.fmu` (built by `avis build` or
`python -m avis.build_scripts.build_plant [--table FILE] [--out PATH]`) is an FMI 2.0
co-simulation FMU of the six-degree-of-freedom isolation table; `avis build
--fmi-version 3` writes the same model as FMI 3.0 (`dist/IsolationTable_fmi3.fmu`). This
page is the contract: it is generated from the built FMU's modelDescription.xml by
`python -m avis.build_scripts.interfaces_doc` (a test checks it is current). It lists the
variables of the reference table; another table description gives the same groups, named
after its own actuators, accelerometers, measurement points and lengths. The FMI 3.0 FMU
has the same variables (`Float64`) with the same value references, plus the independent
variable `time`, whose value reference follows the last parameter's.

## Which backend

| | `--backend native` (default) | `--backend pythonfmu` |
| --- | --- | --- |
| what runs | C generated from the physics core over one C runtime (`sources/` in the FMU) | the Python slave `fmu_src/isolation_table.py` over an embedded copy of the physics core |
| hosts | any FMI host: Simulink, Dymola, OpenModelica, Amesim, fmusim, fmuCheck, fmpy, libcosim; no Python needed | hosts that provide Python 3.11+ with numpy and scipy in their process (fmpy, libcosimpy) |
| FMI | 2.0 and 3.0 | 2.0 |
| binaries | linux64 (system `cc`); with the `ziglang` package also win64 and darwin64 (x86_64 + arm64); FMI 3: `x86_64-linux`, `x86_64-windows`, `x86_64-darwin`, `aarch64-darwin` | linux64, win64 (pythonfmu's) |
| parameters | settable where the model is affine in them (verified at build time); the others are structural: `causality="calculatedParameter"`, fixed at build time (the reference table's L1, L2, L3, which enter the stiffness quadratically) | all settable |
| bad values | `fmi2Error` / `fmi3Error`, message naming the variable | `fmi2Fatal` (pythonfmu cannot return `fmi2Error` from Python) |

Use the native FMU for everything that leaves this project (another team's simulator,
a C host, a system simulator). Use the pythonfmu backend when a geometry length must be
set without rebuilding, or to step the Python core itself inside an FMI host.

{sources}

## Step semantics

Both backends step the same model with the same rule (the native runtime does in C what
`avis.physics.PlantStepper` does; tests hold the two to 1e-12 of each output's peak).

* `fmi2DoStep(t_k, h)` advances the exact discretisation of the linear model over the
  step, with no integration error: the voltages are held constant (zero-order hold); the
  base position moves as the ramp `base_q(t) = base_q(t_k) + (t - t_k) base_q_dot(t_k)`
  with the rate `base_q_dot` held, so position and rate never contradict each other
  inside a step and a base moving at constant velocity is reproduced exactly.
* The step matrices (one matrix exponential of the augmented system) are cached per step
  size: a variable communication step is exact
  (`canHandleVariableCommunicationStepSize="true"`).
* After `fmi2DoStep` to `t_{k+1}` every output is its value at `t_{k+1}`, computed from the
  new state and the inputs as held over that step (for the base: the ramp end
  `base_q(t_k) + h base_q_dot(t_k)`).
* Setting inputs does not change any output until the next `fmi2DoStep`: the outputs
  have no direct feedthrough at a communication point (`dependencies=""` in
  ModelStructure/Outputs), so a controller in the loop forms no algebraic loop.
* At initialisation the outputs are computed from the zero initial state and the start
  inputs (also when read in initialisation mode, before it ends). Accelerations then
  carry the direct effect of start voltages and base motion.
* Parameters (`variability="fixed"`) may be set until `fmi2ExitInitializationMode`,
  where the model is rebuilt and validated.
* Effects listed in the table (`[[effect]]`): linear ones in the state space, the time
  delay as a delay line (exact for any delay and step), friction with its forces held
  over sub-steps; the state (`fmi2GetFMUstate`, `fmi2SerializeFMUstate`) holds the
  state vector, the time, every value and the delay line.
* Voltage drive reaches the sampled outputs through the hold: against the continuous
  X/V, a sampled sine response carries the hold's half-step delay (`-180 f h` degrees,
  3.6 degrees at 20 Hz and 1 ms). The held base rate delays the damping force the same
  way (transmissibility: 0.27 dB and 1.4 degrees at 20 Hz and 1 ms; 100 times less at
  0.1 ms).

## Errors

Native FMU (every message goes to the FMI logger, category `logStatusError`, also with
logging off; `fmi3Error` for FMI 3):

| cause | function | status | log message names |
| --- | --- | --- | --- |
| non-physical parameter (`ks = -1`, `m = 0`, negative damping, an effect parameter outside its bounds, singular stiffness) | `fmi2ExitInitializationMode` | `fmi2Error` | the parameter, its value and the rule (`parameter ks = -1.0 is not physical: must be positive and finite, got -1.0`); the instance stays in initialisation mode |
| NaN or infinite input or parameter | `fmi2SetReal` | `fmi2Error` | the variable and value (`base_z = nan is not a finite number`); nothing of the call is stored |
| parameter set after initialisation, output or structural parameter set | `fmi2SetReal` | `fmi2Error` | the variable and why |

pythonfmu FMU: pythonfmu 0.7 turns a Python exception raised by the slave into the status
`fmi2Fatal` and logs the exception text; it cannot return `fmi2Error` from Python. The
same causes give `fmi2Fatal` with the same messages; after it the FMI standard allows no
further call on the instance. Known issue, measured with the C hosts of shared/tools
(fmuCheck, fmusim) and with fmpy: a pythonfmu FMU needs libpython from the host (neither
C host loads it: `undefined symbol: _Py_NoneStruct`), and pythonfmu 0.7's export library
frees its interpreter state twice at unload, so with libpython preloaded fmuCheck aborts
at exit (`free(): corrupted unsorted chunks`) in 30 of 30 runs and `fmpy simulate` of the
plant in 11 of 20 runs, also after runs in which every call returned `fmi2OK`: the abort
is not tied to `fmi2Fatal`. The native FMU has neither problem.
"""

_GROUPS = (("input", "Inputs"), ("output", "Outputs"), ("parameter", "Parameters"))


def _cell(text: str | None) -> str:
    return (text or "").replace("|", "\\|")


def _sources_paragraph(fmu_path: str | Path) -> str:
    """What the FMU's sources/ folder holds, listed from the FMU itself."""
    with zipfile.ZipFile(fmu_path) as zf:
        names = sorted(Path(n).name for n in zf.namelist()
                       if n.startswith("sources/") and n.endswith(".c"))
    runtime = [n for n in names if n != "model_data.c"]
    return ("The native FMU is self-contained: `sources/` holds the generated model data\n"
            "(`model_data.c`), the C runtime and FMI layer ("
            + ", ".join(f"`{n}`" for n in runtime)
            + "; the FMI 3 FMU has `fmi3_cs.c` in place of `fmi2_cs.c`) and the FMI headers;\n"
            "`cc -shared -fPIC -Isources sources/*.c -lm` rebuilds the binary (FMI 2:\n"
            "`<SourceFiles>`; FMI 3: `sources/buildDescription.xml`). Its binary needs only\n"
            "the C library.")


def interfaces_markdown(fmu_path: str | Path) -> str:
    """The text of docs/interfaces.md for a built plant FMU."""
    root = read_model_description_xml(fmu_path)
    rows: dict[str, list[str]] = {c: [] for c, _ in _GROUPS}
    other: list[str] = []
    for sv in root.find("ModelVariables").findall("ScalarVariable"):
        real = sv.find("Real")
        if sv.get("causality") == "independent":
            continue
        causality = sv.get("causality", "local")
        cells = [f"`{sv.get('name')}`", sv.get("valueReference"), causality,
                 sv.get("variability", "continuous"),
                 _cell(real.get("unit") if real is not None else ""),
                 _cell(sv.get("description")),
                 _cell(real.get("start", "") if real is not None else "")]
        group = "parameter" if causality == "calculatedParameter" else causality
        (rows[group] if group in rows else other).append("| " + " | ".join(cells) + " |")
    co_sim = root.find("CoSimulation")
    out = [_INTRO.replace("{sources}", _sources_paragraph(fmu_path)), "## Variables", "",
           f"Model `{root.get('modelName')}` (modelIdentifier "
           f"`{co_sim.get('modelIdentifier')}`), "
           f"{sum(len(r) for r in rows.values()) + len(other)} variables, all Real. "
           "Units are FMI unit names with SI base units in UnitDefinitions.", ""]
    header = ["| name | value reference | causality | variability | unit | description | start |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for causality, title in _GROUPS:
        out += [f"### {title}", ""] + header + rows[causality] + [""]
    if other:
        out += ["### Other", ""] + header + other + [""]
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m avis.build_scripts.interfaces_doc",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--fmu", type=Path, default=None,
                        help="built plant FMU (default: build the reference plant)")
    parser.add_argument("--out", type=Path, default=Path("docs/interfaces.md"))
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="avis_doc_") as tmp:
        fmu = args.fmu
        if fmu is None:
            fmu = build_plant_fmu(None, Path(tmp) / "IsolationTable.fmu", cross=False)
        text = interfaces_markdown(fmu)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
