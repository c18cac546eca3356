"""The sweep's FMU bytes on every Dask worker, including workers that join later.

A worker plugin is kept by the scheduler and set up on every worker that connects while
it is registered: the workers of the cluster, a worker started during the sweep, and a
worker process that the nanny restarted after an FMU crashed the old one. So a run's
only inputs are plain data, and no task depends on data held by a worker that may die
(scattered data is lost with the last worker holding it, and Dask then cancels every
task that needs it -- innocent runs with the crashing one).
"""

from __future__ import annotations

import hashlib
from typing import Mapping

from distributed.diagnostics.plugin import WorkerPlugin

from .tasks import install_fmus, remove_fmus

__all__ = ["FmuBytesPlugin"]


class FmuBytesPlugin(WorkerPlugin):
    """Installs ``fmus`` (SHA-256 hex -> FMU bytes) in each worker's process
    (:func:`avis.sweep.tasks.install_fmus`); its name follows the bytes, so two sweeps of
    different FMUs on one cluster do not replace each other's."""

    def __init__(self, fmus: Mapping[str, bytes]):
        self.fmus = dict(fmus)
        digest = hashlib.sha256("".join(sorted(self.fmus)).encode("ascii")).hexdigest()
        self.name = f"avis-sweep-fmus-{digest[:16]}"

    def setup(self, worker=None) -> None:
        install_fmus(self.fmus)

    def teardown(self, worker=None) -> None:
        remove_fmus(self.fmus)
