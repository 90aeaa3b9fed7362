"""The settings of a co-design run: one frozen object, its defaults and its checks written once.

:class:`CoDesignSettings` holds what defines a run of Algorithm 1: the plant and control spaces,
the batch size ``n_b`` and the initial designs, the outer and inner convergence rules (Eq. 24
and budgets), the window schedule (Fig. 3; the experiment's length ``experiment_s`` is
T_exp of Table 4), how failed evaluations are handled, the inner loop's restarts, the seed and
the economic parameters of Table 4 (Eq. 46 to 50).  Everything that runs or stores a co-design
is built from it: :class:`~codesign_bo.nested.codesign.NestedCoDesign` (its keyword arguments
are a convenience that builds one), a campaign's space file
(:class:`~codesign_bo.campaign.spec.CampaignSpec` reads the TOML layout of :meth:`from_mapping`),
the reproduction's studies (:class:`~codesign_bo.reproduce.study.StudySettings`) and the
benchmark's problems (:class:`~codesign_bo.benchmark.problems.Problem`).

Settings are apart from learned state, as in scikit-learn: an object built from them (the outer
optimizer, :meth:`CoDesignSettings.optimizer_settings`; an inner tuner,
:meth:`CoDesignSettings.inner_tuner`) learns; the settings never change.

>>> from codesign_bo import Space
>>> s = CoDesignSettings(Space({"a": (0.0, 1.0)}), Space({"u": (0.0, 1.0)}), batch_size=3)
>>> s.convergence.epsilon, s.schedule.experiment_s, s.cost_parameters.t_exp_s
(0.01, 1200.0, 1200.0)
>>> CoDesignSettings(batch_size=0)
Traceback (most recent call last):
...
codesign_bo.errors.InvalidInputError: batch_size: must be an integer >= 1, got 0

The space file has the layout of :meth:`~CoDesignSettings.to_mapping`: each setting has one
key there (``batch_size``, ``inner.max_restarts``, ``windows``, ...).  The experiment's length is
given once: ``windows.experiment_s``; the economics' ``t_exp_s`` is derived from it (or, given
alone, gives it), and the two are refused when they disagree.

Adding a setting is a change in one place: a field of :class:`CoDesignSettings` made with
:func:`setting` (its default, its key in the space file and its check).  The constructor,
:meth:`~CoDesignSettings.from_mapping` (the space file), :meth:`~CoDesignSettings.to_mapping`
and :meth:`~CoDesignSettings.config` (what a resumed run must match; a stored run made before
the setting existed resumes when the new setting has its default) all follow the fields; then
pass it on where it is used (for example :meth:`~CoDesignSettings.inner_tuner`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from typing import Any

from .bo.optimizer import FAILURE_POLICIES, MAX_BATCH_SIZE
from .bo.stopping import INNER_CONVERGENCE, OUTER_CONVERGENCE, ConvergenceRule
from .economics import CostParameters
from .errors import InvalidInputError
from .nested.inner import inner_tuner
from .nested.windows import T_EXP_S, WindowSchedule
from .space import Parameter, Space

__all__ = [
    "CoDesignSettings",
    "INNER_CONVERGENCE",
    "OUTER_CONVERGENCE",
    "SCHEDULE",
    "differences",
    "printable",
    "setting",
]

#: The default windows (Fig. 3 on the BAT): 20 s settling, 40 s performance, T_exp = 1200 s.
SCHEDULE = WindowSchedule(settle_s=20.0, perform_s=40.0, experiment_s=T_EXP_S)

_RULE_KEYS = ("epsilon", "n", "relative", "max_iterations", "min_iterations")
_WINDOW_KEYS = ("settle_s", "perform_s", "compute_s", "experiment_s")
_PARAM_KEYS = ("lower", "upper", "unit", "description")


def printable(text: str) -> str:
    """``text`` as it can appear inside a one-line message: as is when it is printable, else
    its repr (a key holding a newline or U+0085 must not break the ``error:`` line).

    >>> printable("outer"), printable("a\\nb") == repr("a\\nb")
    ('outer', True)
    """
    return text if text.isprintable() else repr(text)


# ---------------------------------------------------------------------- checks
# Each takes the value (a Python object, or plain data from a space file), the name to report
# and the setting's default, and returns the checked value or raises InvalidInputError.


def _integer(lo: int, hi: int | None = None, *, optional: bool = False) -> Callable[..., Any]:
    def check(value: Any, name: str, default: Any) -> int | None:
        if optional and value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int) or value < lo:
            what = "None or an integer" if optional else "an integer"
            raise InvalidInputError(name, f"must be {what} >= {lo}, got {value!r}")
        if hi is not None and value > hi:
            raise InvalidInputError(name, f"{value} is more than the limit of {hi}")
        return int(value)

    return check


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidInputError(name, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise InvalidInputError(name, f"must be finite, got {value!r}")
    return float(value)


def _optional_number(value: Any, name: str, default: Any) -> float | None:
    if value is None:
        return None
    try:
        return _number(name, value)
    except InvalidInputError:
        raise InvalidInputError(name, f"must be None or a finite number, got {value!r}") from None


def _boolean(value: Any, name: str, default: Any) -> bool:
    if not isinstance(value, bool):
        raise InvalidInputError(name, f"must be true or false, got {value!r}")
    return value


def _choice(options: tuple[str, ...]) -> Callable[..., Any]:
    def check(value: Any, name: str, default: Any) -> str:
        if value not in options:
            raise InvalidInputError(name, f"must be one of {', '.join(options)}, got {value!r}")
        return str(value)

    return check


def _table(value: Any, name: str, allowed: tuple[str, ...] | None) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise InvalidInputError(name, f"must be a table, got {value!r}")
    if allowed is not None:
        unknown = sorted(set(value) - set(allowed))
        if unknown:
            raise InvalidInputError(
                f"{name}.{printable(unknown[0])}", f"unknown key; known: {', '.join(allowed)}"
            )
    return dict(value)


def _space(value: Any, name: str, default: Any) -> Space | None:
    if value is None or isinstance(value, Space):
        return value
    params = _table(value, name, None)
    if not params:
        raise InvalidInputError(
            name, "needs at least one parameter, e.g. [" + name + ".x] lower/upper"
        )
    out = []
    for pname, spec in params.items():
        key = f"{name}.{printable(pname)}"
        if not isinstance(spec, Mapping):
            raise InvalidInputError(key, "must be a table with lower, upper (unit, description)")
        spec = _table(spec, key, _PARAM_KEYS)
        for b in ("lower", "upper"):
            if b not in spec:
                raise InvalidInputError(f"{key}.{b}", "missing")
        lo = _number(f"{key}.lower", spec["lower"])
        hi = _number(f"{key}.upper", spec["upper"])
        if not lo < hi:
            raise InvalidInputError(key, f"lower {lo!r} must be below upper {hi!r}")
        for t in ("unit", "description"):
            if not isinstance(spec.get(t, ""), str):
                raise InvalidInputError(f"{key}.{t}", f"must be a string, got {spec[t]!r}")
        out.append(Parameter(pname, lo, hi, spec.get("unit", ""), spec.get("description", "")))
    return Space(out)


def _dump_space(sp: Space | None) -> Any:
    if sp is None:
        return None
    return {
        p.name: {"lower": p.lower, "upper": p.upper, "unit": p.unit, "description": p.description}
        for p in sp.parameters
    }


def _rule(value: Any, name: str, default: ConvergenceRule) -> ConvergenceRule:
    if isinstance(value, ConvergenceRule):
        return value
    given = _table(value, name, _RULE_KEYS)
    kw = asdict(default)
    for k, v in given.items():
        key = f"{name}.{k}"
        if k == "epsilon":
            kw[k] = _number(key, v)
            if kw[k] <= 0:
                raise InvalidInputError(key, f"must be positive, got {v!r}")
        elif k == "relative":
            if not isinstance(v, bool):
                raise InvalidInputError(key, f"must be true or false, got {v!r}")
            kw[k] = v
        else:
            kw[k] = _integer(0 if k == "min_iterations" else 1)(v, key, None)
    return ConvergenceRule(**kw)


def _dump_rule(r: ConvergenceRule) -> dict[str, Any]:
    d = asdict(r)
    d.pop("max_evaluations")
    return {k: v for k, v in d.items() if v is not None}


def _schedule(value: Any, name: str, default: WindowSchedule) -> WindowSchedule:
    if isinstance(value, WindowSchedule):
        return value
    win = _table(value, name, _WINDOW_KEYS)
    for k in ("settle_s", "perform_s"):
        if k not in win:
            raise InvalidInputError(f"{name}.{k}", "missing (seconds)")
    kw = {k: _number(f"{name}.{k}", v) for k, v in win.items()}
    try:
        return WindowSchedule(**kw)
    except InvalidInputError as exc:
        raise InvalidInputError(f"{name}.{exc.field}", exc.problem) from None


def _dump_schedule(s: WindowSchedule) -> dict[str, Any]:
    out = {"settle_s": s.settle_s, "perform_s": s.perform_s, "experiment_s": s.experiment_s}
    if s.compute_s:
        out["compute_s"] = s.compute_s
    return out


def _economics(value: Any, name: str, default: Any) -> CostParameters | None:
    if value is None or isinstance(value, CostParameters):
        return value
    table = _table(value, name, tuple(f.name for f in fields(CostParameters)))
    try:
        return CostParameters(**table)
    except InvalidInputError as exc:
        raise InvalidInputError(f"{name}.{exc.field}", exc.problem) from None


def _dump_economics(value: Any, settings: Any) -> dict[str, Any]:
    # t_exp_s is the windows' experiment_s (the one length): the file holds it there only
    return {k: v for k, v in settings.cost_parameters.to_dict().items() if k != "t_exp_s"}


def setting(
    default: Any,
    key: str,
    check: Callable[[Any, str, Any], Any],
    *,
    dump: Callable[[Any], Any] | None = None,
    keys: tuple[str, ...] | None = None,
    identity: bool = True,
) -> Any:
    """A field of :class:`CoDesignSettings`.

    ``default`` (a frozen value), ``key`` (where the space file holds it: ``"batch_size"``, or
    ``"inner.max_restarts"`` inside the ``[inner]`` table), ``check(value, name, default)``
    (returns the checked value from a Python value or the space file's plain data, or raises
    :class:`~codesign_bo.errors.InvalidInputError` naming ``name``), ``dump(value, settings)``
    (the value as plain data for the space file; default: as is), ``keys`` (for a table: the keys it takes,
    for the unknown-key message) and ``identity`` (part of what a resumed run must match; False
    for settings that change no result, such as the economics).
    """
    meta = {"key": key, "check": check, "dump": dump, "keys": keys, "identity": identity}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class CoDesignSettings:
    """What defines a co-design run (see the module docstring); frozen, checked on creation.

    Parameters
    ----------
    plant_space, control_space:
        The plant parameters (outer loop) and the control parameters (inner loop); None: the
        plant's own (:meth:`with_spaces`).
    batch_size:
        Plant designs per outer iteration (the paper's ``n_b``: 1, 3 or 4), at most
        :data:`~codesign_bo.bo.optimizer.MAX_BATCH_SIZE`.
    n_initial:
        Space-filling designs of the first batch (Algorithm 2, line 2).
    seed:
        Fixes every random choice of the run (outer batches and every inner loop).
    failures, failure_cost:
        What a failed evaluation (no window of its inner loop ran) teaches the outer GP:
        ``"exclude"`` (default) leaves it out, ``"worst"`` gives it the worst cost observed,
        ``"feasibility"`` weights EI by a GP classifier of success; a number ``failure_cost``
        tells it with that fixed cost instead.
    convergence, inner_convergence:
        Eq. 24 and budgets of the outer and inner loops (:data:`OUTER_CONVERGENCE`,
        :data:`INNER_CONVERGENCE`).
    schedule:
        The inner loop's windows and the experiment's length (:data:`SCHEDULE`).
    max_windows:
        At most this many windows per experiment (None: as many as fit).
    max_restarts:
        Fresh sessions the inner loop may start for the same design after a crash (0: the
        inner loop ends at the first crash).
    noise_aware:
        For a noisy rig (each window's cost a sample): the inner loop's GP learns the noise and
        reports the best setting by posterior mean with its standard error; the outer GP takes
        each design's estimate with its variance; both loops' best and Eq. 24 are by posterior
        mean (:class:`~codesign_bo.bo.optimizer.BatchBayesianOptimizer`, ``noise_aware``).
        :class:`~codesign_bo.nested.codesign.NestedCoDesign` turns it on by default for a plant
        whose ``noisy`` attribute is true (``bat-lab``).
    confirm_window:
        The inner loop's last window flies the chosen setting once more (as extremum seeking
        confirms its estimate); on by default with ``noise_aware`` for a noisy plant.
    economics:
        Table 4's prices and times; None (default): Table 4 with ``t_exp_s`` the schedule's
        ``experiment_s``; a ``t_exp_s`` other than the experiment's length is refused.
        :attr:`cost_parameters` is the one in force.
    """

    plant_space: Space | None = setting(None, "plant", _space, dump=lambda v, s: _dump_space(v))
    control_space: Space | None = setting(None, "control", _space, dump=lambda v, s: _dump_space(v))
    batch_size: int = setting(1, "batch_size", _integer(1, MAX_BATCH_SIZE))
    n_initial: int = setting(2, "n_initial", _integer(1, MAX_BATCH_SIZE))
    seed: int = setting(0, "seed", _integer(0))
    failures: str = setting("exclude", "failures", _choice(FAILURE_POLICIES))
    failure_cost: float | None = setting(None, "failure_cost", _optional_number)
    convergence: ConvergenceRule = setting(
        OUTER_CONVERGENCE, "outer", _rule, dump=lambda v, s: _dump_rule(v), keys=_RULE_KEYS
    )
    inner_convergence: ConvergenceRule = setting(
        INNER_CONVERGENCE, "inner", _rule, dump=lambda v, s: _dump_rule(v), keys=_RULE_KEYS
    )
    schedule: WindowSchedule = setting(
        SCHEDULE, "windows", _schedule, dump=lambda v, s: _dump_schedule(v), keys=_WINDOW_KEYS
    )
    max_windows: int | None = setting(None, "inner.max_windows", _integer(1, optional=True))
    max_restarts: int = setting(0, "inner.max_restarts", _integer(0))
    noise_aware: bool = setting(False, "noise_aware", _boolean)
    confirm_window: bool = setting(False, "inner.confirm_window", _boolean)
    economics: CostParameters | None = setting(
        None,
        "economics",
        _economics,
        dump=_dump_economics,
        keys=tuple(f.name for f in fields(CostParameters)),
        identity=False,
    )

    def __post_init__(self) -> None:
        for f in fields(self):
            value = f.metadata["check"](getattr(self, f.name), f.name, f.default)
            object.__setattr__(self, f.name, value)
        t_exp = self.schedule.experiment_s
        if self.economics is not None and not math.isclose(
            self.economics.t_exp_s, t_exp, rel_tol=1e-12
        ):
            raise InvalidInputError(
                "economics.t_exp_s",
                f"{self.economics.t_exp_s:g} s disagrees with the experiment's length "
                f"windows.experiment_s = {t_exp:g} s (give the length once, in the windows)",
            )

    # ------------------------------------------------------------------ reading
    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, where: str = "space file") -> Any:
        """Build from the space file's layout (parsed TOML, or a stored campaign's config);
        every key is checked and a mistake names ``where`` and the key.

        >>> s = CoDesignSettings.from_mapping({"plant": {"a": {"lower": 0, "upper": 1}},
        ...     "windows": {"settle_s": 5, "perform_s": 5, "experiment_s": 100}})
        >>> s.cost_parameters.t_exp_s, s.inner_convergence.epsilon
        (100.0, 0.001)
        >>> CoDesignSettings.from_mapping({"windows": {"settle_s": 5, "perform_s": 5,
        ...     "experiment_s": 100}, "economics": {"t_exp_s": 1200}}, where="s.toml")
        Traceback (most recent call last):
        ...
        codesign_bo.errors.InvalidInputError: s.toml: economics.t_exp_s: 1200 s disagrees with the experiment's length windows.experiment_s = 100 s (give the length once, in the windows)
        """

        def err(exc: InvalidInputError) -> InvalidInputError:
            return InvalidInputError(f"{printable(where)}: {exc.field}", exc.problem)

        if not isinstance(data, Mapping):
            raise err(InvalidInputError("settings", f"must be a table, got {data!r}"))
        fs = [f for f in fields(cls) if f.init]
        top = [f.metadata["key"] for f in fs if "." not in f.metadata["key"]]
        sub: dict[str, list[str]] = {}
        for f in fs:
            head, _, tail = f.metadata["key"].partition(".")
            if tail:
                sub.setdefault(head, []).append(tail)
        known = list(dict.fromkeys([*top, *sub]))
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise err(
                InvalidInputError(printable(unknown[0]), f"unknown key; known: {', '.join(known)}")
            )
        kw: dict[str, Any] = {}
        try:
            for f in fs:  # a table shared by several settings: the union of their keys
                head = f.metadata["key"]
                if head in sub and f.metadata["keys"] is not None and head in data:
                    _table(data[head], head, (*f.metadata["keys"], *sub[head]))
            for f in fs:
                head, _, tail = f.metadata["key"].partition(".")
                if head not in data:
                    continue
                value = data[head]
                if tail:
                    table = _table(value, head, None)
                    if tail not in table:
                        continue
                    value = table[tail]
                elif head in sub:  # a table shared with dotted settings: this one's keys
                    value = {
                        k: v for k, v in _table(value, head, None).items() if k not in sub[head]
                    }
                kw[f.name] = f.metadata["check"](value, f.metadata["key"], f.default)
            _derive_experiment_length(kw, data)
            return cls(**kw)
        except InvalidInputError as exc:
            if exc.field.startswith(f"{printable(where)}: "):
                raise
            raise err(exc) from None

    def to_mapping(self) -> dict[str, Any]:
        """The settings in the space file's layout, as plain data (a campaign stores it)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            dump = f.metadata["dump"]
            value = dump(value, self) if dump is not None else value
            if value is None:  # TOML has no null: an absent key is the default
                continue
            head, _, tail = f.metadata["key"].partition(".")
            if tail:
                out.setdefault(head, {})[tail] = value
            else:
                out[head] = value | out.get(head, {}) if isinstance(value, dict) else value
        return out

    def config(self) -> dict[str, Any]:
        """What identifies a run made with these settings, as JSON-able data (by field name;
        a resumed run must have the same)."""
        return {
            f.name: _jsonable(getattr(self, f.name)) for f in fields(self) if f.metadata["identity"]
        }

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """:meth:`config` with every setting at its default (spaces excluded): a stored run
        made before a setting existed matches when the setting is at its default."""
        out = cls().config()
        for name in ("plant_space", "control_space"):
            out.pop(name)
        return out

    # ------------------------------------------------------------------ views
    @property
    def cost_parameters(self) -> CostParameters:
        """The economics in force: :attr:`economics`, or Table 4 with ``t_exp_s`` the
        experiment's length."""
        if self.economics is not None:
            return self.economics
        return CostParameters(t_exp_s=self.schedule.experiment_s)

    def with_spaces(self, plant: Any) -> CoDesignSettings:
        """These settings with the plant's own ``plant_space`` and ``control_space`` where
        none is set."""
        out = self
        for name in ("plant_space", "control_space"):
            if getattr(out, name) is None:
                sp = getattr(plant, name, None)
                if not isinstance(sp, Space):
                    raise InvalidInputError(
                        name, "needed: pass a Space or give the plant that attribute"
                    )
                out = replace(out, **{name: sp})
        return out

    @property
    def n_windows(self) -> int:
        """Windows per experiment: those that fit in it, at most ``max_windows``."""
        n = self.schedule.n_windows
        return n if self.max_windows is None else min(n, self.max_windows)

    def optimizer_settings(self) -> dict[str, Any]:
        """Keyword arguments of the outer optimizer
        (:class:`~codesign_bo.bo.optimizer.BatchBayesianOptimizer`; a strategy adds its batch
        rule, :meth:`~codesign_bo.nested.strategies.Strategy.optimizer_settings`)."""
        return {
            "batch_size": self.batch_size,
            "seed": self.seed,
            "n_initial": self.n_initial,
            "convergence": self.convergence,
            "failures": self.failures,
            **({"noise_aware": True} if self.noise_aware else {}),
        }

    def inner_tuner(self, iteration: int, index: int, *, keep_series_every: int = 0) -> Any:
        """The paper's inner loop (online BO over the windows) of design ``index`` of batch
        ``iteration``; its seed follows from :attr:`seed`, the same for the automated loop and
        a lab campaign."""
        if self.control_space is None:
            raise InvalidInputError("control_space", "needed for the inner loop")
        return inner_tuner(
            self.control_space,
            self.schedule,
            seed=self.seed,
            iteration=iteration,
            index=index,
            convergence=self.inner_convergence,
            max_windows=self.max_windows,
            max_restarts=self.max_restarts,
            keep_series_every=keep_series_every,
            noise_aware=self.noise_aware,
            confirm_window=self.confirm_window,
        )


def _jsonable(value: Any) -> Any:
    if isinstance(value, Space):
        return value.to_json()
    if is_dataclass(value) and not isinstance(value, type):
        return asdict(value)
    return value


def _derive_experiment_length(kw: dict[str, Any], data: Mapping[str, Any]) -> None:
    """One experiment length in a space file: ``economics.t_exp_s`` follows
    ``windows.experiment_s`` when it is not given, and gives it when only it is."""
    windows, econ = data.get("windows", {}), data.get("economics", {})
    if not isinstance(econ, Mapping) or "economics" not in kw:
        return
    has_length = isinstance(windows, Mapping) and "experiment_s" in windows
    schedule = kw.get("schedule", SCHEDULE)
    if "t_exp_s" not in econ:
        kw["economics"] = replace(kw["economics"], t_exp_s=schedule.experiment_s)
    elif not has_length:
        try:
            kw["schedule"] = replace(schedule, experiment_s=kw["economics"].t_exp_s)
        except InvalidInputError as exc:
            raise InvalidInputError("economics.t_exp_s", exc.problem) from None


def upgrade_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """A stored run's config in today's names (the schedule's ``total_s`` is ``experiment_s``)."""
    out = dict(config)
    sched = out.get("schedule")
    if isinstance(sched, Mapping) and "total_s" in sched:
        out["schedule"] = {("experiment_s" if k == "total_s" else k): v for k, v in sched.items()}
    return out


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, Mapping) and v:
            out.update(_flatten(v, f"{prefix}{k}."))
        else:  # a value, or an empty table (itself a value: it differs from no table)
            out[f"{prefix}{k}"] = v
    return out


_MISSING = object()


def differences(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[str]:
    """The keys (dotted, into nested tables) where two configs or space files differ; a key
    that one of them lacks differs, whatever the other holds there (``None`` or an empty
    table too), so two mappings differ exactly where this names a key.

    >>> differences({"n": 2, "strategy": {"simulator": {"phase": "optimize"}}},
    ...             {"n": 2, "strategy": {"simulator": {"phase": "space-filling"}}})
    ['strategy.simulator.phase']
    >>> differences({"n": 2, "strategy": None}, {"n": 2}), differences({"s": {}}, {})
    (['strategy'], ['s'])
    """
    fa, fb = _flatten(a), _flatten(b)
    return sorted(k for k in set(fa) | set(fb) if fa.get(k, _MISSING) != fb.get(k, _MISSING))


def upgrade_mapping(data: Mapping[str, Any]) -> dict[str, Any]:
    """A space file's content stored by an earlier version, in today's rules: there the
    economics' ``t_exp_s`` could disagree with ``windows.experiment_s`` (it priced nothing the
    loop did); the windows' length is kept.  A ``[simulator]`` table stored before its
    ``warm_epsilon`` defaulted to 1 % has no such key: its warm flights keep the space's own
    tolerance; one stored before ``untrusted_designs`` defaulted to 12 keeps every simulated
    design (:data:`~codesign_bo.nested.simulation.SIMULATOR_KEYS_ADDED`)."""
    from .nested.simulation import SIMULATOR_KEYS_ADDED

    out = dict(data)
    sim = out.get("simulator")
    if isinstance(sim, Mapping):
        out["simulator"] = SIMULATOR_KEYS_ADDED | dict(sim)
    windows, econ = out.get("windows"), out.get("economics")
    if (
        isinstance(windows, Mapping)
        and isinstance(econ, Mapping)
        and "experiment_s" in windows
        and econ.get("t_exp_s") != windows["experiment_s"]
    ):
        out["economics"] = dict(econ) | {"t_exp_s": windows["experiment_s"]}
    return out
