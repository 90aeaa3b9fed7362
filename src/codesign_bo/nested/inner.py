"""The inner loop: online tuning of the control parameters during one running session.

Paper section "Continuous controller optimization" (Fig. 3) and Algorithm 1, lines 5 to 7:
each BO iteration of the inner loop is one *window* of the running simulation or experiment.
The control setting chosen for the window is held; the first part of the window (settling)
lets transients from the previous setting die out; the cost of Eq. 42 is integrated over the
performance period only; the next setting is computed (EI, Eq. 12 to 15) before the next
window.  The loop stops by the convergence rule of Eq. 24, or when the experiment's windows
(``schedule.n_windows``, e.g. T_exp = 1200 s) run out.

Noise-aware (``noise_aware=True``), for a rig whose windows are noisy: the tuner's GP learns
the noise level, the setting reported is the one with the lowest posterior mean of J among
those flown, with that mean and its standard error (not the luckiest sample, which is biased
low: the winner's curse), and Eq. 24 is applied to that estimate after each window.  With
``confirm_window=True`` the last window re-flies the chosen setting (as extremum seeking ends
with a dither-off window) and the estimate there includes it.

Warm-started (:meth:`OnlineTuner.warm_started`, from a simulated flight of the same design):
the tuner's GP is the multi-source model of :mod:`codesign_bo.bo.multisource` with the
simulated windows' J(theta) as the simulator source (its crashed windows at its worst cost:
:func:`~codesign_bo.nested.simulation.window_rows`), and the first window flies the
simulator's best setting ``p_c*(p_p)``; one initial setting instead of two.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from ..bo.optimizer import BatchBayesianOptimizer
from ..bo.stopping import INNER_CONVERGENCE, ConvergenceRule
from ..errors import InvalidInputError
from ..space import Space
from .protocols import Session, WindowResult
from .windows import WindowSchedule

__all__ = ["InnerResult", "OnlineTuner", "WindowTrace", "inner_tuner", "skipped"]


@dataclass
class WindowTrace:
    """One window of the inner loop: the setting held, its performance-period cost, outcome."""

    k: int
    control: dict[str, float]
    cost: float
    success: bool
    message: str = ""
    t_start: float = 0.0
    best_cost: float = float("nan")
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class InnerResult:
    """``p_c*(p_p)`` (``best_control``), the cost J there (``best_cost``) and the window trace.

    ``success`` is True when at least one window succeeded: ``best_*`` is then the best
    setting that ran (noise-aware: by posterior mean, ``best_cost`` that mean and
    ``best_cost_se`` its standard error; ``best_sample_cost`` is the lowest window cost flown
    and ``noise_sd`` the noise the tuner learned; ``confirmed`` says the last window re-flew
    the chosen setting).  The noise-aware fields are None (and left out of :meth:`to_dict`)
    for a tuner that is neither noise-aware nor confirming.  A crash (failed window) is
    reported in ``message``, ``stop_reason`` and the trace even when earlier or later windows
    succeeded; ``restarts`` counts the fresh sessions started after crashes.  ``success`` is
    False when no window succeeded.
    """

    success: bool
    message: str
    best_control: dict[str, float] | None
    best_cost: float | None
    converged: bool
    stop_reason: str
    windows: list[WindowTrace]
    wall_time_s: float = 0.0
    series: dict[str, list[float]] = field(default_factory=dict)
    restarts: int = 0
    best_cost_se: float | None = None
    best_sample_cost: float | None = None
    noise_sd: float | None = None
    confirmed: bool | None = None

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for k in _NOISE_FIELDS:  # a plain tuner's results stay as they were
            if out[k] is None:
                del out[k]
        return out

    def to_pandas(self) -> Any:
        """One row per window: ``k``, one column per control parameter, ``cost``, ``success``,
        ``message``, ``t_start``, ``best_cost`` (:func:`codesign_bo.tables.window_frame`).

        >>> r = InnerResult(True, "", {"u": 0.3}, 1.0, False, "window budget", [
        ...     WindowTrace(0, {"u": 0.7}, 2.0, True, best_cost=2.0),
        ...     WindowTrace(1, {"u": 0.9}, float("nan"), False, "crashed", best_cost=2.0),
        ...     WindowTrace(2, {"u": 0.3}, 1.0, True, best_cost=1.0)])
        >>> df = r.to_pandas()
        >>> df[["k", "u", "cost", "success"]]
           k    u  cost  success
        0  0  0.7   2.0     True
        1  1  0.9   NaN    False
        2  2  0.3   1.0     True
        >>> df["message"].tolist()
        ['', 'crashed', '']
        """
        from ..tables import window_frame

        return window_frame(self.windows)

    def plot(self, ax: Any = None) -> Any:
        """Each window's cost and the best so far, a failed window as a shaded band (never a
        cost of 0) (:func:`codesign_bo.figures.plot_windows`); returns the axes.

        >>> r = InnerResult(True, "", {"u": 0.3}, 1.0, False, "window budget", [
        ...     WindowTrace(0, {"u": 0.7}, 2.0, True),
        ...     WindowTrace(1, {"u": 0.9}, float("nan"), False, "crashed")])
        >>> ax = r.plot()
        >>> len(ax.lines[0].get_xdata()), len(ax.patches)
        (1, 1)
        """
        from ..figures import plot_windows

        return plot_windows(self.windows, ax)


#: A noise-aware flight reports a standard error only with at least this many windows flown.
MIN_WINDOWS_FOR_SE = 3

_NOISE_FIELDS = ("best_cost_se", "best_sample_cost", "noise_sd", "confirmed")


def _concat_series(parts: list[tuple[float, WindowResult]], every: int) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}
    for t0, res in parts:
        if res.t.size == 0:
            continue
        out.setdefault("t", []).extend((t0 + np.asarray(res.t)[::every]).tolist())
        for name, values in res.series.items():
            out.setdefault(name, []).extend(np.asarray(values)[::every].tolist())
    return out


def skipped(res: WindowResult) -> bool:
    """Whether a window was skipped: the session would not fly its setting (a lab's flight
    software vetoing it, ``info["skipped"]`` its reason) and flew nothing."""
    return not res.success and bool(res.info.get("skipped"))


class OnlineTuner:
    """Inner-loop BO over the control space, one window at a time, within one session.

    A window the session skips (:func:`skipped`: it would not fly that setting) is not a
    flown window: the setting is told to the tuner's optimizer as failed (with
    ``failures="worst"`` the GP holds it at the worst cost seen, so the next choice moves
    away), and another setting is asked in its place, up to
    :attr:`max_consecutive_skips` in a row; then the flight stops.

    >>> from codesign_bo import Space
    >>> from codesign_bo.nested.windows import WindowSchedule
    >>> from codesign_bo.nested.protocols import WindowResult
    >>> class Quadratic:  # a session whose window cost is (u - 0.3)^2 over the performance period
    ...     def run_window(self, control, settle_s, perform_s):
    ...         return WindowResult(True, perform_s * (control["u"] - 0.3) ** 2)
    ...     def close(self):
    ...         pass
    >>> tuner = OnlineTuner(Space({"u": (0.0, 1.0)}), WindowSchedule(settle_s=5.0, perform_s=10.0, experiment_s=300.0))
    >>> result = tuner.run(Quadratic())
    >>> abs(result.best_control["u"] - 0.3) < 0.05, result.success
    (True, True)
    """

    #: Skipped settings in a row after which the flight stops.
    max_consecutive_skips: int = 5

    def __init__(
        self,
        control_space: Space,
        schedule: WindowSchedule,
        *,
        convergence: ConvergenceRule | None = None,
        seed: int = 0,
        n_initial: int = 2,
        max_windows: int | None = None,
        noise_free: bool = False,
        keep_series_every: int = 0,
        max_restarts: int = 0,
        failures: str = "worst",
        noise_aware: bool = False,
        confirm_window: bool = False,
        simulated: list[dict[str, Any]] | None = None,
        source_model: str = "ar1",
    ) -> None:
        if not isinstance(control_space, Space):
            raise InvalidInputError(
                "control_space", f"expected a Space, got {type(control_space).__name__}"
            )
        if not isinstance(schedule, WindowSchedule):
            raise InvalidInputError(
                "schedule", f"expected a WindowSchedule, got {type(schedule).__name__}"
            )
        self.control_space = control_space
        self.schedule = schedule
        self.convergence = convergence if convergence is not None else INNER_CONVERGENCE
        self.seed = int(seed)
        self.n_initial = int(n_initial)
        for name, flag in (("noise_aware", noise_aware), ("confirm_window", confirm_window)):
            if not isinstance(flag, bool):
                raise InvalidInputError(name, f"must be True or False, got {flag!r}")
        self.noise_aware = noise_aware
        self.confirm_window = confirm_window
        n = schedule.n_windows if max_windows is None else min(int(max_windows), schedule.n_windows)
        if n < self.n_initial + confirm_window:
            raise InvalidInputError(
                "schedule",
                f"only {n} windows fit, fewer than the {self.n_initial} initial settings"
                + (" and the confirmation window" if confirm_window else ""),
            )
        self.max_windows = n
        self.noise_free = noise_free
        self.keep_series_every = int(keep_series_every)
        if isinstance(max_restarts, bool) or not isinstance(max_restarts, int) or max_restarts < 0:
            raise InvalidInputError(
                "max_restarts", f"must be a non-negative integer, got {max_restarts!r}"
            )
        self.max_restarts = max_restarts
        if failures not in ("exclude", "worst"):
            raise InvalidInputError("failures", f"must be 'exclude' or 'worst', got {failures!r}")
        self.failures = failures
        self.simulated = [dict(r) for r in simulated or []]
        self.source_model = source_model

    def warm_started(
        self,
        simulated: list[dict[str, Any]],
        source_model: str = "ar1",
        epsilon: float | None = None,
    ) -> OnlineTuner:
        """This tuner warm-started from a simulated flight: ``simulated`` are its windows as
        ``{"design": control, "cost": J}`` rows (the simulator's J(theta) curve); the first
        window flies the best of them, the GP models the rig as that curve corrected
        (``source_model``), and one initial setting replaces the two space-filling ones.
        ``epsilon``: Eq. 24's relative tolerance for this flight (``None``: the tuner's own)."""
        new = copy.copy(self)
        new.simulated = [dict(r) for r in simulated]
        new.source_model = source_model
        if new.simulated:
            new.n_initial = 1
        if epsilon is not None:
            new.convergence = replace(new.convergence, epsilon=float(epsilon), relative=True)
        return new

    def run(
        self,
        session: Session,
        on_window: Callable[[WindowTrace], None] | None = None,
        restart: Callable[[], Session] | None = None,
    ) -> InnerResult:
        """Tune the control setting over the windows of ``session`` (closed at the end).

        When a window fails (the plant crashed: slack tether, divergence ...) the setting is
        told to the tuner as failed; with ``restart`` (a callable that starts a fresh session
        for the same plant design, as an operator relaunches the model) and restarts left
        (``max_restarts``), tuning goes on in the new session, otherwise it stops there.
        With ``failures="worst"`` (default) a failed setting enters the GP at the worst cost
        seen, so the tuner moves away from settings that crash the plant.  The result is a
        success when at least one window succeeded: ``best_control`` is then the best setting
        that flew, and ``restarts`` and the failed windows are in the trace.
        """
        t_wall = time.perf_counter()
        opt = BatchBayesianOptimizer(
            self.control_space,
            batch_size=1,
            seed=self.seed,
            n_initial=self.n_initial,
            noise_free=self.noise_free,
            convergence=self.convergence,
            failures=self.failures,
            noise_aware=self.noise_aware,
            simulated=self.simulated or None,
            source_model=self.source_model,
        )
        traces: list[WindowTrace] = []
        parts: list[tuple[float, WindowResult]] = []
        queue: list[dict[str, float]] = []
        message, converged, reason = "", False, ""
        restarts = 0
        searched = self.max_windows - self.confirm_window  # the last window confirms
        session_ok = True
        try:
            for k in range(searched):
                if not queue:
                    queue = opt.ask()
                control = queue.pop(0)
                t_start = k * self.schedule.window_s
                res = session.run_window(control, self.schedule.settle_s, self.schedule.perform_s)
                skips = 0
                while skipped(res):  # the session would not fly this setting: choose another
                    skips += 1
                    opt.tell_failed([control], f"skipped: {res.info['skipped']}")
                    if skips >= self.max_consecutive_skips:
                        break
                    control = queue.pop(0) if queue else opt.ask()[0]
                    res = session.run_window(
                        control, self.schedule.settle_s, self.schedule.perform_s
                    )
                if skipped(res):
                    reason = (
                        f"the session skipped {skips} settings in a row (last: "
                        f"{res.info['skipped']})"
                    )
                    session_ok = False
                    break
                if self.keep_series_every:
                    parts.append((t_start, res))
                cost = float(res.cost)
                if not res.success or not np.isfinite(cost):
                    message = res.message or f"window {k} returned a non-finite cost {cost!r}"
                    opt.tell_failed([control], message)
                    traces.append(
                        WindowTrace(
                            k,
                            control,
                            cost,
                            False,
                            message,
                            t_start,
                            opt.best[1] if opt.n_complete else float("nan"),
                            dict(res.info),
                        )
                    )
                    if on_window:
                        on_window(traces[-1])
                    if restart is None or restarts >= self.max_restarts:
                        reason, session_ok = "session failed", False
                        break
                    session.close()
                    session = restart()
                    restarts += 1
                    queue = []
                    continue
                opt.tell([control], [cost])
                traces.append(
                    WindowTrace(
                        k, control, cost, True, res.message, t_start, opt.best[1], dict(res.info)
                    )
                )
                if on_window:
                    on_window(traces[-1])
                if not queue:
                    status = opt.status()
                    if status.converged:
                        converged, reason = True, status.reason
                        break
            else:
                reason = f"window budget of {self.max_windows} windows ({self.schedule.experiment_s:g} s) used"
            noise = self._estimate(opt) if opt.n_complete else {}
            if self.confirm_window and session_ok and opt.n_complete:
                noise, failed = self._confirm(opt, session, noise, traces, parts, on_window)
                message = failed or message
        finally:
            session.close()
        best_control, best_cost = opt.best if opt.n_complete else (None, None)
        if "best_control" in noise:
            best_control, best_cost = noise.pop("best_control"), noise.pop("best_cost")
        return InnerResult(
            success=opt.n_complete > 0,
            message=message,
            best_control=best_control,
            best_cost=best_cost,
            converged=converged,
            stop_reason=reason,
            windows=traces,
            wall_time_s=time.perf_counter() - t_wall,
            series=_concat_series(parts, self.keep_series_every) if self.keep_series_every else {},
            restarts=restarts,
            **noise,
        )

    def _estimate(self, opt: BatchBayesianOptimizer) -> dict[str, Any]:
        """The noise-aware fields of the result (empty for a plain tuner)."""
        if not (self.noise_aware or self.confirm_window):
            return {}
        samples = [h["cost"] for h in opt.history if h["state"] == "complete"]
        out: dict[str, Any] = {"best_sample_cost": min(samples), "confirmed": False}
        if self.noise_aware:
            pb = opt.posterior_best()
            out |= {
                "best_control": pb.design,
                "best_cost": pb.cost,
                # fewer windows than MIN_WINDOWS_FOR_SE cannot estimate the noise: no
                # standard error (the outer loop then gives it the others' median variance)
                "best_cost_se": pb.se if len(samples) >= MIN_WINDOWS_FOR_SE else None,
                "noise_sd": pb.noise_sd,
            }
        return out

    def _confirm(self, opt, session, noise, traces, parts, on_window):
        """Fly the chosen setting once more in the last window; the estimate there then
        includes it (noise-aware), or it is the window's own cost."""
        control = noise.get("best_control", opt.best[0])
        k = len(traces)
        t_start = k * self.schedule.window_s
        res = session.run_window(control, self.schedule.settle_s, self.schedule.perform_s)
        if skipped(res):  # the session would not fly it again: no confirmation
            return noise, ""
        if self.keep_series_every:
            parts.append((t_start, res))
        cost = float(res.cost)
        ok = res.success and np.isfinite(cost)
        message = "" if ok else (res.message or f"window {k} returned a non-finite cost {cost!r}")
        if ok:
            opt.tell([control], [cost], allow_unasked=True)
            noise = {**noise, "confirmed": True, "best_control": dict(control)}
            if self.noise_aware:
                mean, sd = opt.predict([control])
                n_ok = sum(h["state"] == "complete" for h in opt.history)
                noise_sd = opt.posterior_best().noise_sd
                floor = 0.0 if noise_sd is None else noise_sd / math.sqrt(n_ok)
                se = max(sd[0], floor) if n_ok >= MIN_WINDOWS_FOR_SE else None
                noise |= {"best_cost": mean[0], "best_cost_se": se, "noise_sd": noise_sd}
            else:
                noise["best_cost"] = cost
            noise["best_sample_cost"] = min(noise["best_sample_cost"], cost)
        traces.append(
            WindowTrace(
                k,
                dict(control),
                cost,
                bool(ok),
                message,
                t_start,
                noise.get("best_cost", float("nan")),
                dict(res.info),
            )
        )
        if on_window:
            on_window(traces[-1])
        return noise, message


def _seed_for(seed: int, iteration: int, index: int) -> int:
    return int(
        np.random.SeedSequence([int(seed), 1, int(iteration), int(index)]).generate_state(1)[0]
        % 2**31
    )


def inner_tuner(
    control_space: Space,
    schedule: WindowSchedule,
    *,
    seed: int,
    iteration: int,
    index: int,
    convergence: ConvergenceRule,
    max_windows: int | None = None,
    max_restarts: int = 0,
    keep_series_every: int = 0,
    noise_aware: bool = False,
    confirm_window: bool = False,
) -> OnlineTuner:
    """The inner loop of design ``index`` of batch ``iteration`` (its seed follows from the
    run's ``seed``), the same for the automated loop and a lab campaign
    (:meth:`~codesign_bo.settings.CoDesignSettings.inner_tuner` builds it from the settings)."""
    return OnlineTuner(
        control_space,
        schedule,
        convergence=convergence,
        seed=_seed_for(seed, iteration, index),
        max_windows=max_windows,
        keep_series_every=keep_series_every,
        max_restarts=max_restarts,
        noise_aware=noise_aware,
        confirm_window=confirm_window,
    )


def tuner_settings(tuner: OnlineTuner) -> Mapping[str, Any]:
    """The settings of a tuner as plain data (for run configs)."""
    return {
        "schedule": asdict(tuner.schedule),
        "convergence": asdict(tuner.convergence),
        "seed": tuner.seed,
        "n_initial": tuner.n_initial,
        "max_windows": tuner.max_windows,
        "noise_free": tuner.noise_free,
        "max_restarts": tuner.max_restarts,
        "failures": tuner.failures,
        **({"noise_aware": True} if tuner.noise_aware else {}),
        **({"confirm_window": True} if tuner.confirm_window else {}),
        **({"simulated": len(tuner.simulated)} if tuner.simulated else {}),
    }
