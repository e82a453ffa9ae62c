"""Matplotlib helpers for the paper's figures (``ax=None`` style: return the Axes).

Every function draws on ``ax`` if given, else on a new figure, and returns the
Axes. Inputs may be NumPy or JAX arrays; lines carry exactly the data passed
(converted with ``np.asarray``), so tests and figure scripts can read them back.

* :func:`plot_vacf` — C_vv*(s*) with an error band (Fig. 3);
* :func:`plot_log_vacf` — −ln C_vv* vs ω₁**s* with the Enskog line (Figs. 6, 7);
* :func:`plot_msd` — MSD vs s* (Fig. 2), optionally with the fitted line;
* :func:`plot_theory_comparison` — D_MD/D_E vs α with error bars (Figs. 5, 8–11);
* :func:`plot_temperature` — T**(s*) (Fig. 1).

One style for every figure of the package (``granular figures``, ``granular plot``):
:data:`PAPER_STYLE` (matplotlib rcParams: one journal column, :data:`COLUMN_WIDTH`
inches wide, at :data:`DPI`, so a PNG is >= 1000 px wide; 8 pt text; legends placed
where they cover the fewest data points), applied by :func:`paper_style`, and
:func:`plain_log_ticks`, which labels a log axis with plain numbers ("6", not
"6x10^0").
"""
from __future__ import annotations

import numpy as np

__all__ = ["plot_vacf", "plot_log_vacf", "plot_msd", "plot_theory_comparison", "plot_temperature",
           "COLUMN_WIDTH", "FIGSIZE", "DPI", "PAPER_STYLE", "paper_style", "plain_log_ticks"]

#: Width of one journal column (inches): the default figure width.
COLUMN_WIDTH = 3.4
#: Default figure size (inches): a column wide, 3:4 high.
FIGSIZE = (COLUMN_WIDTH, 0.75 * COLUMN_WIDTH)
#: Default resolution of raster output (dots per inch): 3.4 in x 300 dpi = 1020 px.
DPI = 300
#: matplotlib rcParams of every figure (:func:`paper_style`).
PAPER_STYLE = {
    "figure.figsize": FIGSIZE,
    "figure.dpi": 100,
    "savefig.dpi": DPI,
    "figure.constrained_layout.use": True,
    "font.size": 8.0,
    "axes.titlesize": 8.0,
    "axes.labelsize": 8.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "legend.fontsize": 7.0,
    "legend.loc": "best",
    "legend.frameon": False,
    "lines.linewidth": 1.0,
    "lines.markersize": 4.0,
    "axes.linewidth": 0.6,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "axes.formatter.use_mathtext": True,
}


def paper_style():
    """Return a context manager that applies :data:`PAPER_STYLE` to the figures made inside it.

    Returns
    -------
    contextlib.AbstractContextManager
        ``matplotlib.rc_context(PAPER_STYLE)``.
    """
    import matplotlib

    return matplotlib.rc_context(PAPER_STYLE)


def _plain(value, _pos=None) -> str:
    """Format a tick value as a plain number: 6, 0.2, 20 (never 6x10^0)."""
    return f"{value:g}" if value > 0 else ""


def plain_log_ticks(ax, axis: str = "y"):
    """Label a log axis with plain numbers ("0.5", "6", "20") instead of powers of ten.

    Minor ticks (2-9 times a power of ten) are labelled too when the axis spans less
    than two decades, where major ticks alone would leave at most one label.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The Axes.
    axis : {"x", "y", "both"}
        Which axis (only those on a log scale are changed).

    Returns
    -------
    matplotlib.axes.Axes
        ``ax``.
    """
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    for name in ("x", "y") if axis == "both" else (axis,):
        a = ax.xaxis if name == "x" else ax.yaxis
        if a.get_scale() != "log":
            continue
        lo, hi = sorted(ax.get_xlim() if name == "x" else ax.get_ylim())
        a.set_major_formatter(FuncFormatter(_plain))
        if lo > 0 and hi / lo < 100.0:
            a.set_minor_locator(LogLocator(base=10.0, subs=(2.0, 3.0, 5.0)))
            a.set_minor_formatter(FuncFormatter(_plain))
        else:
            a.set_minor_formatter(NullFormatter())
    return ax


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    return ax


def plot_vacf(time, vacf, error=None, ax=None, label=None, band_sigma: float = 1.0, **kw):
    """C_vv*(s*) vs s* with a ±band_sigma·error band (Fig. 3).

    Parameters
    ----------
    time : array_like
        Lags s*.
    vacf : array_like
        C_vv*(s*) (normalised, dimensionless).
    error : array_like, optional
        Standard error of C per lag.
    ax : matplotlib.axes.Axes, optional
        Axes to draw on (default: a new figure).
    label : str, optional
        Legend label (a legend is drawn when given).
    band_sigma : float
        Half-width of the band in standard errors.
    **kw
        Passed to ``Axes.plot`` (``errorbar`` for :func:`plot_theory_comparison`).

    Returns
    -------
    matplotlib.axes.Axes
        The Axes drawn on.
    """
    ax = _axes(ax)
    t, c = np.asarray(time, float), np.asarray(vacf, float)
    (line,) = ax.plot(t, c, label=label, **kw)
    if error is not None:
        e = band_sigma * np.asarray(error, float)
        ax.fill_between(t, c - e, c + e, color=line.get_color(), alpha=0.25, lw=0)
    ax.set_xlabel(r"$s^*$")
    ax.set_ylabel(r"$C_{vv}^*(s^*)$")
    if label is not None:
        ax.legend()
    return ax


def plot_log_vacf(time, vacf, omega1: float, ax=None, label=None, enskog: bool = True,
                  **kw):
    """−ln C_vv* vs ω₁**s* (Figs. 6–7); the Enskog result −ln C = ω₁s is the diagonal.

    Points with C ≤ 0 (noise) are left out.

    Parameters
    ----------
    time : array_like
        Lags s*.
    vacf : array_like
        C_vv*(s*).
    omega1 : float
        ω₁** of Eq. (14) (s*⁻¹), the x-axis scale.
    ax : matplotlib.axes.Axes, optional
        Axes to draw on (default: a new figure).
    label : str, optional
        Legend label (a legend is drawn when given).
    enskog : bool
        Draw the Enskog diagonal −ln C = ω₁**s*.
    **kw
        Passed to ``Axes.plot`` (``errorbar`` for :func:`plot_theory_comparison`).

    Returns
    -------
    matplotlib.axes.Axes
        The Axes drawn on.
    """
    ax = _axes(ax)
    t, c = np.asarray(time, float), np.asarray(vacf, float)
    ok = c > 0
    x = omega1 * t[ok]
    ax.plot(x, -np.log(c[ok]), label=label, **kw)
    if enskog and x.size:
        ax.plot([0, x.max()], [0, x.max()], "k-", lw=1.5, label="Enskog")
    ax.set_xlabel(r"$\omega_1^{**} s^*$")
    ax.set_ylabel(r"$-\ln C_{vv}^*$")
    if label is not None:
        ax.legend()
    return ax


def plot_msd(time, msd, ax=None, label=None, fit=None, error=None, **kw):
    """MSD (ℓ²) vs s* (Fig. 2). ``fit`` = (slope, intercept) draws the fitted line dashed.

    Parameters
    ----------
    time : array_like
        s*.
    msd : array_like
        Mean squared displacement (ℓ²).
    ax : matplotlib.axes.Axes, optional
        Axes to draw on (default: a new figure).
    label : str, optional
        Legend label (a legend is drawn when given).
    fit : (float, float), optional
        (slope in ℓ²/s*, intercept in ℓ²) of the fitted line (slope = 2dD, Eq. 11).
    error : array_like, optional
        Standard error of the MSD (band).
    **kw
        Passed to ``Axes.plot`` (``errorbar`` for :func:`plot_theory_comparison`).

    Returns
    -------
    matplotlib.axes.Axes
        The Axes drawn on.
    """
    ax = _axes(ax)
    t, m = np.asarray(time, float), np.asarray(msd, float)
    (line,) = ax.plot(t, m, label=label, **kw)
    if error is not None:
        e = np.asarray(error, float)
        ax.fill_between(t, m - e, m + e, color=line.get_color(), alpha=0.25, lw=0)
    if fit is not None:
        slope, icpt = fit
        ax.plot(t, slope * t + icpt, "--", color=line.get_color(), lw=1)
    ax.set_xlabel(r"$s^*$")
    ax.set_ylabel(r"$\langle|\Delta q^{**}|^2\rangle$")
    if label is not None:
        ax.legend()
    return ax


def plot_theory_comparison(alpha, ratio, error=None, ax=None, label=None, theory=None,
                           reference: float | None = 1.0, fmt: str = "o-", **kw):
    """D_MD/D_E (or any normalised D) vs α with error bars (Figs. 5, 8–11).

    Parameters
    ----------
    alpha : array_like
        Restitution α.
    ratio : array_like
        D_MD/D_E (or another normalised D), dimensionless.
    error : array_like, optional
        Its standard errors.
    ax : matplotlib.axes.Axes, optional
        Axes to draw on (default: a new figure).
    label : str, optional
        Legend label (a legend is drawn when given).
    theory : (array_like, array_like), optional
        (α grid, values) drawn as a heavy line (e.g. the Enskog α-dependence
        normalised at α = 1, Figs. 9–11).
    reference : float or None
        A dotted horizontal line (1 for D_MD/D_E); None for none.
    fmt : str
        Marker/line format of ``errorbar``.
    **kw
        Passed to ``Axes.plot`` (``errorbar`` for :func:`plot_theory_comparison`).

    Returns
    -------
    matplotlib.axes.Axes
        The Axes drawn on.
    """
    ax = _axes(ax)
    a, r = np.asarray(alpha, float), np.asarray(ratio, float)
    yerr = None if error is None else np.asarray(error, float)
    ax.errorbar(a, r, yerr=yerr, fmt=fmt, capsize=3, label=label, **kw)
    if theory is not None:
        ta, tv = theory
        ax.plot(np.asarray(ta, float), np.asarray(tv, float), "k-", lw=2.5, label="theory")
    if reference is not None:
        ax.axhline(reference, color="0.5", ls=":", lw=1)
    ax.set_xlabel(r"$\alpha$")
    ax.set_ylabel(r"$D_{MD}/D_E$")
    if label is not None or theory is not None:
        ax.legend()
    return ax


def plot_temperature(time, temperature, ax=None, label=None, steady=None, **kw):
    """T**(s*) vs s* (Fig. 1); ``steady`` draws ⟨T**⟩ as a dashed line.

    Parameters
    ----------
    time : array_like
        s*.
    temperature : array_like
        T**(s*).
    ax : matplotlib.axes.Axes, optional
        Axes to draw on (default: a new figure).
    label : str, optional
        Legend label (a legend is drawn when given).
    steady : float, optional
        ⟨T**⟩, drawn dashed.
    **kw
        Passed to ``Axes.plot`` (``errorbar`` for :func:`plot_theory_comparison`).

    Returns
    -------
    matplotlib.axes.Axes
        The Axes drawn on.
    """
    ax = _axes(ax)
    t, T = np.asarray(time, float), np.asarray(temperature, float)
    (line,) = ax.plot(t, T, label=label, **kw)
    if steady is not None:
        ax.axhline(float(steady), color=line.get_color(), ls="--", lw=1)
    ax.set_xlabel(r"$s^*$")
    ax.set_ylabel(r"$T^{**}$")
    if label is not None:
        ax.legend()
    return ax
