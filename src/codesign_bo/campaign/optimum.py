"""A campaign's ``[simulator] trusted_optimum``: the simulator's own optimum of design and
setting, searched once the first prototypes fly as the simulator says, built first in the next
batch and, once its prototype flies as the simulator says too, the campaign's recommendation
at the simulator's setting (the campaign stops: ``OPTIMUM_FLOWN``).

This is the co-design loop's ``SimulatorSettings.trusted_optimum``
(:class:`~codesign_bo.nested.codesign.NestedCoDesign`) for people who build and fly each
batch.  ``Campaign.trust`` (which ``suggest`` calls first) decides from the first batch
(:func:`~codesign_bo.campaign.simulator.simulator_trust`); where every prototype agrees with
its simulated flight, :func:`simulator_optimum` searches the simulator's optimum
(:class:`~codesign_bo.nested.sim_optimum.SimulatorOptimum`: Nelder-Mead over design and setting,
one fresh simulated window each, from the campaign's best simulated evaluation) into the store
run ``<campaign>/simulator-optimum``, each window committed as it is flown: a kill loses none
and the next ``suggest`` finishes the same search.  Where the first prototypes disagree,
nothing is searched and the campaign is what it would be without the key.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from ..errors import InvalidInputError
from ..locking import LockedError, OutputLock
from ..nested.codesign import OPTIMUM_FLOWN
from ..nested.sim_optimum import SimulatorOptimum
from ..nested.simulation import relative_gap
from .simulator import _fly_simulated, _same, books_of, simulated_flight, simulator_trust

if TYPE_CHECKING:  # pragma: no cover
    from .core import Campaign

__all__ = ["OPTIMUM_FLOWN", "optimum_books", "optimum_windows", "simulator_optimum"]


def optimum_books(campaign: Campaign) -> SimulatorOptimum:
    """The campaign's search for the simulator's optimum (the store run
    ``<campaign>/simulator-optimum``, which may not exist yet)."""
    return SimulatorOptimum(campaign.store, campaign.name)


def simulator_optimum(
    campaign: Campaign,
    trust: Mapping[str, Any] | None = None,
    *,
    search: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any] | None:
    """The simulator's optimum of the ``[simulator]`` table's ``trusted_optimum``, where the
    first prototypes agree with their simulated flights (``trust``: :func:`simulator_trust`,
    read now when not given): ``design``, ``control`` (the setting the simulator says is
    best), ``cost`` (its simulated window's), ``evaluations`` (simulated windows flown),
    ``prototype`` (the id of the prototype built at that design, None before one is asked),
    ``gap`` (that prototype's rig cost against its simulated flight, relative; None before it
    flew) and ``recommended`` (it flew within ``trust_tolerance`` of its simulated flight: the
    campaign's recommendation, and the campaign stops).

    ``search``: search it now when not stored yet (``Campaign.trust``: the simulator flies,
    each window committed as it finishes, ``progress(done, total)`` after each; one search at
    a time per campaign file, a second is refused naming the first), and simulate the lead
    prototype's flight where it is missing.  Without ``search`` only what is stored is read.
    None: the key is off, the first prototypes do not (yet) agree, or nothing is stored (or,
    when searching, no simulated evaluation or window flew)."""
    sim = campaign.spec.simulator
    if sim is None or sim.trusted_optimum is None:
        return None
    if trust is None:
        trust = simulator_trust(campaign)
    if trust is None or trust["trusted"] is not True:
        return None
    books = optimum_books(campaign)
    found = books.result()
    if found is None and search:
        found = _search(campaign, books, sim.trusted_optimum, progress)
    if found is None:
        return None
    lead, gap = _lead_prototype(campaign, found["design"], fly=search)
    return dict(found) | {
        "prototype": None if lead is None else lead.id,
        "gap": gap,
        "recommended": gap is not None and gap <= sim.trust_tolerance,
    }


def _search(
    campaign: Campaign,
    books: SimulatorOptimum,
    evaluations: int,
    progress: Callable[[int, int], None] | None,
) -> dict[str, Any] | None:
    """Search the simulator's optimum into the store (None where nothing could start it or
    no simulated window flew: the campaign goes on as without the key)."""
    start = books_of(campaign).best()
    if start is None:  # no simulated evaluation flew with a setting: nothing to start from
        return None
    plant = campaign.require_simulator()
    spec = campaign.spec
    store = campaign.store
    lock = None
    if store.path != ":memory:":  # two searches at once would fly the same windows
        lock = OutputLock.store_run(store.path, f"{campaign.name}.simulator-optimum")
        try:
            lock.acquire()
        except LockedError as exc:
            raise LockedError("simulator", exc.path, exc.holder) from None
    try:
        if progress is not None:
            plant = _Counted(plant, optimum_windows(campaign), evaluations, progress)
        try:
            return books.search(
                plant,
                spec.plant_space,
                spec.control_space,
                (spec.schedule.settle_s, spec.schedule.perform_s),
                evaluations,
                start,
            )
        except InvalidInputError as exc:
            if exc.field != "simulator":  # "no simulated window flew": no optimum
                raise
            return None
    finally:
        if lock is not None:
            lock.release()


def optimum_windows(campaign: Campaign) -> int:
    """How many simulated windows of the search for the simulator's optimum are stored
    (flown or failed)."""
    run = campaign.store.find_run(optimum_books(campaign).run_name)
    if run is None:
        return 0
    return sum(e.state.final for e in campaign.store.evaluations(run.id))


def _lead_prototype(
    campaign: Campaign, design: Mapping[str, float], *, fly: bool
) -> tuple[Any, float | None]:
    """The prototype built at the simulator's optimum ``design`` (the first that flew, else
    the first asked; None: none) and its rig cost's relative gap to its simulated flight (as
    built; None while it has not flown or has no simulated flight; ``fly``: simulate a
    missing one now)."""
    mine = [e for e in campaign.store.evaluations(campaign.run_id) if _same(e.design, design)]
    flown = [e for e in mine if e.state.value == "complete" and e.cost is not None]
    if not flown:
        return (mine[0] if mine else None), None
    e = flown[0]
    built = campaign.built_design(e.id)
    flight = simulated_flight(campaign, e.id, built)
    if flight is None and fly:
        flight = _fly_simulated(campaign, e, built)
    sim_cost = None
    if flight is not None and flight.state.value == "complete" and flight.cost is not None:
        sim_cost = float(flight.cost)
    return e, relative_gap(float(e.cost), sim_cost)


class _Counted:
    """The simulator with ``progress(done, total)`` called as each window's session closes."""

    def __init__(
        self, plant: Any, done: int, total: int, progress: Callable[[int, int], None]
    ) -> None:
        self.plant, self.done, self.total, self.progress = plant, done, total, progress
        self.plant_space, self.control_space = plant.plant_space, plant.control_space

    def start(self, design: Mapping[str, float]) -> _CountedSession:
        return _CountedSession(self, self.plant.start(design))


class _CountedSession:
    def __init__(self, owner: _Counted, session: Any) -> None:
        self.owner, self.session = owner, session

    def run_window(self, control: Mapping[str, float], settle_s: float, perform_s: float) -> Any:
        return self.session.run_window(control, settle_s, perform_s)

    def close(self) -> None:
        self.session.close()
        o = self.owner
        o.done += 1
        o.progress(min(o.done, o.total), o.total)
