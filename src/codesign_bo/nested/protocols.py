"""The seam between the co-design loops and any plant (simulator, experiment, user's code).

A *plant* starts a *session* (one running simulation or experiment) for a plant design.  The
inner loop then advances the session one window at a time (paper Fig. 3): during a window the
control setting is held, the first ``settle_s`` seconds let transients die out, and the cost is
integrated over the following ``perform_s`` seconds (the performance period).  The computation
phase (choosing the next setting) happens between two calls and takes no plant time in a
simulation.

The BAT simulator, a user's own simulator and a person running a water-channel experiment are
interchangeable behind these two protocols.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..space import Space

__all__ = ["Plant", "Session", "WindowResult"]


@dataclass
class WindowResult:
    """Outcome of one window of a session.

    ``cost`` is the integral cost over the performance period only (settle excluded).
    ``success`` is False when the run failed during the window (unstable, slack tether,
    non-finite state ...); ``message`` then says why, and the session cannot continue.
    ``t`` and ``series`` hold the window's time series (both phases) for plots; ``info`` holds
    any scalar diagnostics the plant wants recorded (for example the minimum tether tension).
    """

    success: bool
    cost: float
    message: str = ""
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    series: dict[str, np.ndarray] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    def to_pandas(self) -> Any:
        """The window's time series as a ``pandas.DataFrame`` indexed by time ``t`` (s).

        >>> w = WindowResult(True, 1.5, t=np.array([0.0, 0.5]), series={"y": np.array([1.0, 2.0])})
        >>> w.to_pandas().loc[0.5, "y"]
        np.float64(2.0)
        """
        import pandas as pd

        df = pd.DataFrame({k: np.asarray(v) for k, v in self.series.items()}, index=self.t)
        df.index.name = "t"
        return df

    def plot(self, ax: Any = None) -> Any:
        """Every series against time in one axes (``ax`` or a new figure); returns the axes."""
        if ax is None:
            import matplotlib.pyplot as plt

            _fig, ax = plt.subplots(figsize=(7, 3.5))
        for name, values in self.series.items():
            ax.plot(self.t, values, lw=0.8, label=name)
        ax.set_xlabel("t [s]")
        ax.set_title(
            f"window: cost {self.cost:.4g}" + ("" if self.success else f" ({self.message})")
        )
        ax.legend(fontsize=7)
        return ax


@runtime_checkable
class Session(Protocol):
    """One running simulation or experiment for a fixed plant design."""

    def run_window(
        self, control: Mapping[str, float], settle_s: float, perform_s: float
    ) -> WindowResult:
        """Hold ``control`` for ``settle_s + perform_s`` seconds; return the performance-period cost."""
        ...

    def close(self) -> None:
        """Release resources; called once when the inner loop is done."""
        ...


@runtime_checkable
class Plant(Protocol):
    """Anything that can start a session for a plant design.

    ``plant_space`` and ``control_space`` name the parameters with bounds and units.  A plant
    must be picklable (it is sent to worker processes); build heavy, unpicklable objects (a
    compiled CasADi model) lazily, once per process, inside ``start``.
    """

    plant_space: Space
    control_space: Space

    def start(self, plant_design: Mapping[str, float]) -> Session:
        """Begin one run for ``plant_design`` (named, physical units)."""
        ...
