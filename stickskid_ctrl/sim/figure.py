"""The figure of a simulated run: the Fig. 14 panels (:meth:`SimulationResult.plot`)."""

import numpy as np

from ..model.plant import SKID

__all__ = ["plot_result"]


def plot_result(result, fig=None):
    """Plot U, phi, the position and T (with +-mu_s N) against time; skids shaded.

    Parameters
    ----------
    result : SimulationResult
    fig : matplotlib.figure.Figure, optional
        Draw into this figure; default a new 8 x 8 in one.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if fig is None:
        import matplotlib.pyplot as plt  # optional at import time: only plots need it

        fig = plt.figure(figsize=(8, 8))
    axes = fig.subplots(4, 1, sharex=True)
    t_us = result.t * 1e6
    p = result.params
    lin = result.mode == "linear"
    pos = result.position * (1e9 if lin else 1e6)
    panels = [
        (result.U, "U (V)"),
        (result.phi * 1e6, "phi (urad)"),
        (pos, "x (nm)" if lin else "theta (urad)"),
        (result.T * 1e3, "T (mN)"),
    ]
    skid = result.phase == SKID
    for ax, (y, label) in zip(axes, panels):
        ax.plot(t_us, y, lw=0.8)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if skid.any():
            lo, hi = np.nanmin(y), np.nanmax(y)
            ax.fill_between(t_us, lo, hi, where=skid, color="tab:red", alpha=0.15, lw=0, step="mid")
    lim = p.mu_s * p.N * 1e3
    axes[3].axhline(lim, color="k", ls="--", lw=0.7)
    axes[3].axhline(-lim, color="k", ls="--", lw=0.7, label="+-mu_s N")
    axes[3].legend(loc="upper right", fontsize=8)
    axes[3].set_xlabel("t (us)")
    step = result.period_displacement.mean() if result.period_displacement.size else float("nan")
    unit = "nm" if lin else "urad"
    fig.suptitle(
        f"{result.mode} mode, {getattr(result.drive, 'amplitude', '?')} V at "
        f"{getattr(result.drive, 'frequency', '?')} Hz: step {step * (1e9 if lin else 1e6):.2f} {unit} "
        f"(skids shaded)"
    )
    return fig
