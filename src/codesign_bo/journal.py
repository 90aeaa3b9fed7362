"""The books of one co-design run: a store run bound to its outer optimizer.

The automated loop (:class:`~codesign_bo.nested.codesign.NestedCoDesign`) and a lab campaign
(:mod:`codesign_bo.campaign`) keep their books the same way, through a :class:`Journal`:

* :meth:`Journal.ask` chooses a batch (local penalization, Algorithm 3) and records it with
  its pending evaluations in one transaction; the designs come back with the store's ids;
* results are told **by id** (:meth:`complete`, :meth:`fail`, :meth:`retry`), never found by
  matching coordinates; the store is written first, then the optimizer, so a refused result
  changes neither;
* the optimizer and the store speak one vocabulary (:mod:`codesign_bo.vocabulary`: the same
  states and field names), and ``Journal(...)`` rebuilds the optimizer from the stored rows
  and batch diagnostics (never from a pickle), asking exactly what the original would have
  asked next.

>>> from codesign_bo import Space
>>> from codesign_bo.store import Store
>>> store = Store.memory()
>>> run = store.create_run("demo", {})
>>> journal = Journal(store, run, Space({"x": (0.0, 1.0)}), {"batch_size": 2, "seed": 0})
>>> first = journal.ask()                       # two Sobol designs, recorded as pending
>>> [a.id for a in first], store.counts(run)["pending"]
([1, 2], 2)
>>> journal.complete(first[0].id, 0.5); journal.fail(first[1].id, "crashed")
>>> again = Journal(store, run, Space({"x": (0.0, 1.0)}), {"batch_size": 2, "seed": 0})
>>> again.optimizer.history == journal.optimizer.history   # rebuilt from the rows
True
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from .bo.optimizer import BatchBayesianOptimizer
from .bo.stopping import StopStatus
from .space import Space
from .store import EvaluationRecord, Store
from .vocabulary import EvaluationState

__all__ = ["Asked", "Journal", "abandoned", "optimizer_rows"]


@dataclass(frozen=True)
class Asked:
    """A design of a batch with the store's id of its evaluation."""

    id: int
    iteration: int
    index: int
    design: dict[str, float]


def abandoned(e: EvaluationRecord) -> bool:
    """Whether an evaluation was abandoned (:meth:`Journal.abandon`: stored as failed, with
    ``result = {"abandoned": reason}``)."""
    return isinstance(e.result, dict) and "abandoned" in e.result


def optimizer_rows(
    store: Store, run_id: int, failure_cost: float | None = None, space: Space | None = None
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The optimizer's history rows and batch diagnostics of a stored run.

    The rows are the store's evaluations in the shared vocabulary; with a ``failure_cost`` a
    failed evaluation is told to the optimizer as complete with that cost.  A cost that is an
    estimate (a noise-aware inner loop's result, or several flights combined, with
    ``best_cost_se``) keeps its variance.  An abandoned evaluation is left out (it teaches
    nothing); where a prototype's as-built plant values are known (flight 0's ``as_built``)
    the row's design is the as-built one, each value clipped to ``space``'s bounds.
    """
    batches = [b.diagnostics for b in store.batches(run_id)]
    kinds = {b.get("iteration", i): b.get("kind", "penalized") for i, b in enumerate(batches)}
    built = {
        i: f[0]["as_built"]
        for i, f in store.run_flights(run_id).items()
        if f[0]["flight"] == 0 and f[0]["as_built"]
    }
    history = []
    for e in store.evaluations(run_id):
        if abandoned(e):
            continue
        row = e.summary()
        if e.id in built:
            design = dict(row["design"]) | dict(built[e.id])
            if space is not None:
                for p in space.parameters:
                    design[p.name] = min(max(float(design[p.name]), p.lower), p.upper)
            row["design"] = design
        se = e.result.get("best_cost_se") if isinstance(e.result, dict) else None
        if e.state == EvaluationState.FAILED and failure_cost is not None:
            row["state"], row["cost"], se = (
                EvaluationState.COMPLETE.value,
                float(failure_cost),
                None,
            )
        row["kind"] = kinds.get(e.iteration, "penalized")
        if se is not None and row["state"] == EvaluationState.COMPLETE.value:
            row["variance"] = float(se) ** 2
        history.append(row)
    return history, batches


class Journal:
    """One run's store rows and its outer optimizer, kept in step (see the module docstring).

    ``Journal(store, run_id, space, settings)`` opens a stored run, its optimizer rebuilt from
    the rows (``settings`` are keyword arguments of ``optimizer_class``, by default
    :class:`~codesign_bo.bo.optimizer.BatchBayesianOptimizer`; any outer optimizer with its
    interface works, such as :class:`~codesign_bo.bo.doe.GOptimalDesign`).  ``extra()``, when
    given, adds settings read anew at every rebuild (a campaign's simulated rows, which grow
    beside the run).
    """

    def __init__(
        self,
        store: Store,
        run_id: int,
        space: Space,
        settings: Mapping[str, Any],
        failure_cost: float | None = None,
        optimizer_class: type = BatchBayesianOptimizer,
        extra: Callable[[], Mapping[str, Any]] | None = None,
    ) -> None:
        self.store = store
        self.extra = extra
        self.optimizer_class = optimizer_class
        self.run_id = int(run_id)
        self.space = space
        self.settings = dict(settings)
        self.failure_cost = failure_cost
        self.optimizer: BatchBayesianOptimizer = self._rebuild()

    def _rebuild(self) -> BatchBayesianOptimizer:
        history, batches = optimizer_rows(self.store, self.run_id, self.failure_cost, self.space)
        settings = self.settings | (dict(self.extra()) if self.extra is not None else {})
        return self.optimizer_class.from_history(self.space, history, batches=batches, **settings)

    def reload(self) -> None:
        """Rebuild the optimizer from the store (after another process wrote to the run)."""
        self.optimizer = self._rebuild()

    @contextlib.contextmanager
    def atomic(self) -> Iterator[Journal]:
        """Everything inside is one store transaction, holding the write lock; the optimizer
        is rebuilt from the rows when it starts and when it rolls back, so it always matches
        what was committed."""
        try:
            with self.store.transaction():
                self.reload()
                yield self
        except BaseException:
            self.reload()
            raise

    # ------------------------------------------------------------------ views
    def evaluations(self, state: str | list[str] | None = None) -> list[EvaluationRecord]:
        """The run's evaluations in (iteration, index) order, optionally of some states."""
        return self.store.evaluations(self.run_id, state=state)

    def pending(self) -> list[EvaluationRecord]:
        """Evaluations asked and not finished (``pending``, or ``running`` elsewhere)."""
        return self.store.evaluations(self.run_id, state=["pending", "running"])

    def status(self) -> StopStatus:
        """The convergence rule (Eq. 24) and budgets applied to the finished iterations."""
        return self.optimizer.status()

    # ------------------------------------------------------------------ ask
    def ask(self, n: int | None = None, executor: Any = None) -> list[Asked]:
        """The next batch (``n`` designs, default the batch size), recorded as pending.

        Pending designs are penalization centers.  With ``executor`` the batch is chosen on
        it (:meth:`~codesign_bo.bo.optimizer.BatchBayesianOptimizer.ask_on`, identical).
        The batch, its diagnostics and its evaluations are one transaction.
        """
        opt = self.optimizer
        try:
            designs = opt.ask(n) if executor is None else opt.ask_on(executor, n)
            record = opt.batches[-1]
            ids = self.store.add_batch(
                self.run_id, record["iteration"], designs, diagnostics=record
            )
        except BaseException:
            self.reload()
            raise
        opt.assign_ids(ids)
        return [
            Asked(i, record["iteration"], k, dict(d))
            for k, (i, d) in enumerate(zip(ids, designs, strict=True))
        ]

    # ------------------------------------------------------------------ tell by id
    def _known_pending(self, evaluation_id: int) -> bool:
        return any(
            e["id"] == evaluation_id and not EvaluationState(e["state"]).final
            for e in self.optimizer.history
        )

    def start(self, evaluation_id: int) -> None:
        """An evaluation starts running (the inner loop of its design began)."""
        self.store.mark_running(evaluation_id)

    def complete(self, evaluation_id: int, cost: float, **fields: Any) -> None:
        """Record an evaluation's cost ``J`` (and ``control_best``, ``result``,
        ``wall_time_s``, ``windows``, ``finished_at``): the store, then the optimizer.  A
        ``result`` with ``best_cost_se`` (a noise-aware inner loop's) tells the cost with that
        standard error's square as its variance."""
        self.store.complete(evaluation_id, cost, **fields)
        if self._known_pending(evaluation_id):
            result = fields.get("result")
            se = result.get("best_cost_se") if isinstance(result, dict) else None
            variances = None if se is None else [float(se) ** 2]
            self.optimizer.tell_ids([evaluation_id], [float(cost)], variances)

    def fail(self, evaluation_id: int, reason: str, **fields: Any) -> None:
        """Record that an evaluation failed, with its reason: the store, then the optimizer
        (told the ``failure_cost`` when there is one, else as failed)."""
        self.store.fail(evaluation_id, reason, **fields)
        if self._known_pending(evaluation_id):
            if self.failure_cost is not None:
                self.optimizer.tell_ids([evaluation_id], [float(self.failure_cost)])
            else:
                self.optimizer.tell_failed_ids([evaluation_id], [reason])

    def retry(self, evaluation_id: int) -> int:
        """Put a failed evaluation back to pending (its failed attempt is archived)."""
        attempt = self.store.retry(evaluation_id)
        self.reload()
        return attempt

    def abandon(self, evaluation_id: int, reason: str) -> None:
        """An evaluation that could not be made for reasons outside its design (a broken
        print, a channel fault): stored as failed with ``result = {"abandoned": reason}``, and
        left out of the optimizer's books (not a failure, not a cost)."""
        self.store.fail(evaluation_id, f"abandoned: {reason}", result={"abandoned": reason})
        self.reload()

    def as_built(self, evaluation_id: int, values: Mapping[str, float]) -> None:
        """Record the as-built plant values of an evaluation's prototype; the optimizer learns
        at them from now on (:func:`optimizer_rows`)."""
        self.store.set_flight_facts(evaluation_id, 0, as_built=values)
        self.reload()

    def finish_flight(self, evaluation_id: int, flight: int, **fields: Any) -> None:
        """End a repeat flight (:meth:`~codesign_bo.store.Store.finish_flight`); with an
        ``estimate`` the evaluation's cost and variance become the flights' combined ones."""
        self.store.finish_flight(evaluation_id, flight, **fields)
        self.reload()
