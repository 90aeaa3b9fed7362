"""The simulator beside the rig: simulated designs, warm-started flights (strategies
``sim-informed`` and ``sim-transfer``).

A lab's calibrated simulator is a second, cheap source of ``J``.  The nested loop
(:class:`~codesign_bo.nested.codesign.NestedCoDesign` with ``simulator=``) uses it three ways:

* **simulated designs first**: before the first prototype, :attr:`SimulatorSettings.designs`
  space-filling plant designs are each tuned by the inner loop *in the simulator*; their
  ``J_sim(p_c*(p_p), p_p)`` are the simulator source of the outer loop's multi-source GP
  (:mod:`codesign_bo.bo.multisource`), on whose rig posterior every batch of prototypes is
  chosen by local penalization (``sim-informed``);
* **a simulated flight before every rig flight**: the prototype's design (as built, where the
  plant reports it: ``plant.as_built(design)``) is flown in the simulator first; its ``J_sim``
  is one more simulator point of the outer loop, and its windows' ``J_sim(theta)`` curve
  warm-starts the rig's inner loop (:meth:`~codesign_bo.nested.inner.OnlineTuner.warm_started`:
  the first window at the simulator's ``p_c*(p_p)``, the simulated curve as the inner GP's prior
  mean, one initial setting instead of two);
* ``sim-transfer``: the paper's loop run in the simulator alone to its own stop, then one
  prototype of the simulator's best design, tuned on the rig (warm-started).

In the store a simulated evaluation is never a prototype: the simulated designs are the run
``<name>/simulator`` and the simulated flights of prototypes ``<name>/simulator-flights``,
each evaluation's ``result["source"]`` is ``"simulator"`` and a prototype's is ``"rig"``, with its
simulated flight summarized under ``result["simulated"]`` and its rig window count under
``result["windows_flown"]``.  The run's own evaluations (what is priced, Eq. 46 to 50) are the
prototypes alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from ..errors import InvalidInputError
from ..space import Space
from ..store.records import Window
from .sim_optimum import OPTIMUM_EVALUATIONS

if TYPE_CHECKING:  # pragma: no cover
    from ..bo.stopping import ConvergenceRule

__all__ = [
    "RIG_CONVERGENCE_N",
    "SIMULATED_PHASES",
    "SIMULATED_DESIGNS",
    "SIMULATOR_KEYS_ADDED",
    "TRUST_TOLERANCE",
    "UNTRUSTED_DESIGNS",
    "WARM_EPSILON",
    "SimulatorSettings",
    "check_simulator",
    "check_warm_epsilon",
    "rig_convergence",
    "evaluate_with_simulator",
    "relative_gap",
    "simulated_designs",
    "simulator_agrees",
    "trusts_simulator",
    "window_rows",
]


#: Eq. 24's ``n`` on the rig once there are simulated data (``SimulatorSettings.convergence_n``
#: and a campaign's ``[simulator] convergence_n`` default to it).
RIG_CONVERGENCE_N = 1

#: What is simulated before the first prototype (``SimulatorSettings.phase``).
SIMULATED_PHASES = ("space-filling", "optimize")

#: The relative Eq. 24 tolerance of a warm-started rig flight's inner loop
#: (``SimulatorSettings.warm_epsilon`` and a campaign's ``[simulator] warm_epsilon`` default to
#: it).  On ``bat-lab`` at the default mismatch (50 seeds of 12 designs first,
#: ``docs/sim-informed.md``) it flew 8.0 windows per warm rig flight against 15.9 at the
#: study's 0.1 %, for a regret lower than the study tolerance's in 29 of 50 seeds (not
#: decided) and lower than lab-only's in 36 of 50.
WARM_EPSILON = 0.01

#: The relative gap between a first prototype's rig cost and its simulated flight's under
#: which ``SimulatorSettings.trusted_designs`` trusts the simulator (on ``bat-lab``, seeds 0 to
#: 29: the largest gap of the first two prototypes was 0.012 to 0.109 at mismatch ``none``,
#: 0.090 and more at the default, 0.118 and more at ``large``; ``docs/sim-informed.md``).
TRUST_TOLERANCE = 0.08

#: The space-filling designs simulated before the first prototype
#: (``SimulatorSettings.designs`` and a campaign's ``[simulator] designs`` default to it).
SIMULATED_DESIGNS = 48

#: How many of the designs simulated first the simulator surface keeps once the first
#: prototypes disagree with their simulated flights (``SimulatorSettings.untrusted_designs``,
#: ``"auto"``: this many where more were simulated first).  On ``bat-lab``
#: (``docs/sim-informed.md``) 48 first, then 12 once distrusted, had a lower regret than 12
#: designs first (the default before) in 105 of 165 seeds at mismatch ``none`` (higher in 55,
#: p = 9.5e-5), 24 / 24 of 50 at the default mismatch and 24 / 35 of 60 at ``large`` (p = 0.19,
#: with 6 recommendations that do not fly against 1).
UNTRUSTED_DESIGNS = 12

#: What a run stored before a simulator setting's key existed flew, where that is not the
#: setting's default today: warm flights at the settings' own tolerance, all the simulated
#: designs kept whatever the first prototypes say (a resumed run is checked against it; a
#: campaign's table, by ``settings.upgrade_mapping``).
SIMULATOR_KEYS_ADDED: dict[str, Any] = {
    "warm_epsilon": None,
    "untrusted_designs": None,
    "trusted_optimum": None,
}


def check_warm_epsilon(value: Any, field: str) -> float | None:
    """A warm-started flight's relative inner tolerance: a number in (0, 1), or ``None`` (or
    ``False``, as a space file writes it) for the settings' own tolerance.

    >>> check_warm_epsilon(0.01, "simulator.warm_epsilon")
    0.01
    >>> check_warm_epsilon(False, "simulator.warm_epsilon") is None
    True
    >>> check_warm_epsilon(2, "simulator.warm_epsilon")
    Traceback (most recent call last):
    ...
    codesign_bo.errors.InvalidInputError: simulator.warm_epsilon: must be a number in (0, 1), or None (false in a space file) for the settings' own tolerance, got 2
    """
    if value is None or value is False:
        return None
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or not 0 < value < 1
    ):
        raise InvalidInputError(
            field,
            "must be a number in (0, 1), or None (false in a space file) for the settings' own "
            f"tolerance, got {value!r}",
        )
    return float(value)


def rig_convergence(rule: ConvergenceRule, n: int | None) -> ConvergenceRule:
    """The outer rule with Eq. 24's ``n`` on the rig (``None``: ``rule`` as it is).

    >>> from codesign_bo.bo.stopping import OUTER_CONVERGENCE
    >>> rig_convergence(OUTER_CONVERGENCE, 1).n, rig_convergence(OUTER_CONVERGENCE, None).n
    (1, 2)
    """
    return rule if n is None else replace(rule, n=n)


@dataclass(frozen=True)
class SimulatorSettings:
    """How a strategy uses the simulator.

    ``designs``: simulated plant designs before the first prototype (``sim-informed``; the
    default :data:`SIMULATED_DESIGNS`, 48);
    ``model``: the multi-source model (``"ar1"``, the default, or ``"prior-mean"``);
    ``warm_start``: warm-start each rig flight from a simulated flight of the same design;
    ``transfer``: ``sim-transfer`` (the simulator's own optimum, one prototype);
    ``convergence_n``: the ``n`` of the outer loop's Eq. 24 on the rig (``None``: the
    settings' own, the paper's 2).  The default 1 stops once one batch of prototypes has not
    moved the best by the tolerance (its standard error under it as well, noise-aware): the
    first batch already starts at the simulator's optimum, not at space-filling designs.  On
    ``bat-lab`` (``docs/sim-informed.md``) n = 1 built 0.45 of lab-only's prototypes (median, 50
    seeds) at a lower regret (lower in 33 of 50 seeds, p = 0.033; with 12 designs first 36 of
    50, p = 0.0026); n = 2 (measured with an
    earlier warm start) built 1.8 times n = 1's for a regret lower in the direction of every
    mismatch level, none decided.  ``best_on``: the posterior the
    recommended prototype (and Eq. 24's estimate) is taken on, ``"rig"`` (the default: a GP
    of the prototypes' costs alone) or ``"multi-source"`` (the model the batches are chosen
    on; measured worse on ``bat-lab``: see ``BatchBayesianOptimizer``'s ``best_on``).
    ``phase``: the simulated designs before the first prototype, ``"space-filling"`` (the
    default: ``designs`` scrambled Sobol designs) or ``"optimize"`` (the paper's loop run in
    the simulator to its own stop, as ``sim-transfer`` runs it; ``designs`` is then unused), so
    that the first prototype is the simulator's optimum.
    ``trusted_designs``: once the first prototypes (the first iteration) have all flown and
    each one's rig cost is within ``trust_tolerance`` (relative) of its simulated flight's
    (the same body as built), simulate more space-filling designs, up to ``trusted_designs``
    in all, before the next batch is chosen (``None``, the default: never).  The simulator is
    then trusted as far as the rig has checked it: a denser simulator surface, where the first
    prototypes say the model is right.  The gap is relative to the simulated cost: a plant
    whose cost nears zero at good designs is rarely trusted (it then flies as without the
    setting).  The first iteration's gap tells the mismatch levels of
    ``bat-lab`` apart (``docs/sim-informed.md``, "Trusting the simulator once the first
    prototypes agree").
    ``untrusted_designs``: the reverse: when the first prototypes do not agree so (one did not
    fly, or one's gap is above ``trust_tolerance``), the simulator surface keeps only the first
    ``untrusted_designs`` of the ``designs`` from then on (the simulated flights of the
    prototypes stay); ``None`` (or ``False``): all of them.  The default ``"auto"`` is
    :data:`UNTRUSTED_DESIGNS` (12) where more space-filling designs are simulated first and
    ``trusted_designs`` is not given, else ``None`` (:attr:`kept_untrusted` resolves it).  So
    by default the first prototypes are chosen on the dense surface of 48 designs, which pays
    where the model is right, and a rig that disagrees falls back to the sparse one (measured
    on ``bat-lab``: :data:`UNTRUSTED_DESIGNS`).  At most one of ``trusted_designs`` and
    ``untrusted_designs``.
    ``warm_epsilon``: the relative tolerance of Eq. 24 in a warm-started rig flight's inner
    loop (the default :data:`WARM_EPSILON`, 1 %; ``None``: the settings' own, 0.1 % in the
    study); a flight the simulator could not warm-start keeps the settings' own.  The simulated
    flight's prior lets the rig flight stop at a coarser tolerance without choosing a worse
    setting: on ``bat-lab`` (``docs/sim-informed.md``) the same 19 designs' warm flights at 1 %
    flew 44 % of the study's cold windows and chose a setting of lower true cost in 12 of 16.
    ``trusted_optimum``: once the first prototypes agree with their simulated flights (as
    for ``trusted_designs``), search the simulator's own optimum of design and setting
    together with this many simulated windows (:mod:`~codesign_bo.nested.sim_optimum`: one
    window at one setting each, Nelder-Mead from the best simulated design), start the next
    batch with that design, and, if its prototype then flies within ``trust_tolerance`` of its
    simulated flight, recommend it at the simulator's setting and stop (the default
    :data:`~codesign_bo.nested.sim_optimum.OPTIMUM_EVALUATIONS`, 64 windows; ``None`` or
    ``False``: never; ``sim-transfer`` never).  Where the first prototypes disagree nothing
    changes.
    """

    designs: int = SIMULATED_DESIGNS
    model: str = "ar1"
    warm_start: bool = True
    transfer: bool = False
    convergence_n: int | None = RIG_CONVERGENCE_N
    best_on: str = "rig"
    phase: str = "space-filling"
    warm_epsilon: float | None = WARM_EPSILON
    trusted_designs: int | None = None
    untrusted_designs: int | str | None = "auto"
    trust_tolerance: float = TRUST_TOLERANCE
    trusted_optimum: int | None = OPTIMUM_EVALUATIONS

    def __post_init__(self) -> None:
        from ..bo.optimizer import BEST_ON
        from ..bo.optimizer import SOURCE_MODEL_NAMES as SOURCE_MODELS

        if self.best_on not in BEST_ON:
            raise InvalidInputError(
                "simulator.best_on", f"must be one of {', '.join(BEST_ON)}, got {self.best_on!r}"
            )

        if self.phase not in SIMULATED_PHASES:
            raise InvalidInputError(
                "simulator.phase",
                f"must be one of {', '.join(SIMULATED_PHASES)}, got {self.phase!r}",
            )
        if isinstance(self.designs, bool) or not isinstance(self.designs, int) or self.designs < 1:
            raise InvalidInputError(
                "simulator.designs", f"must be an integer >= 1, got {self.designs!r}"
            )
        if self.model not in SOURCE_MODELS:
            raise InvalidInputError(
                "simulator.model", f"must be one of {', '.join(SOURCE_MODELS)}, got {self.model!r}"
            )
        for name in ("warm_start", "transfer"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidInputError(f"simulator.{name}", "must be True or False")
        eps = check_warm_epsilon(self.warm_epsilon, "simulator.warm_epsilon")
        object.__setattr__(self, "warm_epsilon", eps)  # False (a space file's "off"): None
        n = self.convergence_n
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
            raise InvalidInputError(
                "simulator.convergence_n", f"must be None or an integer >= 1, got {n!r}"
            )
        t = self.trusted_designs
        if t is not None:
            if isinstance(t, bool) or not isinstance(t, int) or t <= self.designs:
                raise InvalidInputError(
                    "simulator.trusted_designs",
                    f"must be None or an integer above designs ({self.designs}), got {t!r}",
                )
            if self.optimizes_first:
                raise InvalidInputError(
                    "simulator.trusted_designs",
                    "adds space-filling designs: it needs phase='space-filling' and no transfer",
                )
        if self.untrusted_designs is False:  # a space file's "off"
            object.__setattr__(self, "untrusted_designs", None)
        u = self.untrusted_designs
        if u != "auto" and u is not None:
            if isinstance(u, bool) or not isinstance(u, int) or not 1 <= u < self.designs:
                raise InvalidInputError(
                    "simulator.untrusted_designs",
                    f"must be None, 'auto' or an integer from 1 to below designs "
                    f"({self.designs}), got {u!r}",
                )
            if self.optimizes_first:
                raise InvalidInputError(
                    "simulator.untrusted_designs",
                    "drops space-filling designs: it needs phase='space-filling' and no transfer",
                )
            if t is not None:
                raise InvalidInputError(
                    "simulator.untrusted_designs",
                    "give trusted_designs or untrusted_designs, not both",
                )
        tol = self.trust_tolerance
        if (
            isinstance(tol, bool)
            or not isinstance(tol, int | float)
            or not math.isfinite(tol)
            or tol <= 0
        ):
            raise InvalidInputError(
                "simulator.trust_tolerance", f"must be a number > 0, got {tol!r}"
            )
        object.__setattr__(self, "trust_tolerance", float(tol))
        if self.trusted_optimum is False:  # a space file's "off"
            object.__setattr__(self, "trusted_optimum", None)
        opt = self.trusted_optimum
        if opt is not None:
            if isinstance(opt, bool) or not isinstance(opt, int) or opt < 4:
                raise InvalidInputError(
                    "simulator.trusted_optimum",
                    f"must be None or a number of simulated windows >= 4, got {opt!r}",
                )

    @property
    def optimizes_first(self) -> bool:
        """Whether the paper's loop runs in the simulator before the first prototype."""
        return self.transfer or self.phase == "optimize"

    @property
    def kept_untrusted(self) -> int | None:
        """``untrusted_designs`` resolved: how many designs simulated first the simulator
        surface keeps once the first prototypes disagree (None: all of them).

        >>> SimulatorSettings().kept_untrusted, SimulatorSettings(designs=12).kept_untrusted
        (12, None)
        """
        u = self.untrusted_designs
        if u != "auto":
            return u  # type: ignore[return-value]  # an int or None, checked
        dense = (
            not self.optimizes_first
            and self.trusted_designs is None
            and self.designs > UNTRUSTED_DESIGNS
        )
        return UNTRUSTED_DESIGNS if dense else None

    def resolved(self) -> dict[str, Any]:
        """The settings as plain data with ``untrusted_designs`` resolved (what a stored run
        is compared on: ``"auto"`` and the value it stands for are the same settings)."""
        from dataclasses import asdict

        return asdict(self) | {
            "untrusted_designs": self.kept_untrusted,
            "trusted_optimum": self.trusted_optimum if self.searches_optimum else None,
        }

    @property
    def decides_trust(self) -> bool:
        """Whether the first prototypes decide how far the simulator is trusted
        (``trusted_designs`` or ``untrusted_designs`` set)."""
        return self.trusted_designs is not None or self.kept_untrusted is not None

    @property
    def searches_optimum(self) -> bool:
        """Whether the simulator's optimum is searched once trusted (``trusted_optimum``; never
        for ``sim-transfer``, which builds one prototype)."""
        return self.trusted_optimum is not None and not self.transfer


def check_simulator(
    simulator: Any,
    plant_space: Space,
    control_space: Space,
    *,
    whose: str = "the space's",
    bounds: bool = False,
) -> None:
    """Refuse a simulator that is not a plant over the same parameters (names, in order)
    as the rig's (``whose`` names them in the message); with ``bounds``, one whose
    parameter ranges do not cover the rig's as well (a design it could not fly).

    >>> from codesign_bo.plants.toy import FirstOrderToyPlant
    >>> check_simulator(FirstOrderToyPlant(), Space({"a": (0, 1)}), Space({"u": (0, 1)}))
    Traceback (most recent call last):
    ...
    codesign_bo.errors.InvalidInputError: simulator: its plant_space has parameters a, b, the space's a
    """
    if not callable(getattr(simulator, "start", None)):
        raise InvalidInputError(
            "simulator", "must have a start(plant_design) method returning a session"
        )
    for name, mine in (("plant_space", plant_space), ("control_space", control_space)):
        theirs = getattr(simulator, name, None)
        names = tuple(getattr(theirs, "names", ()))
        if names != tuple(mine.names):
            raise InvalidInputError(
                "simulator",
                f"its {name} has parameters {', '.join(names) or '(none)'}, "
                f"{whose} {', '.join(mine.names)}",
            )
        if not bounds:
            continue
        for p in mine.parameters:
            q = theirs[p.name]
            tol = 1e-12 * max(1.0, abs(q.lower), abs(q.upper))
            if p.lower < q.lower - tol or p.upper > q.upper + tol:
                raise InvalidInputError(
                    "simulator",
                    f"{p.name} spans {p.lower:g} to {p.upper:g}, beyond the simulator's "
                    f"{q.lower:g} to {q.upper:g}",
                )


def simulated_designs(space: Space, n: int, seed: int) -> list[dict[str, float]]:
    """The ``n`` space-filling (scrambled Sobol) plant designs simulated first."""
    import torch

    from ..bo.batch import space_filling

    X = space_filling(space.dim, n, seed + 7919, min_distance=1e-6)
    return [space.from_unit(x.numpy()) for x in X.to(torch.float64)]


def window_rows(windows: list[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """A simulated flight's windows as the warm start's ``{"design": control, "cost": J}``
    rows: the successful windows at their cost, and a window that failed (the model crashed:
    slack tether, divergence) at the worst cost of the flight's successful windows, as the
    outer loop's simulator surface enters a design the simulator could not fly.

    Without the failed windows the simulated ``J(theta)`` curve knows nothing where the model
    crashes, so its uncertainty there draws the warm-started rig flight to exactly those
    settings (measured on ``bat-lab``: repeated slack-tether crashes at ``theta_sp`` near 0
    that ended the rig session; ``docs/sim-informed.md``).  A failed window at a setting that
    also flew is left out (one setting, one simulated cost).  No row when nothing flew.

    >>> window_rows([
    ...     {"control": {"u": 0.0}, "cost": float("nan"), "success": False},
    ...     {"control": {"u": 0.5}, "cost": 2.0, "success": True},
    ...     {"control": {"u": 0.9}, "cost": 3.0, "success": True},
    ... ])
    [{'design': {'u': 0.5}, 'cost': 2.0}, {'design': {'u': 0.9}, 'cost': 3.0}, {'design': {'u': 0.0}, 'cost': 3.0}]
    """

    def flew(w: Mapping[str, Any]) -> bool:
        cost = w.get("cost")
        return bool(w.get("success")) and cost is not None and math.isfinite(float(cost))

    rows = [{"design": dict(w["control"]), "cost": float(w["cost"])} for w in windows if flew(w)]
    if not rows:
        return []
    worst = max(r["cost"] for r in rows)
    flown = [r["design"] for r in rows]
    for w in windows:
        if not flew(w) and w.get("control") and dict(w["control"]) not in flown:
            rows.append({"design": dict(w["control"]), "cost": worst})
            flown.append(dict(w["control"]))
    return rows


def evaluate_with_simulator(
    plant: Any,
    simulator: Any,
    plant_design: Mapping[str, float],
    tuner: Any,
    sim_tuner: Any,
    *,
    warm_start: bool = True,
    source_model: str = "ar1",
    warm_epsilon: float | None = None,
) -> dict[str, Any]:
    """Worker task: a simulated flight of the design (as built), then its rig flight,
    warm-started from it; plain data, never raises.

    The result is :func:`~codesign_bo.nested.codesign.evaluate_design`'s for the rig flight,
    with ``source`` ``"rig"``, ``windows_flown``, ``simulated`` (the simulated flight's design,
    ``best_control``, ``best_cost``, window count and wall time, and whether it warm-started the
    rig flight) and ``simulated_evaluation`` (the simulated flight's own result, to be stored).
    """
    from .codesign import evaluate_design

    design = dict(plant_design)
    try:
        built = plant.as_built(design) if callable(getattr(plant, "as_built", None)) else design
    except Exception:  # a plant that cannot say: the design as drawn
        built = design
    sim = evaluate_design(simulator, built, sim_tuner)
    rows = window_rows(sim.get("windows") or [])
    warm = bool(warm_start and rows and hasattr(tuner, "warm_started"))
    rig_tuner = tuner.warm_started(rows, source_model, warm_epsilon) if warm else tuner
    out = evaluate_design(plant, design, rig_tuner)
    out["source"] = "rig"
    out["windows_flown"] = len(out.get("windows") or [])
    out["simulated"] = {
        "design": dict(built),
        "best_control": sim.get("best_control"),
        "best_cost": sim.get("best_cost"),
        "windows": len(sim.get("windows") or []),
        "wall_time_s": sim.get("wall_time_s"),
        "warm_start": warm,
    }
    sim["source"] = "simulator"
    out["simulated_evaluation"] = {"design": dict(built), **sim}
    return out


def relative_gap(rig: float | None, simulated: float | None) -> float | None:
    """``|J_rig - J_sim| / |J_sim|``, or None where either did not fly (or is not finite).

    >>> relative_gap(10.5, 10.0), relative_gap(None, 10.0), relative_gap(0.0, 0.0)
    (0.05, None, 0.0)
    """
    if rig is None or simulated is None or not (math.isfinite(rig) and math.isfinite(simulated)):
        return None
    diff = abs(rig - simulated)
    if simulated == 0:
        return 0.0 if diff == 0 else math.inf
    return diff / abs(simulated)


def simulator_agrees(pairs: Sequence[tuple[float | None, float | None]], tolerance: float) -> bool:
    """Whether the first prototypes agree with their simulated flights: ``pairs`` holds each
    one's ``(rig cost, simulated flight's cost)``, ``None`` where it did not fly (on the rig
    or in the simulator); each must have flown in both and its :func:`relative_gap` be within
    ``tolerance``.  No prototype: no agreement.

    >>> simulator_agrees([(10.5, 10.0)], 0.08), simulator_agrees([(10.5, 10.0), (12.0, 10.0)], 0.08)
    (True, False)
    >>> simulator_agrees([(10.5, None)], 0.08), simulator_agrees([], 0.08)
    (False, False)
    """
    gaps = [relative_gap(rig, sim) for rig, sim in pairs]
    return bool(gaps) and all(g is not None and g <= tolerance for g in gaps)


def trusts_simulator(prototypes: list[Any], tolerance: float) -> bool:
    """Whether the first iteration's ``prototypes`` (stored evaluations of a co-design run,
    each with its simulated flight in ``result["simulated"]``) say the simulator can be
    trusted (:func:`simulator_agrees`).

    >>> from types import SimpleNamespace as P
    >>> ok = P(state=P(value="complete"), cost=10.5, result={"simulated": {"best_cost": 10.0}})
    >>> far = P(state=P(value="complete"), cost=12.0, result={"simulated": {"best_cost": 10.0}})
    >>> trusts_simulator([ok], 0.08), trusts_simulator([ok, far], 0.08), trusts_simulator([], 0.08)
    (True, False, False)
    """
    pairs = []
    for e in prototypes:
        sim = (e.result or {}).get("simulated") if isinstance(e.result, dict) else None
        sim_cost = sim.get("best_cost") if isinstance(sim, Mapping) else None
        rig = e.cost if e.state.value == "complete" else None
        pairs.append((rig, sim_cost))
    return simulator_agrees(pairs, tolerance)


class SimulatorBooks:
    """The simulated evaluations of one co-design run, in two store runs beside it.

    ``<name>/simulator`` holds the simulated designs before the first prototype (batch 0, or,
    for ``sim-transfer``, the whole simulated co-design run), ``<name>/simulator-flights`` one
    simulated flight per prototype (its batch diagnostics name the prototype's id).
    """

    def __init__(self, store: Any, name: str) -> None:
        self.store = store
        self.phase_name = f"{name}/simulator"
        self.flights_name = f"{name}/simulator-flights"

    @classmethod
    def open(
        cls, store: Any, name: str, config: Mapping[str, Any], *, phase: bool
    ) -> SimulatorBooks:
        """The books of run ``name`` (created when new; ``phase``: create the phase run too,
        which ``sim-transfer``'s simulated co-design creates itself)."""
        books = cls(store, name)
        meta = {"source": "simulator", "of": name, "simulator": config.get("simulator")}
        names = [books.flights_name] + ([books.phase_name] if phase else [])
        for run in names:
            if store.find_run(run) is None:
                store.create_run(run, meta)
        return books

    # ------------------------------------------------------------ writing
    def phase_todo(self, designs: Any) -> list[Any]:
        """The simulated designs still to evaluate (``designs()`` gives them the first time)."""
        run = self.store.find_run(self.phase_name).id
        if not self.store.batches(run):
            chosen = designs()
            self.store.add_batch(run, 0, chosen, diagnostics={"iteration": 0, "kind": "simulated"})
        return self._pending(run, 0)

    def _pending(self, run: int, iteration: int) -> list[Any]:
        """The phase run's designs of batch ``iteration`` still to evaluate (a kill's running
        ones again pending)."""
        self.store.requeue_running(run)
        return [
            e for e in self.store.evaluations(run, state=["pending"]) if e.iteration == iteration
        ]

    def trusted_todo(self, designs: Any) -> list[Any]:
        """The designs added once the simulator is trusted still to evaluate (``designs()``
        gives them the first time; they are the phase run's batch 1)."""
        run = self.store.find_run(self.phase_name).id
        if len(self.store.batches(run)) < 2:
            chosen = designs()
            diagnostics = {"iteration": 1, "kind": "simulated-trusted"}
            self.store.add_batch(run, 1, chosen, diagnostics=diagnostics)
        return self._pending(run, 1)

    def trusted(self) -> bool:
        """Whether designs were added once the simulator was trusted."""
        run = self.store.find_run(self.phase_name)
        return run is not None and len(self.store.batches(run.id)) >= 2

    def _finish(self, evaluation_id: int, out: Mapping[str, Any]) -> None:
        summary = {k: v for k, v in out.items() if k not in ("windows", "design")}
        summary["source"] = "simulator"
        cost = out.get("best_cost")
        if out.get("success") and cost is not None and math.isfinite(cost):
            self.store.complete(
                evaluation_id,
                cost,
                control_best=out.get("best_control"),
                result=summary,
                wall_time_s=out.get("wall_time_s"),
                windows=Window.list_from_trace(out),
            )
        else:
            self.store.fail(
                evaluation_id,
                out.get("message") or "simulation failed",
                result=summary,
                wall_time_s=out.get("wall_time_s"),
                windows=Window.list_from_trace(out),
            )

    def record_phase(self, evaluation_id: int, out: Mapping[str, Any]) -> None:
        """The outcome of one simulated design of the phase."""
        self.store.mark_running(evaluation_id)
        self._finish(evaluation_id, out)

    def record_flight(self, prototype_id: int, out: Mapping[str, Any]) -> None:
        """The simulated flight of prototype ``prototype_id`` (its design as built)."""
        run = self.store.find_run(self.flights_name).id
        it = self.store.next_iteration(run)
        (eid,) = self.store.add_batch(
            run,
            it,
            [dict(out["design"])],
            diagnostics={"iteration": it, "kind": "simulated-flight", "prototype": prototype_id},
        )
        self.store.mark_running(eid)
        self._finish(eid, out)

    # ------------------------------------------------------------ reading
    def _evaluations(self) -> list[Any]:
        out = []
        for name in (self.phase_name, self.flights_name):
            run = self.store.find_run(name)
            if run is not None:
                out.extend(self.store.evaluations(run.id))
        return out

    def rows(self, keep: int | None = None) -> list[dict[str, Any]]:
        """Every finished simulated evaluation as ``{"design", "cost"}`` (the outer loop's
        simulator source): a design the simulator could not fly (unstable, slack tether)
        at the worst simulated cost, so the simulator surface falls away where the model
        says a prototype will not fly (the rig's correction ``delta`` learns where that
        differs).  ``keep``: only the first ``keep`` designs simulated first (the simulated
        flights all)."""
        evals = self._evaluations()
        if keep is not None:
            phase = self.store.find_run(self.phase_name)
            ids = [e.id for e in self.store.evaluations(phase.id)] if phase is not None else []
            dropped = set(ids[keep:])
            evals = [e for e in evals if e.id not in dropped]
        done = [e for e in evals if e.state.value == "complete"]
        if not done:
            return []
        worst = max(float(e.cost) for e in done)
        return [
            {
                "design": dict(e.design),
                "cost": float(e.cost) if e.state.value == "complete" else worst,
            }
            for e in evals
            if e.state.value in ("complete", "failed")
        ]

    def best(self) -> dict[str, float] | None:
        """The simulated evaluation of the lowest cost as one point over design and setting
        (its design and the setting its flight chose; None: none flew)."""
        done = [
            e
            for e in self._evaluations()
            if e.state.value == "complete" and e.control_best and e.cost is not None
        ]
        if not done:
            return None
        e = min(done, key=lambda e: (e.cost, e.id))
        return {**dict(e.design), **dict(e.control_best)}

    def optimizer_settings(self, strategy: Any, keep: int | None = None) -> dict[str, Any]:
        """The outer optimizer's ``simulated`` (``keep``: see :meth:`rows`), ``source_model``
        and ``best_on`` settings."""
        sim = strategy.simulator
        out = {"simulated": self.rows(keep), "source_model": sim.model}
        if sim.best_on != "rig":
            out["best_on"] = sim.best_on
        return out

    def summary(self) -> dict[str, Any]:
        """How many simulated evaluations there are, and their compute time."""
        phase = self.store.find_run(self.phase_name)
        flights = self.store.find_run(self.flights_name)
        n_phase = len(self.store.evaluations(phase.id)) if phase is not None else 0
        n_flights = len(self.store.evaluations(flights.id)) if flights is not None else 0
        wall = sum(e.wall_time_s or 0.0 for e in self._evaluations())
        return {"designs": n_phase, "flights": n_flights, "wall_time_s": wall}
