"""Session fixtures that build FMUs once (building takes about a second each)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# The suite already runs its tests on every core (pytest-xdist); a diagnosis inside a
# test forking workers of its own on top made the whole suite slower (37 min 19 s
# against CI's 28 min 38 s the stop before: 73 CPU-minutes, 6.6 of them in the
# kernel). Tests that are about the workers give ``jobs`` themselves
# (tests/test_workers.py). Subprocesses inherit this.
os.environ.setdefault("AVIS_JOBS", "1")


@pytest.fixture(scope="session")
def plant_fmu(tmp_path_factory) -> Path:
    """The plant FMU built from the reference table."""
    from avis.build_scripts.build_plant import build_plant_fmu

    return build_plant_fmu(None, tmp_path_factory.mktemp("plant") / "IsolationTable.fmu")



def pytest_collection_modifyitems(config, items):
    """Order and group the tests for the two workers of ``python3 tasks.py test``
    (``-n auto --dist loadgroup --no-loadscope-reorder``). The slow checks run first,
    so the workers end on short tests instead of one waiting for the other's last full
    diagnosis (the order within each group is kept). Tests that share a module-scoped
    fixture (the independent campaigns' diagnoses, the hidden-effect runs) are one
    group, sent to one worker, so that the fixture is computed once; every other test
    goes to whichever worker is free."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
    for item in items:
        defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
        if any(d.scope in ("module", "class", "package") for ds in defs.values() for d in ds):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
