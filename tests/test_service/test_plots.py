"""The figures: no panel, inset or legend covers a data marker (checked in display coordinates)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from service import analysis, plots
from service.repository import RunData

DENSITIES = (1.50, 1.52, 1.54, 1.56, 1.58)


def _janssen(m_t: float, m_inf: float, q: float) -> float:
    x = m_t / m_inf
    return m_inf * (1.0 - math.exp(-x)) + q * math.exp(-x)


def _runs() -> list[RunData]:
    """Janssen-like fills with a spread that grows with M_e, at Q = 0 and 20 g; one single fill."""
    rng = np.random.default_rng(3)
    runs, rid = [], 0
    for q in (0.0, 20.0, 60.0):
        for m_t in (10, 25, 50, 75, 100, 125, 150, 200):
            for _ in range(5):
                rid += 1
                me = _janssen(m_t, 30.0, q) + rng.normal(0.0, 0.02 * _janssen(m_t, 30.0, 0.0))
                runs.append(RunData(rid, float(m_t), q, 3.8, 22.0, None, "completed", False, None, DENSITIES,
                                    tuple(me for _ in DENSITIES), tuple(True for _ in DENSITIES)))
    runs.append(RunData(rid + 1, 175.0, 0.0, 3.8, 22.0, None, "completed", False, None, DENSITIES,
                        tuple(_janssen(175.0, 30.0, 0.0) for _ in DENSITIES), tuple(True for _ in DENSITIES)))
    return runs


def _markers_px(ax) -> np.ndarray:
    """Display coordinates of every data marker drawn in ``ax`` (lines with a marker, no line style)."""
    out = []
    for line in ax.get_lines():
        if line.get_marker() in (None, "None", "", " ") or line.get_linestyle() not in ("None", "", " "):
            continue
        xy = np.column_stack([np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)])
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if len(xy):
            out.append(ax.transData.transform(xy))
    return np.vstack(out) if out else np.zeros((0, 2))


def _covered(fig) -> list[str]:
    """Every data marker of every axes (and inset) that lies under a legend, an inset or another axes."""
    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    top = fig.get_axes()
    legends = [lg for lg in fig.legends] + [a.get_legend() for t in top for a in (t, *t.child_axes) if a.get_legend()]
    problems = []
    for parent in top:
        for ax in (parent, *parent.child_axes):
            covers = [("legend", lg.get_window_extent(renderer)) for lg in legends]
            covers += [(f"axes {o.get_title()!r}", o.get_window_extent(renderer)) for o in top if o is not parent]
            covers += [(f"inset {c.get_title()!r}", c.get_window_extent(renderer)) for c in parent.child_axes
                       if c is not ax]
            for x, y in _markers_px(ax):
                problems += [f"marker at ({x:.0f}, {y:.0f}) px of {ax.get_title()!r} under the {name}"
                             for name, box in covers if box.contains(x, y)]
    return problems


def _cut_off(fig) -> list[str]:
    """Every legend, axes or title that reaches past the figure's edge (a legend cut off mid-label)."""
    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    edge = fig.bbox
    parts = [("legend", lg) for lg in fig.legends] + [(f"axes {a.get_title()!r}", a) for a in fig.get_axes()]
    parts += [(f"title {a.get_title()!r}", a.title) for a in fig.get_axes()]
    out = []
    for name, artist in parts:
        box = artist.get_window_extent(renderer)
        if box.x0 < edge.x0 - 0.5 or box.y0 < edge.y0 - 0.5 or box.x1 > edge.x1 + 0.5 or box.y1 > edge.y1 + 0.5:
            out.append(f"{name} at {box.bounds} outside the figure {edge.bounds}")
    return out


@pytest.fixture(scope="module")
def runs() -> list[RunData]:
    return _runs()


def test_no_legend_or_inset_hides_a_data_point_in_fig1(runs) -> None:
    doc = analysis.fits(runs, analysis.Selection(1.53), ("ife", "janssen", "osl", "empirical"))
    fig = plots.ensemble_figure(doc)
    assert len(_markers_px(fig.get_axes()[0])) >= 9  # every ensemble point is drawn
    assert _covered(fig) == []
    assert _cut_off(fig) == []


def test_no_legend_or_inset_hides_a_data_point_in_fig2(runs) -> None:
    q0 = analysis.fits(runs, analysis.Selection(1.53), ("janssen",))
    by_q = [(q, analysis.ensemble(runs, analysis.Selection(1.53, overload_g=q))) for q in (0.0, 20.0, 60.0)]
    fig = plots.overload_figure(q0, by_q, "janssen")
    assert len(_markers_px(fig.get_axes()[0])) >= 16
    assert _covered(fig) == []
    assert _cut_off(fig) == []


def test_the_check_sees_a_legend_over_data() -> None:
    # the test's own check must be able to fail: a legend placed over the points is found
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 3))
    ax = fig.add_subplot()
    ax.plot(np.linspace(0, 1, 30), np.full(30, 0.5), "o", label="data")
    ax.legend(loc="center", fontsize=20)
    assert _covered(fig)


def test_the_check_sees_a_legend_cut_off_at_the_edge() -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 3), layout="constrained")
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1], "o", label="a label far too long to fit in the width of this small figure, " * 2)
    fig.legend(loc="outside lower center")
    assert _cut_off(fig)
