#!/usr/bin/env python3
"""Time of one diagnosis evaluation (issue 8): a campaign's twelve tests from the modal
form (``CampaignData.residuals(..., modal=True)``, what ranks a start) against the
stacked solve one test at a time (the default, what every fit uses).

Timed: the residuals of the twelve Table 1 tests on the thinned fit grid (0.5-100 Hz
every 0.25 Hz, as the independent truth campaigns, thinned as a diagnosis thins it), for a new
``TableModel`` each time (as a fit builds one per evaluation; the build is counted),
for the rigid table and one model of each kind of state an effect adds. Both methods
are timed alternately, ``--repeat`` rounds of ``--models`` evaluations each, and the
best round kept (the machine is shared: the best round is the least disturbed). The
largest difference between the two results is printed too.

Usage::

    .venv/bin/python benchmarks/frequency_responses.py
    .venv/bin/python benchmarks/frequency_responses.py --write-doc docs/performance.md
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import sys
import time
from pathlib import Path

from _common import update_doc

HEADING = "## One diagnosis evaluation: modal form and stacked solve (issue 8)"

MODELS = {
    "rigid table": [],
    "actuator lag per coil": [("actuator_lag", {"tau": 2e-3})],
    "base frame (15 kg)": [("base_compliance", {"m_b": 15.0, "k_z": 4e6, "k_h": 3e6})],
    "plate mode (55 Hz)": [("plate_mode", {"f_p": 55.0, "zeta_p": 0.02})],
    "reaction masses": [("reaction_mass", {"m_a": 0.2, "k_a": 3e4, "d_a": 5.0,
                                           "k_c": 1e4, "d_c": 2.0})],
    "plate mode + base frame": [("plate_mode", {"f_p": 55.0}),
                                ("base_compliance", {"m_b": 15.0, "k_z": 4e6})],
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=int, default=200, help="evaluations per round")
    parser.add_argument("--repeat", type=int, default=5, help="rounds of each method")
    parser.add_argument("--write-doc", type=Path, default=None)
    args = parser.parse_args(argv)

    import numpy as np

    from avis.diagnosis.blas_threads import single_threaded_blas
    from avis.diagnosis.effect_fit import CampaignData, FrfModel
    from avis.identification.synthetic import analytic_campaign
    from avis.physics import TableModel, reference_table

    table = reference_table()
    # the independent truth campaigns' grid: 0.5-100 Hz every 0.25 Hz
    data = CampaignData(analytic_campaign(table, frequencies_hz=np.arange(2, 401) * 0.25),
                        (0.5, 100.0))
    n_points = sum(len(i) for i in data.fit_index)
    load_before = os.getloadavg()
    rows = []
    with single_threaded_blas():
        for label, effects in MODELS.items():
            def evaluate(modal: bool):
                return data.residuals(FrfModel(TableModel(table, effects), data.drive_band),
                                      subset=True, modal=modal)

            best = {False: np.inf, True: np.inf}
            for _ in range(args.repeat):
                for modal in (False, True):
                    t0 = time.perf_counter()
                    for _ in range(args.models):
                        evaluate(modal)
                    best[modal] = min(best[modal], (time.perf_counter() - t0) / args.models)
            a, b = evaluate(False), evaluate(True)
            diff = float(np.max(np.abs(a - b)))
            model = TableModel(table, effects)
            modal_used = model.modal_form_applies(data.tests[0].frequency_hz[data.fit_index[0]])
            rows.append(f"| {label} | {model.A.shape[0]} | {best[False] * 1e3:.2f} | "
                        f"{best[True] * 1e3:.2f} | {best[False] / best[True]:.1f} | "
                        f"{diff:.1e} | {'yes' if modal_used else 'no (solved)'} |")
            print(rows[-1], flush=True)
    load_after = os.getloadavg()
    lines = [
        HEADING, "",
        "One evaluation: a new `TableModel` and the weighted residuals of the twelve Table 1 "
        f"tests on the thinned fit grid ({n_points} points), by the stacked solve one test at "
        "a time (`CampaignData.residuals`, what every fit uses) and from the modal form "
        "(`modal=True`, what ranks the starts). Written by `benchmarks/frequency_responses.py` "
        "(its docstring says what is timed).", "",
        f"Command: `.venv/bin/python benchmarks/frequency_responses.py --models {args.models} "
        f"--repeat {args.repeat} --write-doc docs/performance.md`", "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"{platform.system()} {platform.release()}; load average {load_before[0]:.2f} before, "
        f"{load_after[0]:.2f} after; {_dt.date.today().isoformat()}. Best of {args.repeat} "
        f"alternating rounds of {args.models} evaluations.", "",
        "| model | states | stacked solve (ms) | modal form (ms) | ratio | largest difference "
        "(standard deviations) | modal form used |",
        "| --- | --- | --- | --- | --- | --- | --- |",
        *rows, "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write_doc:
        update_doc(args.write_doc, text.rstrip() + "\n", HEADING)
    return 0


if __name__ == "__main__":
    sys.exit(main())
