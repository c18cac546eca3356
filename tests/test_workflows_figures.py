"""Figures people look at: no title overlaps another title or a panel.

Ground truth: matplotlib's own rendered extents of every text and axes.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402

from avis.diagnosis.compare import compare_campaign  # noqa: E402
from avis.diagnosis.figures import make_overlay_figure  # noqa: E402
from avis.identification.synthetic import SyntheticNoise, analytic_campaign  # noqa: E402
from avis.physics import reference_table  # noqa: E402


def _overlaps(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


# 12 tests: with tight_layout (before) the figure title overlapped "test 2" (matplotlib 3.11)
@pytest.mark.parametrize("n_tests", [4, 12])
def test_overlay_titles_do_not_overlap(n_tests):
    campaign = analytic_campaign(reference_table(), noise=SyntheticNoise())
    comparison = compare_campaign(campaign)
    fig = make_overlay_figure(comparison.tests[:n_tests], title="model against measurement")
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    suptitle = fig.get_suptitle()
    assert suptitle == "model against measurement"
    sup = fig._suptitle.get_window_extent(renderer)  # noqa: SLF001 - matplotlib's own text
    titled = [ax for ax in fig.axes if ax.get_title()]
    assert len(titled) == n_tests
    for ax in titled:
        title = ax.title.get_window_extent(renderer)
        assert not _overlaps(sup, title), ax.get_title()
        for other in fig.axes:
            if other is not ax and other.axison:
                assert not _overlaps(title, other.get_window_extent(renderer)), ax.get_title()
    assert sup.y0 >= max(ax.title.get_window_extent(renderer).y1 for ax in titled) - 1e-6
