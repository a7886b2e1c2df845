"""The paper's figures from the analysis dicts, drawn with matplotlib's Agg canvas (no pyplot, no GUI).

Fig. 1: the ensemble M_e(M_t) at rho* with its error bars Delta and each model's fit; panel (a)
the dispersion Delta(M_e) with the campaign's dispersion model, panel (b) the residuals
delta M_e / Delta.  Fig. 2: M_e(M_t) for every overload Q with the Q = 0 fit's predictions, and
beside it the linear collapse (M_e - M_inf f0)/Q.  The paper draws (a), (b) and the collapse as
insets; here they are panels beside the plot and the legend sits below it, so nothing covers a
data point, and no legend is wider than the figure.  Points whose Delta comes from the
dispersion model (few fills, or a model more precise than their own spread) are drawn open.
Where a model cannot vouch for its values (``converged`` False, e.g. OSL-3D past the first
singular depth) the curve is drawn dotted and grey and the legend says so.
"""

from __future__ import annotations

import io

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.backends.backend_svg import FigureCanvasSVG
from matplotlib.figure import Figure

from .analysis import curve, fitted_params
from .analysis.selection import Column
from .schemas.results import DispersionRead, EnsemblePointRead, EnsembleRead, FitRead, FitsRead

STYLE = {"ife": ("tab:purple", ":"), "janssen": ("tab:blue", "--"), "osl": ("tab:red", "-"),
         "empirical": ("tab:green", "-."), "elastic": ("tab:orange", "-")}
MARKERS = "osD^v<>ph*"


def ensemble_figure(fits_doc: FitsRead) -> Figure:
    """Return Fig. 1 for ``analysis.fits`` output at Q = 0.

    The paper's insets (a) and (b) are drawn as panels beside the main plot and the legend below
    it, so that neither can cover a data point (tests check the bounding boxes).
    """
    fig = Figure(figsize=(9.0, 5.6), dpi=100, layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(2.3, 1.0))
    ax = fig.add_subplot(grid[:, 0])
    pts = fits_doc.ensemble.points
    m_t = np.array([p.mass_total_g for p in pts], float)
    m_e = np.array([p.mass_apparent_g for p in pts], float)
    delta = np.array([_point_delta(p) for p in pts], float)
    sparse = np.array([bool(p.delta_from_model) for p in pts], bool)
    ax.set_xlabel("poured mass $M_t$ (g)")
    ax.set_ylabel("apparent mass $M_e$ (g)")
    ax.set_title(f"$\\rho$ = {fits_doc.density_g_cm3:.3f} g/cm$^3$, Q = {fits_doc.overload_g:g} g, "
                 f"{fits_doc.ensemble.n_runs_used} runs", fontsize=10)
    if not len(pts):
        _empty(ax, "no ensemble point at this density yet")
        return fig
    _points(ax, m_t, m_e, delta, sparse, "k", "o", "ensemble (bars: $\\Delta$)")
    line_grid = np.linspace(0.0, 1.05 * m_t.max(), 200)
    for fit in fits_doc.fits:
        _model_line(ax, fit, fits_doc, line_grid, fits_doc.overload_g, _label(fit))
    ax.set_xlim(0.0, None)
    _set_y_top(ax, 1.08 * float(np.max(m_e + delta)))
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", fontsize=8, ncol=3)
    own = np.array([p.delta_g for p in pts], float)
    n = np.array([p.n for p in pts], int)
    _dispersion_panel(fig.add_subplot(grid[0, 1]), m_e, own, n, fits_doc.ensemble.dispersion)
    _residual_panel(fig.add_subplot(grid[1, 1]), fits_doc, m_t)
    return fig


def _point_delta(p: EnsemblePointRead) -> float:
    """The Delta a point is weighted with: its own spread, or the dispersion model's for sparse points."""
    return float(p.delta_g if p.delta_used_g is None else p.delta_used_g)


def _points(ax, m_t, m_e, delta, sparse, color, marker, label) -> None:
    """Filled markers: Delta from the point's own fills; open ones: Delta from the dispersion model."""
    dense = ~sparse
    if dense.any():
        ax.errorbar(m_t[dense], m_e[dense], yerr=delta[dense], fmt=marker, ms=4, color=color, capsize=2,
                    label=label)
    if sparse.any():
        ax.errorbar(m_t[sparse], m_e[sparse], yerr=delta[sparse], fmt=marker, ms=5, mfc="white", color=color,
                    capsize=2, label=f"{label}, $\\Delta$ from the dispersion model")


def _label(fit: FitRead) -> str:
    if not fit.success:
        return f"{fit.model}: fit failed"
    text = f"{fit.model}  E = {fit.e:.2f}" if fit.e is not None else fit.model
    return text if fit.all_converged is not False else text + " (not converged everywhere)"


def _column(doc: FitsRead) -> Column:
    return {"density_g_cm3": doc.density_g_cm3, "diameter_cm": doc.diameter_cm, "phi_w_deg": doc.phi_w_deg}


def _model_line(ax, fit: FitRead, doc: FitsRead, grid: np.ndarray, overload_g: float, label: str,
                color: str | None = None) -> None:
    if not fit.success:
        return
    try:
        me, ok = curve(fit.model, fitted_params(fit), _column(doc), grid, overload_g)
    except ValueError:
        return
    default, dash = STYLE.get(fit.model, ("tab:gray", "-"))
    color = color or default
    ax.plot(grid, np.where(ok, me, np.nan), dash, color=color, lw=1.4, label=label)
    if not ok.all():  # never hide where the model cannot vouch for its values
        label = f"{fit.model}: not converged (model cannot vouch)"
        shown = {t.get_label() for t in ax.get_lines()}
        ax.plot(grid, np.where(~ok, me, np.nan), ":", color="0.6", lw=1.0,
                label=label if label not in shown else "_nolegend_")


def _dispersion_panel(ax, m_e, own_delta, n, model: DispersionRead | None) -> None:
    """Panel (a): the measured spread of every point with two or more fills against M_e, and the
    campaign's dispersion model (the line), from which points with few fills take their Delta."""
    spread = n >= 2
    ax.plot(m_e[spread], own_delta[spread], "o", ms=3, color="k")
    if model and model.available:
        grid = np.linspace(0.0, 1.05 * float(m_e.max()), 100)
        ax.plot(grid, dispersion_curve(model, grid), "-", color="0.4", lw=1.0)
    elif model:
        ax.text(0.5, 0.5, "no dispersion model", transform=ax.transAxes, ha="center", fontsize=7, color="0.4")
    ax.set_title("(a) dispersion $\\Delta$ (g) vs $M_e$ (g)", fontsize=8)
    ax.tick_params(labelsize=7)


def dispersion_curve(model: DispersionRead, m_e_g: np.ndarray) -> np.ndarray:
    """Delta(M_e) at the target density from the /fits ``dispersion`` block (see models.dispersion)."""
    p = model.params
    scale = max(float(model.reference_mass_g), 1e-9)
    core = _number(p.amplitude_g) * np.power(np.maximum(m_e_g, 0.0) / scale, _number(p.exponent))
    return np.sqrt(core**2 + model.floor_g ** 2)


def _number(value: float | None) -> float:
    return float("nan") if value is None else value


def _residual_panel(ax, doc: FitsRead, m_t: np.ndarray) -> None:
    """Panel (b): delta M_e / Delta of each fit."""
    for fit in doc.fits:
        if fit.success and fit.residuals:
            color, _ = STYLE.get(fit.model, ("tab:gray", "-"))
            residuals = np.array([_number(r) for r in fit.residuals], float)
            ax.plot(m_t[: len(residuals)], residuals, "o-", ms=2, lw=0.8, color=color)
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_title("(b) $\\delta M_e / \\Delta$ vs $M_t$ (g)", fontsize=8)
    ax.tick_params(labelsize=7)


def overload_figure(fits_q0: FitsRead, by_q: list[tuple[float, EnsembleRead]], model: str) -> Figure:
    """Return Fig. 2: measured M_e(M_t) for each Q with ``model``'s Q = 0 prediction, and the collapse
    (the paper's inset, drawn as a panel beside the plot; the legend below it: nothing covers data)."""
    fig = Figure(figsize=(9.0, 5.6), dpi=100, layout="constrained")
    grid = fig.add_gridspec(1, 2, width_ratios=(2.3, 1.0))
    ax = fig.add_subplot(grid[0, 0])
    ax.set_xlabel("poured mass $M_t$ (g)")
    ax.set_ylabel("apparent mass $M_e$ (g)")
    ax.set_title(f"overloads at $\\rho$ = {fits_q0.density_g_cm3:.3f} g/cm$^3$; lines: {model} from the "
                 "Q = 0 fit", fontsize=10)
    fit = next((f for f in fits_q0.fits if f.model == model), None)
    masses = [p.mass_total_g for _, e in by_q for p in e.points]
    if not masses or fit is None:
        _empty(ax, "no overload data at this density yet" if fit is not None else f"no {model} fit")
        return fig
    line_grid = np.linspace(0.0, 1.05 * max(masses), 200)
    panel = fig.add_subplot(grid[0, 1])
    for i, (q, ens) in enumerate(by_q):
        _overload_series(ax, panel, fit, fits_q0, ens, line_grid, q, MARKERS[i % len(MARKERS)], f"C{i}")
    panel.set_title("$(M_e - M_\\infty f_0)/Q$ vs $M_t$ (g)", fontsize=8)
    panel.tick_params(labelsize=7)
    ax.set_xlim(0.0, None)
    top = max(p.mass_apparent_g + _point_delta(p) for _, e in by_q for p in e.points)
    _set_y_top(ax, 1.1 * top)  # unconverged spikes are clipped, data never
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", fontsize=7, ncol=3)
    return fig


def _overload_series(ax, inset, fit: FitRead, doc: FitsRead, ens: EnsembleRead, grid: np.ndarray, q: float,
                     marker: str, color: str) -> None:
    pts = ens.points
    m_t = np.array([p.mass_total_g for p in pts], float)
    m_e = np.array([p.mass_apparent_g for p in pts], float)
    delta = np.array([_point_delta(p) for p in pts], float)
    sparse = np.array([bool(p.delta_from_model) for p in pts], bool)
    _points(ax, m_t, m_e, delta, sparse, color, marker, f"Q = {q:g} g")
    _model_line(ax, fit, doc, grid, q, f"prediction Q = {q:g} g", color)
    if q > 0 and fit.success and len(pts):
        params, column = fitted_params(fit), _column(doc)
        gravity, _ = curve(fit.model, params, column, m_t, 0.0)
        inset.plot(m_t, (m_e - gravity) / q, marker, ms=3, color=color)
        g_me, g_ok = curve(fit.model, params, column, grid, q)
        g_0, _ = curve(fit.model, params, column, grid, 0.0)
        inset.plot(grid, np.where(g_ok, (g_me - g_0) / q, np.nan), "-", color="0.3", lw=0.8)


def _set_y_top(ax, top_g: float) -> None:
    """The M_e axis from 0 g to ``top_g``, or to 1 g when every point sits at 0 g (an empty range is
    no axis: matplotlib warns and widens it on its own)."""
    ax.set_ylim(0.0, top_g if top_g > 0.0 else 1.0)


def _empty(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.0)


def render(fig: Figure, fmt: str) -> bytes:
    """Return the figure as SVG or PNG bytes."""
    buf = io.BytesIO()
    if fmt == "svg":
        # Text as <text> elements (not glyph paths): smaller, searchable, readable by screen readers.
        with matplotlib.rc_context({"svg.fonttype": "none"}):
            FigureCanvasSVG(fig).print_svg(buf, metadata={"Date": None})
    else:
        FigureCanvasAgg(fig).print_png(buf)
    return buf.getvalue()
