"""The simulator's own optimum of design and setting together, found precisely once the rig
agrees with the simulator (``SimulatorSettings.trusted_optimum``).

The co-design loops tune each design's setting online, window by window, and stop by Eq. 24,
so the simulator's optimum they know is as exact as a few windows and a few designs make it.
The simulator is cheap, smooth and deterministic (the loops fly it so: not noise-aware), so
where the first prototypes fly as the simulator says, this module spends more simulated time
on one question: which design *and* setting the simulator says are best. Each evaluation is
one fresh simulated flight held at one setting for one window (the schedule's settle and
performance periods: the performance index J of Eq. 42 over that window), and the search is SciPy's bounded
Nelder-Mead simplex over design and setting together (in the unit cube), from the best
simulated design the loop knows and the setting its simulated flight chose. A window that
does not fly counts as worse than every one that did. The answer is the lowest window
cost (the simulator is deterministic, so the lowest is not the luckiest).

The windows are kept in a store run ``<run>/simulator-optimum``, one batch each, its design
the plant design and its ``control_best`` the setting it was held at: a kill loses none, and
a resumed search asks the same points in the same order and flies only the ones it has not.
The answer is its last batch (``kind: "simulator-optimum"``).

>>> from codesign_bo.store import Store
>>> from codesign_bo.plants.bat import BATPlant, PLANT_SPACE, CONTROL_SPACE
>>> books = SimulatorOptimum(Store.memory(), "run")
>>> start = {"x_cm_offset": 0.0, "area_h": 0.002, "theta_sp": 10.0}
>>> best = books.search(BATPlant(), PLANT_SPACE, CONTROL_SPACE, (20.0, 40.0), 24, start)
>>> best["evaluations"], sorted(best["design"]), sorted(best["control"])
(24, ['area_h', 'x_cm_offset'], ['theta_sp'])
>>> books.search(BATPlant(), PLANT_SPACE, CONTROL_SPACE, (20.0, 40.0), 24, start) == best
True
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

from ..errors import InvalidInputError
from ..space import Space
from ..store import EvaluationState

#: Simulated windows spent on the simulator's optimum once trusted
#: (``SimulatorSettings.trusted_optimum``'s default where it is on).
OPTIMUM_EVALUATIONS = 64

#: The first simplex's edge, as a fraction of each parameter's range.
SIMPLEX_SCALE = 0.05

_KIND = "simulator-optimum"


def joint_window(
    simulator: Any,
    design: Mapping[str, float],
    control: Mapping[str, float],
    settle_s: float,
    perform_s: float,
) -> dict[str, Any]:
    """One fresh simulated flight of ``design`` held at ``control`` for one window: the
    window's cost, or why it did not fly (plain data, never raises)."""
    t0 = time.perf_counter()
    try:
        session = simulator.start(dict(design))
        try:
            w = session.run_window(dict(control), settle_s, perform_s)
        finally:
            session.close()
        ok = bool(w.success) and w.cost is not None and math.isfinite(w.cost)
        return {
            "success": ok,
            "cost": float(w.cost) if ok else None,
            "message": "" if ok else (getattr(w, "message", "") or "did not fly"),
            "wall_time_s": time.perf_counter() - t0,
        }
    except Exception as exc:  # a simulator that raises: the window did not fly
        return {
            "success": False,
            "cost": None,
            "message": f"{type(exc).__name__}: {exc}",
            "wall_time_s": time.perf_counter() - t0,
        }


class _Spent(Exception):
    """The search's window budget is spent."""


class SimulatorOptimum:
    """The books of one run's search for the simulator's optimum (the store run
    ``<name>/simulator-optimum``)."""

    def __init__(self, store: Any, name: str) -> None:
        self.store = store
        self.run_name = f"{name}/simulator-optimum"
        self.of = name

    def _run_id(self, create: bool) -> int | None:
        run = self.store.find_run(self.run_name)
        if run is not None:
            return run.id
        if not create:
            return None
        return self.store.create_run(self.run_name, {"source": "simulator", "of": self.of})

    def result(self) -> dict[str, Any] | None:
        """The stored answer, ``{"design", "control", "cost", "evaluations", "wall_time_s"}``
        (the windows' compute time; None: not searched yet)."""
        run = self._run_id(False)
        if run is None:
            return None
        answer = [b for b in self.store.batches(run) if b.diagnostics.get("kind") == _KIND]
        if not answer:
            return None
        d = answer[-1].diagnostics
        windows = self.store.evaluations(run)
        return {
            "design": dict(d["design"]),
            "control": dict(d["control"]),
            "cost": d["cost"],
            "evaluations": d["evaluations"],
            "wall_time_s": sum(e.wall_time_s or 0.0 for e in windows),
        }

    def search(
        self,
        simulator: Any,
        plant_space: Space,
        control_space: Space,
        schedule: tuple[float, float],
        evaluations: int,
        start: Mapping[str, float],
        scale: float = SIMPLEX_SCALE,
    ) -> dict[str, Any]:
        """The simulator's optimum of design and setting (searched now, or the stored answer).

        ``schedule``: a window's settle and performance periods (s); ``evaluations``: the
        windows the search may fly; ``start``: the design and setting it starts from (one
        mapping over both spaces' names); ``scale``: the first simplex's edge.  Raises
        :class:`~codesign_bo.errors.InvalidInputError` if no window flew."""
        done = self.result()
        if done is not None:
            return done
        from scipy.optimize import minimize

        settle_s, perform_s = schedule
        run = self._run_id(True)
        names_p, names_c = plant_space.names, control_space.names
        joint = Space([*plant_space.parameters, *control_space.parameters])
        self.store.requeue_running(run)
        # the windows flown so far, by point: a resumed search asks the same points in the
        # same order (the simulator is deterministic) and flies only those it has not
        known = {self._key(p): c for p, c in self._rows(run, names_p, names_c)}

        def cost(u: Any) -> float:
            point = joint.from_unit(u)
            key = self._key(point)
            if key not in known:
                if len(known) >= evaluations:
                    raise _Spent
                known[key] = self._fly(
                    run, len(known), simulator, point, names_p, names_c, settle_s, perform_s
                )
            c = known[key]
            if c is not None:
                return c
            # a body that does not fly: worse than every one that did
            flown = [v for v in known.values() if v is not None]
            return max(flown) + abs(max(flown)) + 1.0 if flown else 1.0

        x0 = joint.to_unit(start)
        simplex = [x0] + [self._step(x0, i, scale) for i in range(joint.dim)]
        try:
            minimize(
                cost,
                x0,
                method="Nelder-Mead",
                bounds=[(0.0, 1.0)] * joint.dim,
                options={
                    "initial_simplex": simplex,
                    "maxfev": evaluations,
                    "xatol": 1e-4,
                    "fatol": 0.0,
                },
            )
        except _Spent:
            pass
        best = min(
            ((p, c) for p, c in self._rows(run, names_p, names_c) if c is not None),
            key=lambda pc: pc[1],
            default=None,
        )
        if best is None:
            raise InvalidInputError(
                "simulator", "no simulated window flew during the search for its optimum"
            )
        point, value = best
        answer = {
            "design": {n: point[n] for n in names_p},
            "control": {n: point[n] for n in names_c},
            "cost": value,
            "evaluations": len(known),
        }
        self.store.add_batch(
            run,
            len(known),
            [answer["design"]],
            diagnostics={"iteration": len(known), "kind": _KIND, **answer},
        )
        return self.result()

    def _fly(self, run, k, simulator, point, names_p, names_c, settle_s, perform_s):
        """Fly (and keep) one window at ``point``; its cost, or None where it did not fly."""
        design = {n: point[n] for n in names_p}
        control = {n: point[n] for n in names_c}
        # a window a kill left running (then pending again) is this one: the same point
        pending = [e for e in self.store.evaluations(run, state=["pending"]) if e.iteration == k]
        if pending:
            eid = pending[0].id
        else:
            (eid,) = self.store.add_batch(
                run, k, [design], diagnostics={"iteration": k, "kind": "simulated-joint"}
            )
        self.store.mark_running(eid)
        out = joint_window(simulator, design, control, settle_s, perform_s)
        if out["success"]:
            self.store.complete(
                eid,
                out["cost"],
                control_best=control,
                result={"source": "simulator"},
                wall_time_s=out["wall_time_s"],
            )
            return out["cost"]
        self.store.fail(
            eid,
            out["message"] or "did not fly",
            result={"source": "simulator", "control": control},
            wall_time_s=out["wall_time_s"],
        )
        return None

    @staticmethod
    def _key(point: Mapping[str, float]) -> tuple[float, ...]:
        return tuple(round(float(v), 12) for v in point.values())

    @staticmethod
    def _step(x0: Any, i: int, scale: float) -> Any:
        """The simplex vertex ``scale`` from ``x0`` along axis ``i`` (inward at a face)."""
        x = x0.copy()
        x[i] = x[i] + scale if x[i] + scale <= 1.0 else x[i] - scale
        return x

    # ------------------------------------------------------------------ internals
    def _rows(self, run: int, names_p: tuple[str, ...], names_c: tuple[str, ...]) -> list[Any]:
        """The finished windows, in order: (joint point, cost or None when it did not fly)."""
        out = []
        for e in self.store.evaluations(run):
            if e.state == EvaluationState.COMPLETE:
                control = e.control_best
            elif e.state == EvaluationState.FAILED:
                control = (e.result or {}).get("control")
            else:
                continue
            if not control:
                continue
            point = {**{n: e.design[n] for n in names_p}, **{n: control[n] for n in names_c}}
            cost = e.cost if e.state == EvaluationState.COMPLETE else None
            out.append((point, cost))
        return out
