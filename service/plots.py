"""The paper's figures from the analysis dicts, drawn with matplotlib's Agg canvas (no pyplot, no GUI).

Fig. 1: the ensemble M_e(M_t) at rho* with its error bars Delta and each model's fit; inset (a)
the dispersion Delta(M_t), inset (b) the residuals delta M_e / Delta.  Fig. 2: M_e(M_t) for every
overload Q with the Q = 0 fit's predictions, and inset the linear collapse (M_e - M_inf f0)/Q.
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

from .analysis import curve

STYLE = {"ife": ("tab:purple", ":"), "janssen": ("tab:blue", "--"), "osl": ("tab:red", "-"),
         "empirical": ("tab:green", "-.")}
MARKERS = "osD^v<>ph*"


def ensemble_figure(fits_doc: dict) -> Figure:
    """Return Fig. 1 for ``analysis.fits`` output at Q = 0."""
    fig = Figure(figsize=(7.0, 5.0), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    pts = fits_doc["ensemble"]["points"]
    m_t = np.array([p["mass_total_g"] for p in pts], float)
    m_e = np.array([p["mass_apparent_g"] for p in pts], float)
    delta = np.array([p["delta_g"] for p in pts], float)
    ax.set_xlabel("poured mass $M_t$ (g)")
    ax.set_ylabel("apparent mass $M_e$ (g)")
    ax.set_title(f"$\\rho$ = {fits_doc['density_g_cm3']:.3f} g/cm$^3$, Q = {fits_doc['overload_g']:g} g, "
                 f"{fits_doc['ensemble']['n_runs_used']} runs")
    if not len(pts):
        _empty(ax, "no ensemble point at this density yet")
        return fig
    ax.errorbar(m_t, m_e, yerr=delta, fmt="o", ms=4, color="k", capsize=2, label="ensemble (bars: $\\Delta$)")
    grid = np.linspace(0.0, 1.05 * m_t.max(), 200)
    for fit in fits_doc["fits"]:
        _model_line(ax, fit, fits_doc, grid, fits_doc["overload_g"], _label(fit))
    ax.set_xlim(0.0, None)
    # Head-room above the plateau for the legend; the insets sit in the empty corners
    # (above the steep start, and below the plateau).
    ax.set_ylim(0.0, 1.5 * float(np.max(m_e + delta)))
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    _dispersion_inset(ax, m_t, delta)
    _residual_inset(ax, fits_doc, m_t)
    return fig


def _label(fit: dict) -> str:
    if not fit.get("success"):
        return f"{fit['model']}: fit failed"
    text = f"{fit['model']}  E = {fit['e']:.2f}" if fit.get("e") is not None else fit["model"]
    return text if fit.get("all_converged", True) else text + " (not converged everywhere)"


def _model_line(ax, fit: dict, doc: dict, grid: np.ndarray, overload_g: float, label: str,  # type: ignore[no-untyped-def]
                color: str | None = None) -> None:
    if not fit.get("success"):
        return
    try:
        me, ok = curve(fit, doc, grid, overload_g)
    except ValueError:
        return
    default, dash = STYLE.get(fit["model"], ("tab:gray", "-"))
    color = color or default
    ax.plot(grid, np.where(ok, me, np.nan), dash, color=color, lw=1.4, label=label)
    if not ok.all():  # never hide where the model cannot vouch for its values
        label = f"{fit['model']}: not converged (model cannot vouch)"
        shown = {t.get_label() for t in ax.get_lines()}
        ax.plot(grid, np.where(~ok, me, np.nan), ":", color="0.6", lw=1.0,
                label=label if label not in shown else "_nolegend_")


def _dispersion_inset(ax, m_t: np.ndarray, delta: np.ndarray) -> None:  # type: ignore[no-untyped-def]
    inset = ax.inset_axes((0.07, 0.66, 0.28, 0.27))
    inset.plot(m_t, delta, "o", ms=3, color="k")
    inset.set_title("(a) dispersion $\\Delta$ (g)", fontsize=7)
    inset.tick_params(labelsize=6)


def _residual_inset(ax, doc: dict, m_t: np.ndarray) -> None:  # type: ignore[no-untyped-def]
    inset = ax.inset_axes((0.58, 0.08, 0.38, 0.3))
    for fit in doc["fits"]:
        if fit.get("success") and fit.get("residuals"):
            color, _ = STYLE.get(fit["model"], ("tab:gray", "-"))
            inset.plot(m_t[: len(fit["residuals"])], fit["residuals"], "o-", ms=2, lw=0.8, color=color)
    inset.axhline(0.0, color="0.5", lw=0.5)
    inset.set_title("(b) $\\delta M_e / \\Delta$", fontsize=7)
    inset.tick_params(labelsize=6)


def overload_figure(fits_q0: dict, by_q: list[tuple[float, dict]], model: str) -> Figure:
    """Return Fig. 2: measured M_e(M_t) for each Q with ``model``'s Q = 0 prediction, and the collapse."""
    fig = Figure(figsize=(7.0, 5.0), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    ax.set_xlabel("poured mass $M_t$ (g)")
    ax.set_ylabel("apparent mass $M_e$ (g)")
    ax.set_title(f"overloads at $\\rho$ = {fits_q0['density_g_cm3']:.3f} g/cm$^3$; lines: {model} from the "
                 "Q = 0 fit")
    fit = next((f for f in fits_q0["fits"] if f["model"] == model), None)
    masses = [p["mass_total_g"] for _, e in by_q for p in e["points"]]
    if not masses or fit is None:
        _empty(ax, "no overload data at this density yet" if fit is not None else f"no {model} fit")
        return fig
    grid = np.linspace(0.0, 1.05 * max(masses), 200)
    inset = ax.inset_axes((0.6, 0.1, 0.36, 0.3))
    for i, (q, ens) in enumerate(by_q):
        _overload_series(ax, inset, fit, fits_q0, ens, grid, q, MARKERS[i % len(MARKERS)], f"C{i}")
    inset.set_title("$(M_e - M_\\infty f_0)/Q$", fontsize=7)
    inset.tick_params(labelsize=6)
    ax.set_xlim(0.0, None)
    top = max(p["mass_apparent_g"] + p["delta_g"] for _, e in by_q for p in e["points"])
    ax.set_ylim(0.0, 1.45 * top)  # head-room for the legend; unconverged spikes are clipped, not hidden
    ax.legend(loc="upper left", fontsize=7, ncol=2)
    return fig


def _overload_series(ax, inset, fit: dict, doc: dict, ens: dict, grid: np.ndarray, q: float, marker: str,  # type: ignore[no-untyped-def]
                     color: str) -> None:
    pts = ens["points"]
    m_t = np.array([p["mass_total_g"] for p in pts], float)
    m_e = np.array([p["mass_apparent_g"] for p in pts], float)
    ax.errorbar(m_t, m_e, yerr=[p["delta_g"] for p in pts], fmt=marker, ms=4, color=color, capsize=2,
                label=f"Q = {q:g} g")
    _model_line(ax, fit, doc, grid, q, f"prediction Q = {q:g} g", color)
    if q > 0 and fit.get("success") and len(pts):
        gravity, _ = curve(fit, doc, m_t, 0.0)
        inset.plot(m_t, (m_e - gravity) / q, marker, ms=3, color=color)
        g_me, g_ok = curve(fit, doc, grid, q)
        g_0, _ = curve(fit, doc, grid, 0.0)
        inset.plot(grid, np.where(g_ok, (g_me - g_0) / q, np.nan), "-", color="0.3", lw=0.8)


def _empty(ax, text: str) -> None:  # type: ignore[no-untyped-def]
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
