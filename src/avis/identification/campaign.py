"""A campaign: measured FRFs of actuator-drive tests on one table (data objects).

The file format (``campaign.toml`` + data files) is described in
docs/campaign-format.md; reading and writing files lives in :mod:`.campaign_io`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping

import numpy as np

from ..physics import Response, TableDescription
from ..errors import CampaignError

__all__ = ["CampaignError", "FrfTest", "Campaign"]

Quantity = Literal["displacement", "velocity", "acceleration"]


@dataclass(frozen=True)
class FrfTest:
    """One measured test: drive weights (by actuator name), response, quantity per volt,
    and the FRF at increasing frequencies (Hz) with optional coherence and averages.

    ``H`` is the response per volt of the drive pattern: m/V, m/s/V or m/s^2/V.
    ``level`` is the drive rms voltage (V) when known; a test may be repeated at
    several levels (same ``drive`` and response, different ``id``).
    """

    id: str
    drive: Mapping[str, float]
    point: str | tuple[float, float, float]
    direction: str | tuple[float, float, float]
    quantity: Quantity
    frequency_hz: np.ndarray
    H: np.ndarray
    coherence: np.ndarray | None = None
    averages: int | None = None
    level: float | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def response(self) -> Response:
        return Response(self.point, self.direction, self.quantity)

    def band(self, f_lo: float, f_hi: float) -> "FrfTest":
        """The test restricted to f_lo <= f <= f_hi."""
        keep = (self.frequency_hz >= f_lo) & (self.frequency_hz <= f_hi)
        return FrfTest(self.id, self.drive, self.point, self.direction, self.quantity,
                       self.frequency_hz[keep], self.H[keep],
                       None if self.coherence is None else self.coherence[keep],
                       self.averages, self.level, self.extra)


@dataclass(frozen=True)
class Campaign:
    """A named set of tests measured on one table (``table``: the known geometry and the
    starting values; the reference table when the campaign names none)."""

    name: str
    description: str
    table: TableDescription
    tests: tuple[FrfTest, ...]
    source: Path | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    def test(self, test_id: str) -> FrfTest:
        found = next((t for t in self.tests if t.id == test_id), None)
        if found is not None:
            return found
        raise KeyError(f"no test {test_id!r} in campaign {self.name!r} "
                       f"(tests: {', '.join(t.id for t in self.tests)})")
