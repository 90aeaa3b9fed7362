"""Time-series figure of a BAT run: pitch (with theta_sp), roll, heading error, zenith."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["plot_series"]

_PANELS = (
    ("pitch", "pitch [deg]"),
    ("roll", "roll [deg]"),
    ("heading_error", "heading error [deg]"),
    ("zenith", "zenith [deg]"),
)


def plot_series(t: np.ndarray, series: Mapping[str, np.ndarray], ax=None, title: str = ""):
    """Plot the four panels into ``ax`` (a sequence of 4 axes) or a new figure; returns the axes."""
    if ax is None:
        import matplotlib.pyplot as plt

        _fig, ax = plt.subplots(4, 1, sharex=True, figsize=(7, 7))
    axes = np.atleast_1d(ax).ravel()
    if axes.size < 4:
        raise ValueError("ax must hold 4 axes (pitch, roll, heading error, zenith)")
    for a, (name, label) in zip(axes, _PANELS, strict=False):
        a.plot(t, series[name], lw=0.8, label=name)
        if name == "pitch" and "theta_sp" in series:
            a.plot(t, series["theta_sp"], "k--", lw=0.8, label="theta_sp")
            a.legend(loc="best", fontsize=7)
        a.set_ylabel(label)
        a.grid(True, alpha=0.3)
    axes[3].set_xlabel("t [s]")
    if title:
        axes[0].set_title(title, fontsize=9)
    return axes
