"""Co-design strategies: one place mapping a name to (outer optimizer, inner tuner, space split).

:class:`~codesign_bo.nested.codesign.NestedCoDesign` runs every strategy through the same loop,
plant protocol and store; a strategy only decides

* the **outer optimizer** over the outer space: :class:`~codesign_bo.bo.optimizer.
  BatchBayesianOptimizer` with one of the engine's batch rules, or the G-optimal design of
  experiments of the paper's baseline (:class:`~codesign_bo.bo.doe.GOptimalDesign`);
* the **inner tuner** that turns one plant design into a cost: online BO over the windows of the
  session (:class:`~codesign_bo.nested.inner.OnlineTuner`, the paper's inner loop), extremum
  seeking (:class:`~codesign_bo.nested.extremum.ExtremumSeekingTuner`, the baseline's), or one
  window at a control setting chosen by the outer optimizer
  (:class:`~codesign_bo.nested.extremum.FixedControlTuner`);
* the **space split**: nested strategies search the plant space outside and the control space
  inside; the joint one searches plant x control outside, and each evaluation is one experiment.

========================  ===============================================  =================
name                      outer optimizer                                  inner tuner
========================  ===============================================  =================
``local-penalization``    BO, local penalization (the paper, Algorithm 3)  online BO
``qlognei``               BO, sequential greedy qLogNoisyEI (BoTorch)      online BO
``thompson``              BO, Thompson sampling                            online BO
``random``                random search (uniform designs)                  online BO
``doe-es``                G-optimal DoE, shrinking box ([joe-ifac2017])    extremum seeking
``joint-qlognei``         BO over plant x control, qLogNoisyEI             one fixed window
========================  ===============================================  =================

Two more need a simulator beside the rig (``NestedCoDesign(rig, simulator=model)``,
:mod:`~codesign_bo.nested.simulation`), :data:`SIM_STRATEGY_NAMES`:

========================  ===============================================  =================
``sim-informed``          BO on the rig's multi-source posterior, local    online BO, warm-
                          penalization, after simulated designs            started
``sim-transfer``          local penalization in the simulator alone, then  online BO, warm-
                          one prototype of its best design                 started
========================  ===============================================  =================

>>> s = get_strategy("joint-qlognei")
>>> from codesign_bo import Space
>>> outer = s.outer_space(Space({"k": (1.0, 2.0)}), Space({"g": (0.0, 1.0)}))
>>> outer.names
('k', 'g')
>>> s.split({"k": 1.5, "g": 0.2}, Space({"k": (1.0, 2.0)}), Space({"g": (0.0, 1.0)}))
({'k': 1.5}, {'g': 0.2})
>>> get_strategy("annealing")
Traceback (most recent call last):
...
codesign_bo.errors.InvalidInputError: strategy: unknown 'annealing'; choose one of local-penalization, doe-es, qlognei, thompson, joint-qlognei, random, sim-informed, sim-transfer
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from types import MappingProxyType
from typing import Any

from ..errors import InvalidInputError
from ..space import Space
from .extremum import ExtremumSeekingSettings, ExtremumSeekingTuner, FixedControlTuner
from .simulation import SimulatorSettings
from .windows import WindowSchedule

__all__ = ["SIM_STRATEGY_NAMES", "STRATEGIES", "STRATEGY_NAMES", "Strategy", "get_strategy"]

#: The strategies, in the order reports list them.
STRATEGY_NAMES = ("local-penalization", "doe-es", "qlognei", "thompson", "joint-qlognei", "random")
#: The settings of doe-es's outer loop a strategy may set (``get_strategy(..., doe=)``).
DOE_SETTINGS = ("gamma", "levels", "min_box_fraction", "n_starts")
#: The strategies that need a simulator beside the plant (the rig).
SIM_STRATEGY_NAMES = ("sim-informed", "sim-transfer")


@dataclass(frozen=True)
class Strategy:
    """What a strategy is made of; see the module docstring's table."""

    name: str
    outer: str  # "bo" or "doe"
    batch_rule: str | None
    inner: str  # "bo", "es" or "fixed"
    joint: bool = False
    extremum_seeking: ExtremumSeekingSettings | None = None
    #: how the simulator is used (None: a lab-only strategy)
    simulator: SimulatorSettings | None = None
    #: settings of the G-optimal outer loop other than its defaults (``doe-es``:
    #: ``gamma``, ``levels``, ``min_box_fraction``, ``n_starts`` of
    #: :class:`~codesign_bo.bo.doe.GOptimalDesign`), as sorted (name, value) pairs
    doe: tuple[tuple[str, Any], ...] = ()

    def config(self) -> dict[str, Any]:
        out = asdict(self)
        if out["simulator"] is None:  # lab-only strategies' configs stay as they were
            del out["simulator"]
        else:  # stored as what it does: untrusted_designs "auto" resolved
            out["simulator"] = self.simulator.resolved()
        if not self.doe:
            del out["doe"]
        else:
            out["doe"] = dict(self.doe)
        return out

    # ------------------------------------------------------------ spaces
    def outer_space(self, plant_space: Space, control_space: Space) -> Space:
        """The space the outer optimizer searches."""
        if not self.joint:
            return plant_space
        return Space([*plant_space.parameters, *control_space.parameters])

    def split(
        self, design: Mapping[str, float], plant_space: Space, control_space: Space
    ) -> tuple[dict[str, float], dict[str, float] | None]:
        """An outer design as (plant design, fixed control setting or None)."""
        plant = {k: float(design[k]) for k in plant_space.names}
        if not self.joint:
            return plant, None
        return plant, {k: float(design[k]) for k in control_space.names}

    # ------------------------------------------------------------ outer
    @property
    def optimizer_class(self) -> type:
        if self.outer == "doe":
            from ..bo.doe import GOptimalDesign

            return GOptimalDesign
        from ..bo.optimizer import BatchBayesianOptimizer

        return BatchBayesianOptimizer

    def optimizer_settings(self, settings: Mapping[str, Any]) -> dict[str, Any]:
        """The loop's settings plus what this strategy adds (the batch rule)."""
        out = dict(settings)
        if self.outer == "bo" and self.batch_rule != "local-penalization":
            out["batch_rule"] = self.batch_rule
        if self.outer == "doe":
            out.update(dict(self.doe))
        return out

    def make_optimizer(self, space: Space, settings: Mapping[str, Any]) -> Any:
        """A new outer optimizer over ``space``."""
        return self.optimizer_class(space, **self.optimizer_settings(settings))

    # ------------------------------------------------------------ inner
    def tuner(
        self,
        control_space: Space,
        schedule: WindowSchedule,
        control: Mapping[str, float] | None,
        **settings: Any,
    ) -> Any:
        """The inner tuner of one evaluation, for the strategies whose inner loop is not the
        paper's online BO (that one is :func:`~codesign_bo.nested.codesign.inner_tuner`);
        ``settings``: ``max_restarts``."""
        if self.inner == "fixed":
            if control is None:
                raise InvalidInputError("strategy", f"{self.name!r} needs a control setting")
            return FixedControlTuner(schedule, control)
        if self.inner == "es":
            return ExtremumSeekingTuner(
                control_space,
                schedule,
                self.extremum_seeking,
                max_restarts=settings.get("max_restarts", 0),
            )
        raise InvalidInputError(
            "strategy", f"{self.name!r} tunes online by BO: use codesign.inner_tuner"
        )


_STRATEGIES = {
    "local-penalization": Strategy("local-penalization", "bo", "local-penalization", "bo"),
    "doe-es": Strategy(
        "doe-es", "doe", None, "es", extremum_seeking=ExtremumSeekingSettings.for_bat()
    ),
    "qlognei": Strategy("qlognei", "bo", "qlognei", "bo"),
    "thompson": Strategy("thompson", "bo", "thompson", "bo"),
    "joint-qlognei": Strategy("joint-qlognei", "bo", "qlognei", "fixed", joint=True),
    "random": Strategy("random", "bo", "random", "bo"),
    "sim-informed": Strategy(
        "sim-informed", "bo", "local-penalization", "bo", simulator=SimulatorSettings()
    ),
    "sim-transfer": Strategy(
        "sim-transfer",
        "bo",
        "local-penalization",
        "bo",
        # its one prototype's warm start as measured (docs/sim-informed.md); that one rig
        # flight is all it has, so it is tuned to the study's own inner tolerance.  It runs
        # the paper's loop in the simulator, so ``designs`` is unused: 12 as its runs were
        # stored before the default became 48 (a stored run resumes on equal settings)
        simulator=SimulatorSettings(
            designs=12, model="prior-mean", transfer=True, warm_epsilon=None
        ),
    ),
}

#: The strategy table above, by name, in the order of :data:`STRATEGY_NAMES` (read-only).
STRATEGIES: Mapping[str, Strategy] = MappingProxyType(
    {name: _STRATEGIES[name] for name in STRATEGY_NAMES}
)


def get_strategy(
    name: str | Strategy,
    *,
    extremum_seeking: ExtremumSeekingSettings | None = None,
    simulator: SimulatorSettings | None = None,
    doe: Mapping[str, Any] | None = None,
) -> Strategy:
    """The strategy called ``name`` (``extremum_seeking`` replaces doe-es's settings,
    ``simulator`` the simulator settings of a strategy that uses one, ``doe`` settings of
    doe-es's G-optimal outer loop: ``gamma``, ``levels``, ``min_box_fraction``, ``n_starts``).

    >>> get_strategy("doe-es", doe={"gamma": 0.3}).optimizer_settings({"seed": 0})
    {'seed': 0, 'gamma': 0.3}
    >>> get_strategy("doe-es", doe={"shrink": 0.3})
    Traceback (most recent call last):
    ...
    codesign_bo.errors.InvalidInputError: doe.shrink: unknown; known: gamma, levels, min_box_fraction, n_starts
    """
    if isinstance(name, Strategy):
        s = name
    elif name in _STRATEGIES:
        s = _STRATEGIES[name]
    else:
        raise InvalidInputError(
            "strategy",
            f"unknown {name!r}; choose one of {', '.join(STRATEGY_NAMES + SIM_STRATEGY_NAMES)}",
        )
    if extremum_seeking is not None and s.inner == "es":
        s = replace(s, extremum_seeking=extremum_seeking)
    if simulator is not None and s.simulator is not None:
        s = replace(s, simulator=replace(simulator, transfer=s.simulator.transfer))
    if doe:
        if s.outer != "doe":
            raise InvalidInputError("doe", f"{s.name!r} has no G-optimal outer loop")
        for key in doe:
            if key not in DOE_SETTINGS:
                raise InvalidInputError(f"doe.{key}", f"unknown; known: {', '.join(DOE_SETTINGS)}")
        s = replace(s, doe=tuple(sorted((dict(s.doe) | dict(doe)).items())))
    return s
