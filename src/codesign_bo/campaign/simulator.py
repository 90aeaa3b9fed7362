"""A campaign's simulator: the ``[simulator]`` table, simulated evaluations, imports.

A lab's calibrated simulator is a cheap second source of ``J`` (strategy ``sim-informed``,
:mod:`codesign_bo.nested.simulation`).  In a campaign it is named by the space file's
``[simulator]`` table (or given in Python: ``Campaign.init(..., simulator=plant)``):

.. code-block:: toml

    [simulator]
    plant = "bat"               # a plant known to the project: bat, spring-mass or toy;
                                # or your own class, "module:Class" (importable); or no
                                # plant key: the simulator is given in Python (simulator=)
    designs = 48                # simulated designs of `campaign simulate` (default 48)
    model = "ar1"               # the multi-source model: ar1 (default) or prior-mean
    warm_start = true           # each rig flight starts from a simulated flight (default)
    convergence_n = 1           # Eq. 24's n on the rig with simulated data (default 1; 2: the paper's)
    warm_epsilon = 0.01         # a warm-started flight's relative inner tolerance (default 0.01;
                                # false: the space's own inner tolerance)
    untrusted_designs = 12      # once the first prototypes disagree with their simulated
                                # flights, keep only the first 12 designs (default: 12 where
                                # designs is above 12; false: keep them all)
    # trusted_designs = 96      # or the reverse: once they agree, simulate up to 96 designs
                                # before the next batch (then untrusted_designs defaults to false)
    trust_tolerance = 0.08      # "agree": each within 8 % of its simulated flight (default)
    trusted_optimum = 64        # once they agree, search the simulator's own optimum of design
                                # and setting in 64 simulated windows; the next batch starts at
                                # it, and once its prototype flies as the simulator says it is
                                # the recommendation (default 64; false: never)
    [simulator.settings]        # the plant's own settings (keyword arguments)
    theta_sp_start = 10.0

``campaign simulate NAME`` tunes ``designs`` space-filling plant designs in the simulator (the
inner loop flown there, deterministic) and simulates a flight of every pending prototype (its
as-built values where recorded), each committed as it finishes; ``--from STORE`` imports the
simulated results of a ``reproduce`` store (every finished evaluation) or a ``benchmark``
store (each task's best design and cost).  Simulated evaluations live in the store runs
``<campaign>/simulator`` (designs and imports) and ``<campaign>/simulator-flights`` (one per
prototype flown warm), apart from the campaign's own run: they are marked as simulated in
status, export and report, never priced (Eq. 46 to 50) and never counted as prototypes.
``suggest`` then models the rig from both sources (the multi-source GP of
:mod:`codesign_bo.bo.multisource`, on whose rig posterior the batch is penalized), and
``tune`` starts each flight at the simulator's best setting for that design, the simulated
``J(theta)`` as the inner GP's prior (:meth:`~codesign_bo.nested.inner.OnlineTuner.warm_started`).
With ``untrusted_designs`` (by default 12 of 48) or ``trusted_designs`` (at most one), the
first prototypes decide
how much the simulator surface holds (:func:`simulator_trust`, as
``SimulatorSettings.trusted_designs`` decides in a co-design run): once they have all been
flown and before the next batch, ``suggest`` compares each one's rig cost with its simulated
flight (flown now if missing); if all are within ``trust_tolerance``, it first simulates up to
``trusted_designs`` designs (each committed as it finishes; ``status`` shows the verdict), and
with ``untrusted_designs`` a disagreement keeps only that many of the first simulated designs
for every later batch.  With ``trusted_optimum`` (by default 64), where they agree, ``suggest``
then searches the simulator's own optimum of design and setting in that many simulated windows
(:mod:`codesign_bo.campaign.optimum`), starts the next batch exactly at its design, and once
that prototype flies within ``trust_tolerance`` of its simulated flight recommends it at the
simulator's setting and stops.  Once simulated data exist, Eq. 24 (``status``'s stop) asks ``convergence_n`` batches of
prototypes without a move of the best by the tolerance (default 1, as the strategy
``sim-informed``: its first batch already starts at the simulator's optimum; see
``docs/sim-informed.md`` for what was measured).  Without a simulator and without simulated
data a campaign is exactly as before.

>>> spec = SimulatorSpec.from_value({"plant": "toy", "settings": {"tau": 1.0}}, "simulator", None)
>>> spec.designs, spec.untrusted_designs, spec.model, spec.build().tau
(48, 12, 'ar1', 1.0)
>>> SimulatorSpec.from_value({"plant": "cfd"}, "simulator", None)
Traceback (most recent call last):
...
codesign_bo.errors.InvalidInputError: simulator.plant: must be one of bat, spring-mass, toy, or "module:Class" (your own plant class), got 'cfd'

Your own plant class is named by its import path (its module importable: installed, or on
``PYTHONPATH``), its ``[simulator.settings]`` its keyword arguments; it is imported when the
simulator is first needed (``init``, ``simulate``, ``suggest``, ``tune``), so a PC without
it can still read the campaign (``status``, ``export``, ``report``):

>>> spec = SimulatorSpec.from_value({"plant": "codesign_bo.plants.toy:FirstOrderToyPlant",
...                                  "settings": {"tau": 2.0}}, "simulator", None)
>>> spec.build().tau
2.0

Without a ``plant`` key the table only configures a simulator given in Python
(``Campaign.init(..., simulator=plant)`` and ``Campaign.load(..., simulator=plant)``):

>>> SimulatorSpec.from_value({"trusted_designs": 96}, "simulator", None).build()
Traceback (most recent call last):
...
codesign_bo.errors.InvalidInputError: simulator.plant: the [simulator] table names no plant, so the simulator is given in Python: pass simulator=plant to Campaign.init or Campaign.load (or name one in the table: bat, spring-mass, toy, or "module:Class")
"""

from __future__ import annotations

import importlib
import inspect
import math
import os
import sqlite3
import sys
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import InvalidInputError
from ..nested.sim_optimum import OPTIMUM_EVALUATIONS, SimulatorOptimum
from ..nested.simulation import (
    RIG_CONVERGENCE_N,
    SIMULATED_DESIGNS,
    TRUST_TOLERANCE,
    UNTRUSTED_DESIGNS,
    WARM_EPSILON,
    SimulatorBooks,
    check_simulator,
    check_warm_epsilon,
    simulated_designs,
    window_rows,
)
from ..settings import printable

if TYPE_CHECKING:  # pragma: no cover
    from .core import Campaign

__all__ = [
    "SIMULATOR_KEYS",
    "SIMULATOR_PLANTS",
    "SimulatorSpec",
    "import_simulated",
    "run_simulations",
    "simulated_flight",
]

#: The plants a space file's ``[simulator]`` table may name: module and class.
SIMULATOR_PLANTS: dict[str, tuple[str, str]] = {
    "bat": ("codesign_bo.plants.bat", "BATPlant"),
    "spring-mass": ("codesign_bo.plants.spring_mass", "SpringMassPlant"),
    "toy": ("codesign_bo.plants.toy", "FirstOrderToyPlant"),
}

#: What ``[simulator].plant`` may be, for error messages.
PLANT_CHOICES = f'{", ".join(SIMULATOR_PLANTS)}, or "module:Class"'


def _import_path(plant: str, name: str) -> tuple[str, str] | None:
    """``"module:Class"`` as (module, class); None for another string (a mistake names
    ``<name>.plant``)."""
    if ":" not in plant:
        return None
    module, _, cls_name = plant.partition(":")
    ok = all(part.isidentifier() for part in module.split(".")) and all(
        part.isidentifier() for part in cls_name.split(".")
    )
    if not ok:
        raise InvalidInputError(
            f"{name}.plant",
            f'an import path must be "module:Class" (dotted Python names), got {plant!r}',
        )
    return module, cls_name


def _plant_location(plant: Any, name: str) -> tuple[str, str]:
    """(module, class) of ``[simulator].plant``: a plant the project knows or an import path;
    anything else is refused, naming ``<name>.plant``."""
    found = isinstance(plant, str) and (SIMULATOR_PLANTS.get(plant) or _import_path(plant, name))
    if not found:
        raise InvalidInputError(
            f"{name}.plant", f"must be one of {PLANT_CHOICES} (your own plant class), got {plant!r}"
        )
    return found


def _import_module(module: str) -> Any:
    """``module`` imported; one found nowhere else is looked for in the current directory as
    well (as ``python -m`` finds it), which the ``codesign-bo`` command does not have on its
    path.  The directory is added at the end of ``sys.path`` (where it finds the module), so it
    shadows no installed module, and a process pool started afterwards inherits it."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        here = os.getcwd()
        known = {os.path.abspath(p or os.curdir) for p in sys.path}
        if exc.name != module.partition(".")[0] or here in known:
            raise
        sys.path.append(here)
        importlib.invalidate_caches()
        try:
            return importlib.import_module(module)
        except ImportError:
            sys.path.remove(here)  # not there either: the path as it was
            raise


def plant_class(plant: str | None, name: str = "simulator") -> type:
    """The class named by ``[simulator].plant``: one the project knows, or ``"module:Class"``
    imported (a mistake names ``<name>.plant``; without a plant: the simulator is Python's)."""
    if plant is None:
        raise InvalidInputError(
            f"{name}.plant",
            "the [simulator] table names no plant, so the simulator is given in Python: pass "
            "simulator=plant to Campaign.init or Campaign.load (or name one in the table: "
            f"{PLANT_CHOICES})",
        )
    module, cls_name = _plant_location(plant, name)
    try:
        obj: Any = _import_module(module)
    except ImportError as exc:
        raise InvalidInputError(
            f"{name}.plant",
            f"cannot import module {module!r} ({exc}): install it, run the command in its "
            "folder, or add its folder to PYTHONPATH",
        ) from None
    for part in cls_name.split("."):
        if not hasattr(obj, part):
            raise InvalidInputError(f"{name}.plant", f"module {module!r} has no {cls_name!r}")
        obj = getattr(obj, part)
    if not isinstance(obj, type):
        raise InvalidInputError(
            f"{name}.plant", f"{plant!r} is not a class (got {type(obj).__name__})"
        )
    return obj


#: The keys of the ``[simulator]`` table.
SIMULATOR_KEYS = (
    "plant",
    "settings",
    "designs",
    "model",
    "warm_start",
    "convergence_n",
    "warm_epsilon",
    "trusted_designs",
    "untrusted_designs",
    "trust_tolerance",
    "trusted_optimum",
)

#: At most this many simulated designs (the multi-source GP is fitted on all of them).
MAX_SIMULATED_DESIGNS = 1000


@dataclass(frozen=True)
class SimulatorSpec:
    """The ``[simulator]`` table of a space file (see the module docstring)."""

    plant: str | None
    settings: tuple[tuple[str, Any], ...] = ()
    designs: int = SIMULATED_DESIGNS
    model: str = "ar1"
    warm_start: bool = True
    convergence_n: int = RIG_CONVERGENCE_N
    warm_epsilon: float | None = WARM_EPSILON
    trusted_designs: int | None = None
    untrusted_designs: int | None = UNTRUSTED_DESIGNS  # resolved (no "auto" here)
    trust_tolerance: float = TRUST_TOLERANCE
    trusted_optimum: int | None = OPTIMUM_EVALUATIONS  # None: off (false in the file)

    @property
    def decides_trust(self) -> bool:
        """Whether the first prototypes decide how far the simulator is trusted
        (``trusted_designs``, ``untrusted_designs`` or ``trusted_optimum`` set)."""
        return (
            self.trusted_designs is not None
            or self.untrusted_designs is not None
            or self.trusted_optimum is not None
        )

    @classmethod
    def from_value(cls, value: Any, name: str, default: Any) -> SimulatorSpec | None:
        """The checked table (``None`` or a :class:`SimulatorSpec` pass through); a mistake
        names ``simulator.<key>``."""
        if value is None or isinstance(value, SimulatorSpec):
            return value
        if not isinstance(value, Mapping):
            raise InvalidInputError(name, f"must be a table, got {value!r}")
        unknown = sorted(set(value) - set(SIMULATOR_KEYS))
        if unknown:
            raise InvalidInputError(
                f"{name}.{printable(unknown[0])}",
                f"unknown key; known: {', '.join(SIMULATOR_KEYS)}",
            )
        plant = value.get("plant")  # None: the simulator is given in Python
        if plant is not None:
            _plant_location(plant, name)  # checked now, imported when first needed
        settings = value.get("settings", {})
        if not isinstance(settings, Mapping):
            raise InvalidInputError(f"{name}.settings", f"must be a table, got {settings!r}")
        designs = value.get("designs", SIMULATED_DESIGNS)
        if isinstance(designs, bool) or not isinstance(designs, int) or designs < 1:
            raise InvalidInputError(f"{name}.designs", f"must be an integer >= 1, got {designs!r}")
        if designs > MAX_SIMULATED_DESIGNS:
            raise InvalidInputError(
                f"{name}.designs", f"{designs} is more than the limit of {MAX_SIMULATED_DESIGNS}"
            )
        from ..bo.optimizer import SOURCE_MODEL_NAMES

        model = value.get("model", "ar1")
        if model not in SOURCE_MODEL_NAMES:
            raise InvalidInputError(
                f"{name}.model", f"must be one of {', '.join(SOURCE_MODEL_NAMES)}, got {model!r}"
            )
        warm = value.get("warm_start", True)
        if not isinstance(warm, bool):
            raise InvalidInputError(f"{name}.warm_start", f"must be true or false, got {warm!r}")
        n = value.get("convergence_n", RIG_CONVERGENCE_N)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise InvalidInputError(f"{name}.convergence_n", f"must be an integer >= 1, got {n!r}")
        eps = check_warm_epsilon(value.get("warm_epsilon", WARM_EPSILON), f"{name}.warm_epsilon")
        trust = _trust_keys(value, designs, name)
        spec = cls(plant, tuple(sorted(settings.items())), designs, model, warm, n, eps, *trust)
        spec._check_settings(name)
        return spec

    def _check_settings(self, name: str) -> None:
        """The plant's settings must be keyword arguments of its class (checked here for a
        plant the project knows; for an imported class when it is built, and not at all for
        a plant given in Python, which has its settings already)."""
        if self.plant in SIMULATOR_PLANTS:
            self._check_settings_of(plant_class(self.plant, name), name)
        elif self.plant is None and self.settings:
            raise InvalidInputError(
                f"{name}.settings",
                "the table names no plant (the simulator is given in Python, with its own "
                "settings): remove [simulator.settings] or name the plant",
            )

    def _check_settings_of(self, cls: type, name: str) -> None:
        try:
            params = inspect.signature(cls).parameters
        except (TypeError, ValueError):  # a class whose signature Python cannot read
            return
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
            return
        for key, _ in self.settings:
            if key not in params or key == "self":
                known = [p for p in params if p != "self"]
                raise InvalidInputError(
                    f"{name}.settings.{printable(key)}",
                    f"{self.plant} has no such setting; known: {', '.join(known) or '(none)'}",
                )

    def to_mapping(self) -> dict[str, Any]:
        """The table as the space file holds it."""
        out: dict[str, Any] = {} if self.plant is None else {"plant": self.plant}
        if self.settings:
            out["settings"] = dict(self.settings)
        out |= {"designs": self.designs, "model": self.model, "warm_start": self.warm_start}
        if self.convergence_n != RIG_CONVERGENCE_N:  # stored before the key: identified as before
            out["convergence_n"] = self.convergence_n
        # always written: a table stored before the key flew the space's tolerance
        # (settings.upgrade_mapping reads its absence as false)
        out["warm_epsilon"] = False if self.warm_epsilon is None else self.warm_epsilon
        if self.trusted_designs is not None:  # only when set: a table without it as before
            out["trusted_designs"] = self.trusted_designs
        # always written: a table stored before its "auto" default kept every design
        # (settings.upgrade_mapping reads its absence as false)
        out["untrusted_designs"] = (
            False if self.untrusted_designs is None else self.untrusted_designs
        )
        if self.trust_tolerance != TRUST_TOLERANCE:
            out["trust_tolerance"] = self.trust_tolerance
        # always written: a table stored before the key searched no optimum
        # (settings.upgrade_mapping reads its absence as false)
        out["trusted_optimum"] = False if self.trusted_optimum is None else self.trusted_optimum
        return out

    def build(self) -> Any:
        """The simulator plant (its settings checked by the plant itself); refused, naming
        ``simulator.plant``, when the table names none (the simulator is then Python's) or
        its class cannot be imported."""
        cls = plant_class(self.plant)
        if self.plant not in SIMULATOR_PLANTS:
            self._check_settings_of(cls, "simulator")
        try:
            return cls(**dict(self.settings))
        except InvalidInputError as exc:
            raise InvalidInputError(f"simulator.settings.{exc.field}", exc.problem) from None
        except (TypeError, ValueError) as exc:
            raise InvalidInputError("simulator.settings", str(exc)) from None
        except Exception as exc:  # your own class's constructor failed
            raise InvalidInputError(
                "simulator.plant", f"{self.plant}(...) failed: {type(exc).__name__}: {exc}"
            ) from None


def _trust_keys(
    value: Mapping[str, Any], designs: int, name: str
) -> tuple[int | None, int | None, float, int | None]:
    """The table's ``trusted_designs``, ``untrusted_designs``, ``trust_tolerance`` and
    ``trusted_optimum``, checked as :class:`~codesign_bo.nested.simulation.SimulatorSettings`
    checks them (a mistake names ``<name>.<key>``).

    >>> _trust_keys({"trusted_optimum": False}, 48, "simulator")[3] is None
    True
    >>> _trust_keys({"trusted_optimum": 2}, 48, "simulator")
    Traceback (most recent call last):
    ...
    codesign_bo.errors.InvalidInputError: simulator.trusted_optimum: must be false (off) or a number of simulated windows >= 4, got 2
    """
    from ..nested.simulation import SimulatorSettings

    trust = (
        value.get("trusted_designs"),
        value.get("untrusted_designs", "auto"),
        value.get("trust_tolerance", TRUST_TOLERANCE),
        value.get("trusted_optimum", OPTIMUM_EVALUATIONS),
    )
    try:
        checked = SimulatorSettings(
            designs=designs,
            trusted_designs=trust[0],
            untrusted_designs=trust[1],
            trust_tolerance=trust[2],
            trusted_optimum=trust[3],
        )
    except InvalidInputError as exc:
        key = exc.field.rpartition(".")[2]
        problem = exc.problem
        if key == "trusted_optimum":  # a space file says false, not None
            problem = problem.replace("must be None or", "must be false (off) or", 1)
        raise InvalidInputError(f"{name}.{key}", problem) from None
    return (
        checked.trusted_designs,
        checked.kept_untrusted,
        checked.trust_tolerance,
        checked.trusted_optimum,
    )


def describe(plant: Any) -> dict[str, Any]:
    """What a stored simulated run says about its simulator."""
    from ..nested.lifecycle import plant_settings

    return {
        "plant": f"{type(plant).__module__}.{type(plant).__qualname__}",
        "plant_settings": plant_settings(plant),
    }


def books_of(campaign: Campaign) -> SimulatorBooks:
    """The campaign's simulated runs (which may not exist yet)."""
    return SimulatorBooks(campaign.store, campaign.name)


def has_simulated(campaign: Campaign) -> bool:
    books = books_of(campaign)
    return any(
        campaign.store.find_run(n) is not None for n in (books.phase_name, books.flights_name)
    )


def simulated_design_count(campaign: Campaign) -> int:
    """How many space-filling designs the simulator has finished for ``campaign simulate``
    (flown or failed; imports not counted)."""
    store = campaign.store
    phase = store.find_run(books_of(campaign).phase_name)
    if phase is None:
        return 0
    kinds = {b.iteration: b.diagnostics.get("kind") for b in store.batches(phase.id)}
    return sum(
        kinds.get(e.iteration) == "simulated" and e.state.final for e in store.evaluations(phase.id)
    )


def _same(a: Mapping[str, float], b: Mapping[str, float]) -> bool:
    return set(a) == set(b) and all(
        math.isclose(float(a[k]), float(b[k]), rel_tol=1e-12, abs_tol=1e-15) for k in a
    )


def simulated_flight(campaign: Campaign, prototype_id: int, design: Mapping[str, float]) -> Any:
    """The finished simulated flight of prototype ``prototype_id`` at ``design`` (its values
    as built), or None."""
    store = campaign.store
    run = store.find_run(books_of(campaign).flights_name)
    if run is None:
        return None
    mine = {
        b.iteration for b in store.batches(run.id) if b.diagnostics.get("prototype") == prototype_id
    }
    found = [
        e
        for e in store.evaluations(run.id)
        if e.iteration in mine and e.state.final and _same(e.design, design)
    ]
    return found[-1] if found else None


def flight_rows(campaign: Campaign, evaluation: Any) -> list[dict[str, Any]]:
    """A stored simulated flight's windows as the warm start's ``{"design", "cost"}`` rows."""
    windows = [
        {"control": w.control, "cost": w.cost, "success": w.success}
        for w in campaign.store.windows(evaluation.id)
    ]
    return window_rows(windows)


def simulator_trust(campaign: Campaign, *, fly: bool = False) -> dict[str, Any] | None:
    """The first prototypes against their simulated flights, for the ``[simulator]`` table's
    ``trusted_designs``, ``untrusted_designs`` or ``trusted_optimum``; None without any of
    them or before every prototype of the first batch is finished (flown, failed or
    abandoned).

    Returns ``tolerance``, ``trusted`` (:func:`~codesign_bo.nested.simulation.simulator_agrees`
    on each prototype's rig cost and its simulated flight's; ``None`` while a simulated flight
    is missing and ``fly`` is false), ``later_batches`` (whether a batch was asked after the
    first: ``trusted_designs`` only acts before one) and ``prototypes``: one row per prototype
    with ``id``, ``cost``, ``simulated_cost`` and ``gap`` (relative; None where one did not
    fly).  ``fly``: simulate a missing flight now (its design as built) and store it.
    """
    from ..nested.simulation import relative_gap, simulator_agrees

    sim = campaign.spec.simulator
    if sim is None or not sim.decides_trust:
        return None
    evals = campaign.store.evaluations(campaign.run_id)  # also while the journal is built
    if not evals:
        return None
    first = min(e.iteration for e in evals)
    mine = [e for e in evals if e.iteration == first]
    if not all(e.state.final for e in mine):
        return None
    rows: list[dict[str, Any]] = []
    missing = False
    for e in mine:
        rig = float(e.cost) if e.state.value == "complete" and e.cost is not None else None
        sim_cost = None
        if rig is not None:  # a prototype that did not fly decides alone: no agreement
            built = campaign.built_design(e.id)
            flight = simulated_flight(campaign, e.id, built)
            if flight is None and fly:
                flight = _fly_simulated(campaign, e, built)
            if flight is None:
                missing = True
            elif flight.state.value == "complete" and flight.cost is not None:
                sim_cost = float(flight.cost)
        gap = relative_gap(rig, sim_cost)
        rows.append({"id": e.id, "cost": rig, "simulated_cost": sim_cost, "gap": gap})
    tol = sim.trust_tolerance
    trusted: bool | None
    if any(r["cost"] is None or (r["gap"] is not None and r["gap"] > tol) for r in rows):
        trusted = False  # decided whatever the missing flights say
    elif missing:
        trusted = None
    else:
        trusted = simulator_agrees([(r["cost"], r["simulated_cost"]) for r in rows], tol)
    return {
        "tolerance": tol,
        "trusted": trusted,
        "later_batches": any(e.iteration != first for e in evals),
        "prototypes": rows,
    }


def _fly_simulated(campaign: Campaign, e: Any, built: Mapping[str, float]) -> Any:
    """Simulate prototype ``e``'s flight at ``built`` and store it (None without a simulator)."""
    from ..nested.codesign import evaluate_design

    plant = campaign.simulator
    if plant is None:
        return None
    out = evaluate_design(plant, built, _simulator_tuner(campaign, e.iteration, e.index))
    books = open_books(campaign, plant)
    with campaign.store.transaction():
        if simulated_flight(campaign, e.id, built) is None:
            books.record_flight(e.id, {"design": dict(built), **out})
    return simulated_flight(campaign, e.id, built)


def _simulator_tuner(campaign: Campaign, iteration: int, index: int) -> Any:
    """The inner loop flown in the simulator (deterministic: not noise-aware, no
    confirmation window), with the campaign's seed."""
    s = replace(campaign.spec, noise_aware=False, confirm_window=False)
    return s.inner_tuner(iteration, index)


def open_books(campaign: Campaign, plant: Any) -> SimulatorBooks:
    """The campaign's simulated runs, created when new (one transaction)."""
    with campaign.store.transaction():
        return SimulatorBooks.open(
            campaign.store, campaign.name, {"simulator": describe(plant)}, phase=True
        )


def run_simulations(
    campaign: Campaign,
    plant: Any,
    designs: int,
    executor: Executor,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """``campaign simulate``: bring the campaign to ``designs`` simulated space-filling designs
    (the first ones again after an interruption; more are the Sobol sequence's next points)
    and a simulated flight of every pending prototype without one (when ``warm_start``);
    each result is committed as it arrives, so a kill loses at most the ones in flight.

    Returns counts: ``designs`` (simulated now), ``flights`` (simulated now), ``failed``
    (of those), and the totals ``total_designs`` and ``total_flights``.
    """
    from ..nested.codesign import evaluate_design

    store, spec = campaign.store, campaign.spec
    books = open_books(campaign, plant)
    phase = store.find_run(books.phase_name).id
    with store.transaction():
        kinds = {b.iteration: b.diagnostics for b in store.batches(phase)}
        mine = [
            e
            for e in store.evaluations(phase)
            if kinds.get(e.iteration, {}).get("kind") == "simulated"
        ]
        if designs > len(mine):
            chosen = simulated_designs(spec.plant_space, designs, spec.seed)[len(mine) :]
            it = store.next_iteration(phase)
            kinds[it] = {"iteration": it, "kind": "simulated", "first": len(mine)}
            store.add_batch(phase, it, chosen, diagnostics=kinds[it])
        store.requeue_running(phase)
        todo = [
            e
            for e in store.evaluations(phase, state=["pending"])
            if kinds[e.iteration].get("kind") == "simulated"
        ]
    warm = campaign.warm_start
    flights: list[tuple[int, dict[str, float], Any]] = []
    if warm:
        for e in campaign.journal.evaluations():
            if e.state.final:
                continue
            built = campaign.built_design(e.id)
            if simulated_flight(campaign, e.id, built) is None:
                flights.append((e.id, built, _simulator_tuner(campaign, e.iteration, e.index)))
    futures: dict[Any, tuple[str, Any]] = {}
    for e in todo:
        index = kinds[e.iteration].get("first", 0) + e.index
        tuner = _simulator_tuner(campaign, 0, index)
        futures[executor.submit(evaluate_design, plant, e.design, tuner)] = ("design", e)
    for pid, built, tuner in flights:
        futures[executor.submit(evaluate_design, plant, built, tuner)] = ("flight", (pid, built))
    total, done, failed = len(futures), 0, 0
    if progress is not None:
        progress(0, total)
    for fut in as_completed(futures):
        kind, what = futures[fut]
        out = fut.result()
        failed += not out.get("success")
        with store.transaction():
            if kind == "design":
                if store.get_evaluation(what.id).state.final:  # another simulate finished it
                    continue
                books.record_phase(what.id, out)
            else:
                pid, built = what
                if simulated_flight(campaign, pid, built) is None:
                    books.record_flight(pid, {"design": built, **out})
        done += 1
        if progress is not None:
            progress(done, total)
    summary = books.summary()
    return {
        "designs": len(todo),
        "flights": len(flights),
        "failed": failed,
        "total_designs": summary["designs"],
        "total_flights": summary["flights"],
        "wall_time_s": summary["wall_time_s"],
    }


# ---------------------------------------------------------------------- imports
def _windows_of(config: Mapping[str, Any]) -> tuple[float, float] | None:
    sched = config.get("schedule")
    if isinstance(sched, Mapping) and "settle_s" in sched and "perform_s" in sched:
        return float(sched["settle_s"]), float(sched["perform_s"])
    return None


def _check_windows(campaign: Campaign, theirs: tuple[float, float] | None, what: str) -> None:
    s = campaign.spec.schedule
    if theirs is None:
        raise InvalidInputError(
            "from", f"{what} does not say its windows' settle and perform times"
        )
    if not (
        math.isclose(theirs[0], s.settle_s, rel_tol=1e-9)
        and math.isclose(theirs[1], s.perform_s, rel_tol=1e-9)
    ):
        raise InvalidInputError(
            "from",
            f"{what} flew windows of {theirs[0]:g} s settle and {theirs[1]:g} s performance, "
            f"the campaign {s.settle_s:g} s and {s.perform_s:g} s: its costs are on another scale",
        )


def _candidates(
    campaign: Campaign, source: Any, runs: Sequence[str] | None
) -> tuple[list[tuple[str, list[dict[str, Any]]]], str]:
    """The importable runs of store ``source`` with their rows ``{design, cost, control,
    state, reason, id}``, and what kind of store it is."""
    from ..space import Space

    plant_names = tuple(campaign.spec.plant_space.names)
    control_names = tuple(campaign.spec.control_space.names)
    all_runs = source.runs()
    meta = next((r for r in all_runs if r.name == "benchmark" and "problem" in r.config), None)
    out: list[tuple[str, list[dict[str, Any]]]] = []
    if meta is not None:  # a benchmark store: each task's best design and cost
        _check_windows(campaign, _windows_of(meta.config["problem"]), "the benchmark")
        for r in all_runs:
            m = r.config.get("metrics")
            if "task" not in r.config or not isinstance(m, Mapping):
                continue
            if runs is not None and r.name not in runs:
                continue
            design, control, cost = m.get("best_design"), m.get("best_control"), m.get("best_cost")
            if not isinstance(design, Mapping) or tuple(design) != plant_names:
                continue
            if cost is None or not math.isfinite(float(cost)):
                continue
            ctrl = dict(control) if isinstance(control, Mapping) else None
            if ctrl is not None and tuple(ctrl) != control_names:
                ctrl = None
            out.append(
                (
                    r.name,
                    [
                        {
                            "design": dict(design),
                            "cost": float(cost),
                            "control": ctrl,
                            "state": "complete",
                            "reason": None,
                            "id": None,
                        }
                    ],
                )
            )
        return out, "benchmark"
    for r in all_runs:  # a co-design store (reproduce, NestedCoDesign(store=...))
        cfg = r.config
        if "plant_space" not in cfg or cfg.get("kind") or cfg.get("source") == "simulator":
            continue
        if runs is not None and r.name not in runs:
            continue
        try:
            ps = (
                Space.from_json(cfg["plant_space"]) if isinstance(cfg["plant_space"], str) else None
            )
            cs = (
                Space.from_json(cfg["control_space"])
                if isinstance(cfg.get("control_space"), str)
                else None
            )
        except InvalidInputError:
            continue
        if ps is None or tuple(ps.names) != plant_names:
            continue
        if cs is not None and tuple(cs.names) != control_names:
            continue
        _check_windows(campaign, _windows_of(cfg), f"run {r.name!r}")
        rows = []
        for e in source.evaluations(r.id):
            if e.state.value == "complete" and e.cost is not None and math.isfinite(e.cost):
                rows.append(
                    {
                        "design": dict(e.design),
                        "cost": float(e.cost),
                        "control": e.control_best,
                        "state": "complete",
                        "reason": None,
                        "id": e.id,
                    }
                )
            elif e.state.value == "failed":
                rows.append(
                    {
                        "design": dict(e.design),
                        "cost": None,
                        "control": None,
                        "state": "failed",
                        "reason": e.failure_reason or "failed",
                        "id": e.id,
                    }
                )
        out.append((r.name, rows))
    return out, "co-design"


def import_simulated(
    campaign: Campaign, path: str | os.PathLike[str], runs: Iterable[str] | None = None
) -> dict[str, Any]:
    """``campaign simulate NAME --from STORE [--run RUN ...]``: import the simulated results
    of another store, in one transaction (all or nothing).

    A ``reproduce`` store (or any store of :class:`~codesign_bo.nested.codesign.NestedCoDesign`
    runs): every finished evaluation of each run over the campaign's plant and control
    parameters; a ``benchmark`` store (which keeps each task's metrics, not its evaluations):
    each task's best design and cost.  The source must have flown the campaign's windows (the
    same settle and performance times: costs on one scale); designs outside the campaign's
    bounds are left out and counted; a run imported before is not imported again.  Returns
    ``runs`` (imported now), ``imported`` and ``failed`` (evaluations), ``outside`` (left out)
    and ``skipped_runs`` (imported before).
    """
    from ..store import Store

    p = Path(path)
    if not p.is_file():
        raise InvalidInputError("from", f"no such store {str(p)!r}")
    wanted = None if runs is None else list(dict.fromkeys(runs))
    with tempfile.TemporaryDirectory(prefix="codesign-bo-import-") as tmp:
        # read from a snapshot: the source store is never written (not even its header)
        copy = Path(tmp) / "source.sqlite"
        try:
            src = sqlite3.connect(f"{p.resolve().as_uri()}?mode=ro", uri=True, timeout=30)
            try:
                dst = sqlite3.connect(copy)
                try:
                    src.backup(dst)
                finally:
                    dst.close()
            finally:
                src.close()
            source = Store(copy)
        except (sqlite3.Error, InvalidInputError) as exc:
            raise InvalidInputError(
                "from", f"cannot read {str(p)!r} as a store: {getattr(exc, 'problem', exc)}"
            ) from None
        try:
            found, kind = _candidates(campaign, source, wanted)
        finally:
            source.close()
    if wanted is not None:
        missing = [r for r in wanted if r not in {n for n, _ in found}]
        if missing:
            raise InvalidInputError(
                "runs",
                f"{missing[0]!r} is not an importable run of {str(p)!r} (over the "
                "campaign's parameters)",
            )
    if not found:
        raise InvalidInputError(
            "from",
            f"{str(p)!r} holds no {kind} run over the campaign's plant parameters "
            f"({', '.join(campaign.spec.plant_space.names)})",
        )
    origin = str(p.resolve())
    space = campaign.spec.plant_space
    store = campaign.store
    with store.transaction():
        books = SimulatorBooks.open(
            store, campaign.name, {"simulator": {"imported": True}}, phase=True
        )
        phase = store.find_run(books.phase_name).id
        before = {
            (b.diagnostics.get("from"), name)
            for b in store.batches(phase)
            if b.diagnostics.get("kind") == "imported"
            for name in b.diagnostics.get("runs", [])
        }
        new = [(n, rows) for n, rows in found if (origin, n) not in before]
        skipped = len(found) - len(new)
        rows = [(n, r) for n, rs in new for r in rs]
        inside = [(n, r) for n, r in rows if _inside(space, r["design"])]
        outside = len(rows) - len(inside)
        imported = failed = 0
        if inside:
            it = store.next_iteration(phase)
            ids = store.add_batch(
                phase,
                it,
                [r["design"] for _, r in inside],
                diagnostics={
                    "iteration": it,
                    "kind": "imported",
                    "from": origin,
                    "store": kind,
                    "runs": [n for n, _ in new],
                },
            )
            for eid, (n, r) in zip(ids, inside, strict=True):
                result = {
                    "source": "simulator",
                    "imported": {"from": origin, "run": n, "id": r["id"]},
                }
                store.mark_running(eid)
                if r["state"] == "complete":
                    store.complete(eid, r["cost"], control_best=r["control"], result=result)
                    imported += 1
                else:
                    store.fail(eid, r["reason"], result=result)
                    failed += 1
    return {
        "runs": len(new),
        "imported": imported,
        "failed": failed,
        "outside": outside,
        "skipped_runs": skipped,
    }


def _inside(space: Any, design: Mapping[str, float]) -> bool:
    try:
        d = {p.name: float(design[p.name]) for p in space.parameters}
    except (KeyError, TypeError, ValueError):
        return False
    return all(
        math.isfinite(d[p.name]) and p.lower <= d[p.name] <= p.upper for p in space.parameters
    )


def simulated_summary(campaign: Campaign) -> dict[str, Any] | None:
    """Status's ``simulated``: counts of simulated designs (complete, failed), imported ones,
    simulated flights and their compute time; None without any.  With the search for the
    simulator's optimum (``trusted_optimum``), ``optimum_windows`` too (and their time)."""
    if not has_simulated(campaign):
        return None
    store, books = campaign.store, books_of(campaign)
    out = {"designs": 0, "failed": 0, "imported": 0, "flights": 0, "wall_time_s": 0.0}
    phase = store.find_run(books.phase_name)
    if phase is not None:
        kinds = {b.iteration: b.diagnostics.get("kind") for b in store.batches(phase.id)}
        for e in store.evaluations(phase.id):
            if not e.state.final:
                continue
            if kinds.get(e.iteration) == "imported":
                out["imported"] += 1
            elif e.state.value == "complete":
                out["designs"] += 1
            else:
                out["failed"] += 1
            out["wall_time_s"] += e.wall_time_s or 0.0
    flights = store.find_run(books.flights_name)
    if flights is not None:
        for e in store.evaluations(flights.id):
            if e.state.final:
                out["flights"] += 1
                out["wall_time_s"] += e.wall_time_s or 0.0
    optimum = store.find_run(SimulatorOptimum(store, campaign.name).run_name)
    if optimum is not None:  # only where searched: a status without it as before
        done = [e for e in store.evaluations(optimum.id) if e.state.final]
        out["optimum_windows"] = len(done)
        out["wall_time_s"] += sum(e.wall_time_s or 0.0 for e in done)
    return out


def simulated_export(campaign: Campaign) -> list[dict[str, Any]]:
    """Export's ``simulated``: every simulated evaluation, marked by its kind (``design``,
    ``imported``, ``flight`` of a prototype, or ``optimum``: one window of the search for the
    simulator's optimum, at the setting ``control_best``, or ``control`` where it did not fly)."""
    store, books = campaign.store, books_of(campaign)
    out: list[dict[str, Any]] = []
    names = (books.phase_name, books.flights_name, SimulatorOptimum(store, campaign.name).run_name)
    for name in names:
        run = store.find_run(name)
        if run is None:
            continue
        diags = {b.iteration: b.diagnostics for b in store.batches(run.id)}
        for e in store.evaluations(run.id):
            d = diags.get(e.iteration, {})
            if d.get("kind") == "simulator-optimum":  # the search's answer, not a window
                continue
            if d.get("kind") == "simulated-joint":
                result = e.result if isinstance(e.result, dict) else {}
                out.append(
                    e.summary()
                    | {
                        "kind": "optimum",
                        "source": "simulator",
                        "prototype": None,
                        "imported": None,
                        "control": e.control_best or result.get("control"),
                        "windows": 1 if e.state.final else 0,
                    }
                )
                continue
            kind = {"imported": "imported", "simulated-flight": "flight"}.get(
                d.get("kind"), "design"
            )
            out.append(
                e.summary()
                | {
                    "kind": kind,
                    "source": "simulator",
                    "prototype": d.get("prototype"),
                    "imported": (e.result or {}).get("imported")
                    if isinstance(e.result, dict)
                    else None,
                    "windows": len(store.windows(e.id)),
                }
            )
    return out


def check_campaign_simulator(plant: Any, spec: Any) -> None:
    """A simulator must be a plant over the campaign's parameters, covering its bounds."""
    check_simulator(plant, spec.plant_space, spec.control_space, bounds=True)
