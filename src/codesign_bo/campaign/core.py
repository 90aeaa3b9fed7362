"""A lab campaign: ask/tell co-design where people build and fly the designs (Algorithm 1).

Each command of ``codesign-bo campaign`` is one method here, and each is one (or, for
``tune``, one per window) SQLite transaction on the campaign's store; the outer optimizer is
rebuilt from the stored rows every time (:class:`~codesign_bo.journal.Journal`), so a
campaign can stop for weeks between commands, and the automated loop
(:class:`~codesign_bo.nested.codesign.NestedCoDesign`) and a campaign with the same seed and
settings suggest the same designs.

>>> from codesign_bo.plants.toy import FirstOrderToyPlant
>>> spec = CampaignSpec.from_toml('''
... batch_size = 2
... [plant.a]
... lower = 0.0
... upper = 1.0
... [plant.b]
... lower = 0.0
... upper = 1.0
... [control.u]
... lower = 0.0
... upper = 1.0
... [windows]
... settle_s = 5.0
... perform_s = 5.0
... experiment_s = 50.0
... ''')
>>> c = Campaign.init("toy", spec, db=":memory:")
>>> batch = c.suggest()                      # the first batch: two space-filling designs
>>> [a.id for a in batch] == [a.id for a in c.suggest()]   # asked again: the same designs
True
>>> plant = FirstOrderToyPlant()
>>> done = [c.tune(a.id, plant.start(a.design)) for a in batch]   # fly each design
>>> c.status()["designs"]["complete"], done[0]["done"]
(2, True)
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..economics import c_total
from ..errors import InvalidInputError, StateError
from ..filesystems import check_local
from ..journal import Asked, Journal, abandoned
from ..locking import OutputLock
from ..nested.codesign import OPTIMUM_FLOWN
from ..nested.inner import skipped
from ..nested.protocols import Session, WindowResult
from ..nested.simulation import RIG_CONVERGENCE_N, rig_convergence
from ..settings import upgrade_mapping
from ..store import EvaluationRecord, Store, TransitionError, Window
from .names import check_name, shown
from .optimum import optimum_books, optimum_windows, simulator_optimum
from .protocol import RecordingSession, ReplaySession, done_line
from .report import write_report
from .results import ResultRow, batch_csv, check_as_built, check_note, read_results
from .simulator import (
    books_of,
    check_campaign_simulator,
    flight_rows,
    has_simulated,
    simulated_design_count,
    simulated_export,
    simulated_flight,
    simulated_summary,
    simulator_trust,
)
from .spec import CampaignSpec, check_batch_size, read_space_file
from .status import CampaignStatus

__all__ = ["Campaign", "DEFAULT_DB", "combine_flights"]

#: The default campaign file (several campaigns may share it).
DEFAULT_DB = "campaigns.sqlite"

KIND = "codesign-bo campaign"


def combine_flights(
    costs: Sequence[float], ses: Sequence[float | None]
) -> tuple[float, float | None]:
    """A design's estimate from its flights: the mean of the flights' costs and its
    standard error, the larger of the spread between flights (sample standard deviation
    over sqrt(n)) and the flights' own standard errors propagated (sqrt(sum se^2) / n, a
    missing one counted as 0).  One flight: its cost and its own standard error (None for a
    plain tuner's).

    >>> combine_flights([16.0, 17.0], [None, None])
    (16.5, 0.5)
    >>> combine_flights([16.0], [0.2])
    (16.0, 0.2)
    """
    n = len(costs)
    mean = math.fsum(costs) / n
    if n == 1:
        return float(costs[0]), None if ses[0] is None else float(ses[0])
    spread = math.fsum((c - mean) ** 2 for c in costs) / (n - 1) / n
    own = math.fsum(float(s) ** 2 for s in ses if s is not None) / n**2
    return mean, math.sqrt(max(spread, own))


class Campaign:
    """One campaign in a store (see the module docstring); use :meth:`init` or :meth:`load`."""

    def __init__(
        self,
        store: Store,
        name: str,
        run_id: int,
        spec: CampaignSpec,
        own: bool,
        simulator: Any = None,
    ):
        self.store, self.name, self.run_id, self.spec = store, name, run_id, spec
        self._own = own
        if simulator is not None:
            check_campaign_simulator(simulator, spec)
        self._simulator = simulator
        self.journal = Journal(
            store,
            run_id,
            spec.plant_space,
            spec.optimizer_settings(),
            failure_cost=spec.failure_cost,
            extra=self._simulated_settings,
        )

    # ------------------------------------------------------------------ open / close
    @staticmethod
    def _open_store(
        db: str | os.PathLike[str] | Store, *, create: bool, write: bool = True
    ) -> tuple[Store, bool]:
        """The store (and whether this campaign closes it); a path is checked first: not a
        folder, a name the file system holds with SQLite's ``-journal`` beside it, unless
        ``create`` an existing file, and with ``write`` not on a network file system
        (:func:`~codesign_bo.filesystems.check_local`).  Nothing is created when a check fails."""
        if isinstance(db, Store):
            return db, False
        text = os.fspath(db)
        if text != ":memory:":
            shown = repr(text) if len(text) <= 80 else repr(text[:77] + "...")
            p = Path(text)
            if not text.strip():
                raise InvalidInputError("db", "must be a file name, got an empty string")
            try:
                if p.is_dir():
                    raise InvalidInputError("db", f"{shown} is a folder, not a campaign file")
                if not create and not p.is_file():
                    raise InvalidInputError(
                        "db", f"no campaign file {shown}; create one with campaign init"
                    )
                parent = p.parent
                max_name = os.pathconf(parent, "PC_NAME_MAX") if parent.is_dir() else 255
            except OSError as exc:  # a name too long for the file system...
                raise InvalidInputError("db", f"cannot use {shown}: {exc.strerror}") from None
            if len(os.fsencode(p.name)) + len("-journal") > max_name:
                raise InvalidInputError(
                    "db",
                    f"file name longer than {max_name - len('-journal')} bytes (SQLite keeps "
                    "a -journal file beside it)",
                )
            if write:
                check_local(text, "db")
        try:
            return Store(db), True
        except InvalidInputError as exc:
            if exc.field != "path":
                raise
            raise InvalidInputError("db", exc.problem) from None

    @classmethod
    def init(
        cls,
        name: str,
        spec: CampaignSpec | str | os.PathLike[str],
        *,
        db: str | os.PathLike[str] | Store = DEFAULT_DB,
        batch_size: int | None = None,
        simulator: Any = None,
    ) -> Campaign:
        """Create campaign ``name`` from a space (a :class:`CampaignSpec` or a TOML path).

        Initializing an existing campaign with the same settings opens it; other settings
        are refused, naming the keys that differ.  ``simulator``: a plant over the same
        parameters used as the campaign's simulator (instead of the space file's
        ``[simulator]`` table, which is built and checked here).
        """
        source: dict[str, Any] | None = None
        if not isinstance(spec, CampaignSpec):  # the file's text is kept, as written
            source = {"path": os.fspath(spec), "text": read_space_file(spec)}
            if batch_size is not None:
                source["batch_size_option"] = batch_size
            spec = CampaignSpec.from_toml(
                source["text"], where=str(Path(spec)), batch_size=batch_size
            )
        elif batch_size is not None:
            check_batch_size(batch_size)
            spec = CampaignSpec.from_mapping(spec.to_mapping() | {"batch_size": batch_size})
        check_name(name)
        if simulator is None and spec.simulator is not None:
            simulator = spec.simulator.build()  # a mismatched simulator: refused before storing
        if simulator is not None:
            check_campaign_simulator(simulator, spec)
        store, own = cls._open_store(db, create=True)
        try:
            # the campaign is built (its optimizer from the rows) inside the transaction that
            # stores it: anything refused on the way rolls back, and nothing is stored
            with store.transaction():
                run = store.find_run(name)
                if run is None:
                    config = {"kind": KIND, "version": __version__, "spec": spec.to_mapping()}
                    run_id = store.create_run(
                        name, config if source is None else config | {"space_file": source}
                    )
                else:
                    stored = cls._stored_spec(run.name, run.config)
                    diff = stored.differences(spec)
                    if diff:
                        raise InvalidInputError(
                            "space",
                            f"campaign {name!r} already exists with other settings "
                            f"({', '.join(diff[:6])}{' ...' if len(diff) > 6 else ''})",
                        )
                    run_id = run.id
                return cls(store, name, run_id, spec, own, simulator)
        except BaseException:
            if own:
                store.close()
            raise

    @classmethod
    def load(
        cls,
        name: str,
        *,
        db: str | os.PathLike[str] | Store = DEFAULT_DB,
        read_only: bool = False,
        simulator: Any = None,
    ) -> Campaign:
        """Open campaign ``name`` of a store (which must exist).

        Unless ``read_only`` (the commands that only read: status, export, report, backup),
        the name must be a valid campaign name (:mod:`.names`) and the file not on a network
        file system; a campaign stored under another name opens read-only.  ``simulator``: a
        plant used as the campaign's simulator (default: the space file's ``[simulator]``,
        built when first needed).
        """
        if not read_only:
            check_name(name)
        store, own = cls._open_store(db, create=False, write=not read_only)
        try:
            run = store.find_run(name)
            if run is None:
                known = [shown(r.name) for r in store.runs() if r.config.get("kind") == KIND]
                listed = ", ".join(known[:10]) + (" ..." if len(known) > 10 else "")
                raise InvalidInputError(
                    "name",
                    f"no campaign {shown(name)} in {store.path!r}; campaigns there: "
                    f"{listed or 'none'}",
                )
            return cls(store, name, run.id, cls._stored_spec(name, run.config), own, simulator)
        except BaseException:
            if own:
                store.close()
            raise

    @staticmethod
    def _stored_spec(name: str, config: Mapping[str, Any]) -> CampaignSpec:
        if config.get("kind") != KIND:
            raise InvalidInputError("name", f"{name!r} is a co-design run, not a campaign")
        spec = upgrade_mapping(config["spec"])  # stored by an earlier version: today's rules
        return CampaignSpec.from_mapping(spec, where=f"campaign {name!r}")

    def close(self) -> None:
        if self._own:
            self.store.close()

    def __enter__(self) -> Campaign:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ the simulator
    @property
    def simulator(self) -> Any:
        """The campaign's simulator plant: the one given, else the space file's
        ``[simulator]`` (built and checked when first asked for; refused, naming
        ``simulator.plant``, when its class cannot be imported or the table names no plant and
        none was given), else None."""
        if self._simulator is None and self.spec.simulator is not None:
            plant = self.spec.simulator.build()
            check_campaign_simulator(plant, self.spec)
            self._simulator = plant
        return self._simulator

    @property
    def warm_start(self) -> bool:
        """Whether rig flights start from a simulated flight of the design (with a simulator:
        the ``[simulator]`` table's ``warm_start``, default true)."""
        if self.spec.simulator is not None:
            return self.spec.simulator.warm_start
        return self._simulator is not None

    @property
    def warm_epsilon(self) -> float | None:
        """A warm-started flight's relative inner tolerance (the ``[simulator]`` table's
        ``warm_epsilon``; ``None``: the space's own)."""
        return None if self.spec.simulator is None else self.spec.simulator.warm_epsilon

    @property
    def source_model(self) -> str:
        """The multi-source model of the outer and the warm-started inner GP."""
        return "ar1" if self.spec.simulator is None else self.spec.simulator.model

    def _simulated_settings(self) -> dict[str, Any]:
        """The outer optimizer's simulator source (none without simulated data: a campaign
        without a simulator is exactly as it always was), and with ``trusted_optimum`` the
        simulator's optimum as the design the next batch starts at (``lead``), once searched."""
        if not has_simulated(self):
            return {}
        sim = self.spec.simulator
        keep = None
        trust = None
        if sim is not None and sim.decides_trust:
            trust = simulator_trust(self)  # a missing simulated flight: not trusted
        if sim is not None and sim.untrusted_designs is not None:
            if trust is not None and trust["trusted"] is not True:
                keep = sim.untrusted_designs
        rows = books_of(self).rows(keep)
        if not rows:
            return {}
        n = RIG_CONVERGENCE_N if sim is None else sim.convergence_n
        out = {
            "simulated": rows,
            "source_model": self.source_model,
            "convergence": rig_convergence(self.spec.convergence, n),  # Eq. 24's n on the rig
        }
        optimum = simulator_optimum(self, trust)
        if optimum is not None:  # the next batch starts exactly at it, until it is asked
            out["lead"] = dict(optimum["design"])
        return out

    def optimum_flown(self) -> bool:
        """Whether the simulator's optimum (``[simulator] trusted_optimum``) was built and flew
        as the simulator says: it is then the recommendation, and the campaign has stopped
        (:data:`~codesign_bo.nested.codesign.OPTIMUM_FLOWN`)."""
        optimum = simulator_optimum(self)
        return optimum is not None and optimum["recommended"]

    def require_simulator(self) -> Any:
        """The campaign's simulator plant; refused (``InvalidInputError`` naming
        ``simulator``) when the campaign has none."""
        plant = self.simulator
        if plant is None:
            raise InvalidInputError(
                "simulator",
                f"campaign {self.name!r} has no simulator: add a [simulator] table to its space "
                'file (plant = "bat") or pass simulator= in Python',
            )
        return plant

    def built_design(self, design_id: int) -> dict[str, float]:
        """A prototype's design with its as-built values where recorded (flight 0)."""
        e = self.design(design_id)
        row0 = next((f for f in self.store.flights(design_id) if f["flight"] == 0), None)
        built = dict(e.design)
        if row0 is not None and row0["as_built"]:
            built |= {k: float(v) for k, v in row0["as_built"].items()}
        return built

    def simulate(
        self,
        designs: int | None = None,
        *,
        workers: int | None = None,
        executor: Any = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> dict[str, Any]:
        """Simulated evaluations into the campaign file (``campaign simulate``): up to
        ``designs`` simulated space-filling designs in all (default: the ``[simulator]``
        table's ``designs``, 48; 12 without a table) and a simulated flight of each pending prototype (for the
        warm start), on ``executor`` or a pool of ``workers`` processes (default: in this
        process).  Each result is committed as it arrives; run again after an interruption
        to finish.  See :func:`~codesign_bo.campaign.simulator.run_simulations`.
        """
        from ..execution import make_executor
        from .simulator import MAX_SIMULATED_DESIGNS, run_simulations

        plant = self.require_simulator()
        if designs is None:
            # without a [simulator] table (a simulator given in Python) as before: 12, every
            # one kept, warm flights at the space's own tolerance; a table has the defaults
            designs = 12 if self.spec.simulator is None else self.spec.simulator.designs
        if isinstance(designs, bool) or not isinstance(designs, int) or designs < 0:
            raise InvalidInputError("designs", f"must be an integer >= 0, got {designs!r}")
        if designs > MAX_SIMULATED_DESIGNS:
            raise InvalidInputError(
                "designs", f"{designs} is more than the limit of {MAX_SIMULATED_DESIGNS}"
            )
        if executor is not None:
            return run_simulations(self, plant, designs, executor, progress)
        kind = "serial" if workers in (None, 1) else "process"
        with make_executor(kind, workers if kind == "process" else None) as ex:
            return run_simulations(self, plant, designs, ex, progress)

    def import_simulated(
        self, path: str | os.PathLike[str], runs: Sequence[str] | None = None
    ) -> dict[str, Any]:
        """Import the simulated results of a ``reproduce`` or ``benchmark`` store
        (``campaign simulate --from``; :func:`~codesign_bo.campaign.simulator.import_simulated`)."""
        from .simulator import import_simulated

        return import_simulated(self, path, runs)

    def _warm_rows(self, e: EvaluationRecord) -> list[dict[str, Any]] | None:
        """The simulated flight this prototype's rig flight starts from (run now, and
        stored, if the campaign has a simulator and none is stored); None: no warm start."""
        if not self.warm_start:
            return None
        built = self.built_design(e.id)
        found = simulated_flight(self, e.id, built)
        if found is None:
            from .simulator import _fly_simulated

            found = _fly_simulated(self, e, built)
        rows = flight_rows(self, found) if found is not None else []
        return rows or None

    # ------------------------------------------------------------------ designs
    def design(self, evaluation_id: int) -> EvaluationRecord:
        """The campaign's design with this id (an unknown id or another campaign's: an error)."""
        if isinstance(evaluation_id, bool) or not isinstance(evaluation_id, int):
            raise InvalidInputError("design", f"must be a design id, got {evaluation_id!r}")
        try:
            e = self.store.get_evaluation(evaluation_id)
        except InvalidInputError:
            e = None
        if e is None or e.run_id != self.run_id:
            raise InvalidInputError(
                "design", f"campaign {self.name!r} has no design {evaluation_id}"
            )
        return e

    def suggest(self, more: int | None = None) -> list[Asked]:
        """The designs to build and fly next: the pending ones, or a new batch if none is.

        Asking again while designs are pending returns them, never a new batch.  ``more=K``
        asks for ``K`` extra designs beside the pending ones (penalized by them), recorded as
        a batch of their own.  Once the campaign has stopped (Eq. 24, its budget, or the
        simulator's optimum flown as the simulator says: ``[simulator] trusted_optimum``) and
        nothing is pending, the list is empty.  One transaction holding the write lock, so
        two suggests at once cannot make two batches.
        """
        if more is not None:
            check_batch_size(more, "more")
        self.trust()  # outside the write lock: it may simulate for a while
        with self.journal.atomic() as j:
            pending = j.pending()
            slots = self.replacement_slots()
            if more is not None and slots:
                if more > len(slots):
                    raise InvalidInputError(
                        "more",
                        f"{len(slots)} abandoned design(s) wait for a replacement in their "
                        f"batch; ask for at most {len(slots)} now (--more {len(slots)}), then "
                        "for more",
                    )
                self._replace(j, slots[:more])
            elif more is not None:
                j.ask(n=more)
            elif not pending and not j.status().stop and not self.optimum_flown():
                j.ask()
            return [Asked(e.id, e.iteration, e.index, dict(e.design)) for e in j.pending()]

    def trust(self, progress: Callable[[int, int], None] | None = None) -> dict[str, Any] | None:
        """The ``[simulator]`` table's ``trusted_designs``, ``untrusted_designs`` or
        ``trusted_optimum`` decision, taken from the first prototypes once they are all
        finished (``suggest`` calls it first): each one's rig cost against its simulated flight
        (flown now where missing; :func:`~codesign_bo.campaign.simulator.simulator_trust`).
        With ``trusted_designs``, when they agree and no later batch was asked, the simulated
        designs are first brought up to ``trusted_designs`` (the Sobol sequence's next points,
        each committed as it finishes; ``progress(done, total)``); ``simulated_now`` says how
        many.  With ``trusted_optimum``, when they agree, the simulator's optimum of design and
        setting is then searched (``trusted_optimum`` simulated windows, each committed as it
        finishes, ``progress(done, total)``; a kill loses none and the next call finishes the
        search): ``optimum`` is :func:`~codesign_bo.campaign.optimum.simulator_optimum` (None
        where they do not agree), and ``searched_now`` how many windows flew now.  None without
        any of the keys or before the first batch is finished."""
        trust = simulator_trust(self, fly=True)
        if trust is None:
            return None
        trust["simulated_now"] = 0
        sim = self.spec.simulator
        if sim.trusted_designs is not None and trust["trusted"] and not trust["later_batches"]:
            if simulated_design_count(self) < sim.trusted_designs:
                r = self.simulate(sim.trusted_designs, progress=progress)
                trust["simulated_now"] = r["designs"]
        if sim.trusted_optimum is not None:
            before = optimum_windows(self)
            trust["optimum"] = simulator_optimum(self, trust, search=True, progress=progress)
            trust["searched_now"] = optimum_windows(self) - before
        return trust

    def replacement_slots(self) -> list[int]:
        """The batch (iteration) of each abandoned design not replaced yet, oldest first: a
        batch's replacements are its designs beyond the size it was asked with."""
        slots: list[int] = []
        evals = self.journal.evaluations()
        for b in self.store.batches(self.run_id):
            mine = [e for e in evals if e.iteration == b.iteration]
            size = len(b.diagnostics.get("designs") or mine)
            extra = sum(e.index >= size for e in mine)
            gone = sum(abandoned(e) for e in mine)
            slots += [b.iteration] * max(gone - extra, 0)
        return slots

    def _replace(self, j: Journal, slots: Sequence[int]) -> None:
        """Ask ``len(slots)`` designs (penalized by the pending ones, as ``--more``) and add
        each to the batch of the abandoned design it replaces."""
        designs = j.optimizer.ask(len(slots))
        record = j.optimizer.batches[-1]
        for it in sorted(set(slots)):
            mine = [d for d, s in zip(designs, slots, strict=True) if s == it]
            self.store.add_to_batch(self.run_id, it, mine, replacement=record)
        j.reload()

    def batch_csv(self, designs: Sequence[Asked]) -> str:
        """The batch as CSV: header ``id`` then one column per plant parameter."""
        return batch_csv([(a.id, a.design) for a in designs], self.spec.plant_space)

    # ------------------------------------------------------------------ the inner loop
    def tune(
        self,
        design_id: int,
        session: Session,
        *,
        restart: Callable[[], Session] | None = None,
        as_built: Mapping[str, float] | None = None,
        note: str | None = None,
    ) -> dict[str, Any]:
        """Fly the inner loop of one design in ``session`` (online BO of the control setting).

        Every window is committed to the store as it is answered; a tuner stopped mid-flight
        and started again for the same design replays the committed windows (the same
        settings, checked) and continues where it stopped.  The design's result is then
        recorded (complete, or failed if no window flew) and the protocol's ``done`` message
        returned.  ``restart`` starts a fresh session after a crash (``inner.max_restarts``);
        without it the same session object is used again (a lab relaunching the model).
        A finished design returns its stored result at once.  Only one tuner may fly a design
        at a time (a lock file beside the campaign file; a second one raises
        :class:`~codesign_bo.locking.LockedError` naming the first).

        ``as_built`` (plant parameter names to measured values, any subset) records the
        prototype's as-built values, and ``note`` the flight's note, in one transaction before
        the first window (each is written once: the same again is harmless, another is
        refused).  A window the session skips (a veto) is recorded and not counted as flown.
        """
        e = self.design(design_id)
        built = None if as_built is None else check_as_built(self.spec.plant_space, as_built)
        note = check_note(note)
        if e.state.final:
            return self._done(e)
        with self._design_lock(design_id):
            with self.journal.atomic() as j:
                self._facts(j, design_id, 0, built, note)
            return self._tune(e, session, restart)

    @contextlib.contextmanager
    def _design_lock(self, design_id: int) -> Iterator[None]:
        """One flight (or abandon) of a design at a time: a second is refused at once."""
        lock = None
        if self.store.path != ":memory:":
            check_name(self.name)  # it becomes part of the lock file's name
            lock = OutputLock.store_run(self.store.path, f"{self.name}.design-{design_id}")
            lock.acquire()
        try:
            yield
        finally:
            if lock is not None:
                lock.release()

    def _facts(
        self,
        j: Journal,
        design_id: int,
        flight: int,
        built: Mapping[str, float] | None,
        note: str | None,
    ) -> None:
        """Record a flight's as-built values and note (each written once; another value is
        refused naming ``as_built`` or ``note``)."""
        try:
            if built:
                j.as_built(design_id, built)
        except TransitionError as exc:
            raise InvalidInputError(
                "as_built", f"design {design_id} {exc.problem.split(' ', 2)[2]}"
            ) from None
        try:
            if note:
                self.store.set_flight_facts(design_id, flight, note=note)
        except TransitionError as exc:
            raise InvalidInputError(
                "note", f"design {design_id} {exc.problem.split(' ', 2)[2]}"
            ) from None

    def _fly(
        self,
        e: EvaluationRecord,
        session: Session,
        restart: Callable[[], Session] | None,
        first_window: int = 0,
        seed_flight: int = 0,
    ) -> tuple[Any, dict[str, Any]]:
        """One flight's inner loop, its windows committed from ``first_window`` on (the
        committed ones replayed); returns the tuner's result and its summary."""
        design_id = e.id
        committed = [w for w in self.store.windows(design_id) if w.k >= first_window]

        def commit(k: int, control: Mapping[str, float], res: WindowResult) -> None:
            ok = bool(res.success) and math.isfinite(float(res.cost))
            info = {"skipped": res.info["skipped"]} if skipped(res) else {}
            cost = float(res.cost) if ok else None
            w = Window(first_window + k, dict(control), cost, ok, res.message, info)
            self.store.record_windows(design_id, [w])

        recorder = RecordingSession(session, commit, first_k=len(committed))
        flight = ReplaySession(committed, recorder, self.spec.control_space)

        def again() -> Session:
            if restart is not None:
                recorder.session.close()
                recorder.session = restart()
            return flight

        tuner = self.spec.inner_tuner(e.iteration, e.index)
        warm = self._warm_rows(e)
        if warm:
            tuner = tuner.warm_started(warm, self.source_model, self.warm_epsilon)
        if seed_flight:  # a repeat flight explores with its own seed
            tuner.seed = int(
                np.random.SeedSequence([tuner.seed, 2, seed_flight]).generate_state(1)[0] % 2**31
            )
        try:
            result = tuner.run(flight, restart=again)
        finally:
            recorder.session.close()
        summary = {k: v for k, v in result.to_dict().items() if k not in ("windows", "series")}
        summary["replayed_windows"] = flight.replayed
        if warm:  # how many windows the warm-started flight took
            summary["warm_start"] = True
            summary["windows_flown"] = len(result.windows)
        return result, summary

    def _tune(
        self, e: EvaluationRecord, session: Session, restart: Callable[[], Session] | None
    ) -> dict[str, Any]:
        design_id = e.id
        self.store.mark_running(design_id)
        result, summary = self._fly(e, session, restart)
        if not result.success and result.stop_reason.startswith("the session skipped"):
            raise StateError(
                f"design {design_id}: {result.stop_reason} and no window flew; nothing was "
                "recorded as its result: abandon it (campaign abandon) or let the flight "
                "software fly these settings"
            )
        with self.journal.atomic() as j:
            if self.design(design_id).state.final:  # recorded meanwhile by another process
                return self._done(self.design(design_id))
            if result.success:
                j.complete(
                    design_id,
                    float(result.best_cost),  # type: ignore[arg-type]
                    control_best=result.best_control,
                    result=summary,
                    wall_time_s=result.wall_time_s,
                )
            else:
                j.fail(design_id, result.message or "no window flew", result=summary)
        return self._done(self.design(design_id))

    @staticmethod
    def _done(e: EvaluationRecord) -> dict[str, Any]:
        converged = bool((e.result or {}).get("converged", False))
        if e.state.value == "complete":
            return json.loads(done_line(e.control_best, e.cost, converged))
        return json.loads(done_line(None, None, False))

    def refly(
        self,
        design_id: int,
        session: Session,
        *,
        restart: Callable[[], Session] | None = None,
        as_built: Mapping[str, float] | None = None,
        note: str | None = None,
    ) -> dict[str, Any]:
        """Fly a complete design again (``campaign refly``): a new flight of the inner loop
        (its own seed), its windows committed as they are answered, after the design's
        earlier windows.  When it ends, the design's cost becomes the mean of its flights'
        costs and its variance that mean's squared standard error (:func:`combine_flights`),
        told to the outer GP as a cost with variance; the best setting is the last flight's.
        A repeat flight interrupted mid-way is continued by the next ``refly`` of the design
        (its windows replayed).  Returns the ``done`` message with ``flight`` (its number,
        1 for the first repeat), ``design_cost`` and ``design_cost_se``.
        """
        e = self.design(design_id)
        built = None if as_built is None else check_as_built(self.spec.plant_space, as_built)
        note = check_note(note)
        if e.state.value != "complete":
            what = (
                "was abandoned; suggest --more replaces it"
                if abandoned(e)
                else "failed; campaign retry puts it back as pending"
                if e.state.value == "failed"
                else f"is {e.state.value}: fly it first (campaign tune)"
            )
            raise InvalidInputError("design", f"design {design_id} {what}")
        with self._design_lock(design_id):
            with self.journal.atomic() as j:
                n, first_window, _resumed = self.store.start_flight(design_id)
                self._facts(j, design_id, n, built, note)
            result, summary = self._fly(e, session, restart, first_window, seed_flight=n)
            with self.journal.atomic() as j:
                if result.success:
                    cost = float(result.best_cost)  # type: ignore[arg-type]
                    flights = [*self.store.flights(design_id)]
                    done = [f for f in flights if f["state"] == "complete"]
                    costs = [float(f["cost"]) for f in done] + [cost]
                    ses = [(f["result"] or {}).get("best_cost_se") for f in done]
                    mean, se = combine_flights(costs, [*ses, summary.get("best_cost_se")])
                    base = dict(done[0]["result"] or {}) if done else {}
                    base.pop("best_cost_se", None)
                    estimate = base | {"flights": len(costs), "flight_costs": costs}
                    if se is not None:
                        estimate["best_cost_se"] = se
                    j.finish_flight(
                        design_id,
                        n,
                        cost=cost,
                        control_best=result.best_control,
                        result=summary,
                        estimate=(mean, result.best_control, estimate),
                    )
                else:
                    j.finish_flight(
                        design_id,
                        n,
                        cost=None,
                        result=summary,
                        failure_reason=result.message or result.stop_reason or "no window flew",
                    )
        e = self.design(design_id)
        out = json.loads(
            done_line(
                result.best_control,
                result.best_cost if result.success else None,
                bool(result.converged),
            )
        )
        se = (e.result or {}).get("best_cost_se")
        return out | {"flight": n, "design_cost": e.cost, "design_cost_se": se}

    def abandon(self, design_id: int, reason: str) -> None:
        """A prototype that could not be built or flown for reasons outside its design (a
        broken print, a channel fault): recorded as ``abandoned`` (stored as failed with its
        reason), it teaches the optimizer nothing, neither a failure nor a cost;
        ``suggest(more=K)`` then asks replacements into its batch.  Only a design not yet
        finished is abandoned, and not while a tuner flies it."""
        e = self.design(design_id)
        if not isinstance(reason, str) or not reason.strip():
            raise InvalidInputError("reason", "give the reason the design was abandoned")
        reason = check_note(reason, "reason")
        if e.state.final:
            what = "abandoned" if abandoned(e) else e.state.value
            raise InvalidInputError(
                "design",
                f"design {design_id} is already {what}; only a design not yet flown to the "
                "end is abandoned",
            )
        with self._design_lock(design_id), self.journal.atomic() as j:
            if self.design(design_id).state.final:  # finished meanwhile
                raise InvalidInputError("design", f"design {design_id} finished meanwhile")
            j.abandon(design_id, reason)

    # ------------------------------------------------------------------ results by hand
    def record(self, rows: Sequence[ResultRow], *, where: str = "results") -> list[int]:
        """Record results measured outside the tuner, all rows or none (one transaction).

        A row's design must be this campaign's and not finished; an ``ok`` row completes it
        with its cost (and the control columns as its best setting), a ``failed`` row fails
        it with its reason.  Returns the ids recorded.
        """
        with self.journal.atomic() as j:
            for r in rows:
                try:
                    e = self.design(r.id)
                except InvalidInputError as exc:
                    raise InvalidInputError(f"{where}: row {r.line}: id", exc.problem) from None
                if e.state.final:
                    what = f"cost {e.cost!r}" if e.cost is not None else e.failure_reason
                    raise InvalidInputError(
                        f"{where}: row {r.line}: id",
                        f"design {r.id} is not pending: already {e.state.value} ({what})",
                    )
                if r.as_built or r.note:
                    try:
                        self._facts(j, r.id, 0, r.as_built, r.note)
                    except InvalidInputError as exc:
                        col = "note" if exc.field == "note" else "as_built"
                        raise InvalidInputError(
                            f"{where}: row {r.line}: {col}", exc.problem
                        ) from None
                if r.status == "ok":
                    j.complete(r.id, float(r.cost), control_best=r.control)  # type: ignore[arg-type]
                else:
                    j.fail(r.id, r.reason)
        return [r.id for r in rows]

    def record_csv(self, path: str | os.PathLike[str]) -> list[int]:
        """:meth:`record` from a results file (see :mod:`.results`)."""
        rows = read_results(path, self.spec.control_space, self.spec.plant_space)
        return self.record(rows, where=str(path))

    def retry(self, design_id: int) -> int:
        """Put a failed design back as pending (its failed attempt is archived)."""
        e = self.design(design_id)
        if abandoned(e):
            raise InvalidInputError(
                "design", f"design {design_id} was abandoned; suggest --more replaces it"
            )
        if e.state.value != "failed":
            raise InvalidInputError(
                "design", f"design {design_id} is {e.state.value}; only a failed design is retried"
            )
        with self.journal.atomic() as j:
            return j.retry(design_id)

    # ------------------------------------------------------------------ views
    def status(self) -> CampaignStatus:
        """Batches, pending designs, the best design and setting, Eq. 24, the spend so far
        (a dict, with ``to_pandas()`` and ``plot()`` over every design).

        The spend is Eq. 50 summed over the batches with at least one flown design (each
        priced as one iteration of its size, Table 4 prices or the space file's).
        """
        self.journal.reload()
        opt = self.journal.optimizer
        evals = self.journal.evaluations()
        batches = self.store.batches(self.run_id)
        counts = {s: sum(e.state.value == s for e in evals) for s in ("pending", "running")}
        counts |= {s: sum(e.state.value == s for e in evals) for s in ("complete", "failed")}
        gone = sum(abandoned(e) for e in evals)
        counts["failed"] -= gone
        if gone:  # a campaign without abandoned designs shows the counts it always did
            counts["abandoned"] = gone
        best = self.store.best(self.run_id)
        flights = self.flight_counts()
        posterior = None
        if self.spec.noise_aware and best is not None:
            # noise-aware: the best by the GP's posterior mean among the designs flown (at
            # their as-built values), with that mean and its standard error (Eq. 10, 11)
            posterior = opt.posterior_best()
            best = self.design(posterior.id)
        stop = opt.status()
        spend = 0.0
        for b in batches:
            mine = [e for e in evals if e.iteration == b.iteration]
            if any(e.state.final for e in mine):
                spend += c_total(len(mine), 1, self.spec.cost_parameters).total
        data = {
            "campaign": self.name,
            "batch_size": self.spec.batch_size,
            "batches": len(batches),
            "designs": counts,
            "pending": [
                {"id": e.id, "design": e.design, "state": e.state.value}
                for e in evals
                if not e.state.final
            ],
            "best": None
            if best is None
            else {
                "id": best.id,
                "design": best.design,
                "control": best.control_best,
                "cost": best.cost if posterior is None else posterior.cost,
            }
            | self._estimate_keys(best, flights)
            | ({} if posterior is None else {"cost_se": posterior.se, "measured_cost": best.cost}),
            "flights": {str(i): n for i, n in flights.items()},
            "best_per_iteration": opt.best_per_iteration(),
            "converged": stop.converged,
            "stopped": stop.stop,
            "stop_reason": stop.reason,
            "spend_usd": spend,
        }
        simulated = simulated_summary(self)
        if simulated is not None:  # never prototypes, never priced
            data["simulated"] = simulated
        trust = simulator_trust(self)
        if trust is not None:  # the [simulator] table's trust keys
            data["simulator_trust"] = trust
        optimum = simulator_optimum(self, trust)
        if optimum is not None:  # [simulator] trusted_optimum, searched
            data["simulator_optimum"] = optimum
            if optimum["recommended"]:  # built and flown as the simulator says: the best
                lead = self.design(optimum["prototype"])
                data["best"] = {
                    "id": lead.id,
                    "design": lead.design,
                    "control": dict(optimum["control"]),  # the simulator's setting
                    "cost": lead.cost,
                } | self._estimate_keys(lead, flights)
                data |= {"converged": True, "stopped": True, "stop_reason": OPTIMUM_FLOWN}
        return CampaignStatus(data, rows=[e.summary() for e in evals])

    def _estimate_keys(self, e: EvaluationRecord, flights: Mapping[int, int]) -> dict[str, Any]:
        """``as_built`` (the prototype's measured values), ``cost_se`` (an estimate's
        standard error) and ``flights`` (more than one), for a best design that has them (a
        plain campaign's status stays as it was)."""
        out: dict[str, Any] = {}
        row0 = next((f for f in self.store.flights(e.id) if f["flight"] == 0), None)
        if row0 is not None and row0["as_built"]:
            out["as_built"] = row0["as_built"]
        se = (e.result or {}).get("best_cost_se") if isinstance(e.result, dict) else None
        if se is not None:
            out["cost_se"] = se
        if flights.get(e.id, 1) > 1:
            out["flights"] = flights[e.id]
        return out

    def flight_counts(self) -> dict[int, int]:
        """How many flights each finished design has had (its first and any repeats that
        ended), by id; an abandoned design has none."""
        rows = self.store.run_flights(self.run_id)
        out = {}
        for e in self.journal.evaluations():
            if e.state.final and not abandoned(e):
                repeats = [f for f in rows.get(e.id, []) if f["flight"] > 0]
                out[e.id] = 1 + sum(f["state"] in ("complete", "failed") for f in repeats)
        return out

    def export(self) -> dict[str, Any]:
        """Every batch, design, result, window and archived attempt, as plain data; with
        each design its ``as_built`` values (or None), ``abandoned`` (its reason, or None)
        and ``flights`` (number, state, cost, note ...), each window its ``flight``."""
        designs = []
        lab = self.store.run_flights(self.run_id)
        for e in self.journal.evaluations():
            flights = lab.get(e.id, [])
            first = {0: 0} | {f["flight"]: f["first_window"] for f in flights if f["flight"]}

            def flight_of(k: int, first: dict[int, int] = first) -> int:
                return max(n for n, k0 in first.items() if k >= k0)

            row0 = next((f for f in flights if f["flight"] == 0), None)
            designs.append(
                e.summary("created_at", "started_at", "finished_at")
                | {
                    "cost_se": (e.result or {}).get("best_cost_se")
                    if e.state.value == "complete"
                    else None,
                    "as_built": None if row0 is None else row0["as_built"],
                    "abandoned": e.result["abandoned"] if abandoned(e) else None,
                    "note": "" if row0 is None else row0["note"],
                    "flights": [{k: v for k, v in f.items() if k != "as_built"} for f in flights],
                    "windows": [
                        {
                            "k": w.k,
                            "flight": flight_of(w.k),
                            "control": w.control,
                            "cost": w.cost,
                            "success": w.success,
                            "skipped": w.info.get("skipped"),
                            "message": w.message,
                        }
                        for w in self.store.windows(e.id)
                    ],
                    "attempts": self.store.attempts(e.id),
                }
            )
        out = {
            "campaign": self.name,
            "space": self.spec.to_mapping(),
            "batches": [
                {
                    "iteration": b.iteration,
                    "kind": b.diagnostics.get("kind"),
                    "created_at": b.created_at,
                    "designs": len([d for d in designs if d["iteration"] == b.iteration]),
                }
                for b in self.store.batches(self.run_id)
            ],
            "designs": designs,
        }
        if has_simulated(self):  # the simulator's evaluations, apart from the prototypes
            out["simulated"] = simulated_export(self)
        optimum = simulator_optimum(self)
        if optimum is not None:  # [simulator] trusted_optimum: what status recommends
            out["simulator_optimum"] = optimum
        return out

    def backup(self, to: str | os.PathLike[str]) -> int:
        """A consistent copy of this campaign alone in file ``to``, taken while other
        processes may write (``campaign backup``; :meth:`~codesign_bo.store.Store.backup`).
        Returns the copy's size in bytes.  Its simulated runs are copied with it."""
        books = books_of(self)
        names = (books.phase_name, books.flights_name, optimum_books(self).run_name)
        sims = [self.store.find_run(n) for n in names]
        runs = [self.run_id, *(r.id for r in sims if r is not None)]
        return self.store.backup(to, run=runs if len(runs) > 1 else self.run_id)

    def report(self, out: str | os.PathLike[str], design_id: int | None = None) -> Path:
        """Fig. 6, Fig. 7 (of ``design_id``, default the best design) and ``report.html`` in
        directory ``out`` (see :func:`codesign_bo.campaign.report.write_report`)."""
        return write_report(self, out, design_id)

    def space_file(self) -> dict[str, Any] | None:
        """The space file the campaign was created from: ``path``, ``text`` as its author
        wrote it, and ``batch_size_option`` when ``--batch-size`` overrode the file's; None
        for a campaign made from a :class:`CampaignSpec` object or before files were kept."""
        run = self.store.get_run(self.run_id)
        source = run.config.get("space_file")
        return dict(source) if isinstance(source, Mapping) else None

    def history_rows(self) -> list[dict[str, Any]]:
        """The evaluation rows in the form of ``CoDesignResult.history`` (for the figures)."""
        return [e.summary() for e in self.journal.evaluations()]
