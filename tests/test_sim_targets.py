"""``benchmarks/sim_targets.py``: the study's targets checked on runs whose answers are known
(synthetic rows: which seeds are lower, how many prototypes), so a verdict can be read off."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def targets():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        yield importlib.import_module("sim_targets")
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))


def run(arm: str, seed: int, regret: float | None, built: int, level: str) -> dict:
    return {
        "arm": arm,
        "seed": seed,
        "level": level,
        "regret": regret,
        "experiments": built,
        "failures": 0,
        "priced_cost_usd": 1000.0 * built,
        "inner_windows": 10 * built,
        "wall_time_s": 1.0,
    }


def rows(level: str, mine: list, lab: list, transfer: list, default: list | None = None):
    out = []
    for arm, values in (
        ("ar1-eps01-d48", mine),
        ("local-penalization", lab),
        ("sim-transfer", transfer),
        ("ar1-eps01", default or []),
    ):
        out += [run(arm, s, r, b, level) for s, (r, b) in enumerate(values)]
    return out


def test_a_setting_better_everywhere_meets_every_target_at_the_default(targets):
    n = 20
    runs = rows(
        "default",
        mine=[(0.1, 8)] * n,
        lab=[(0.5, 20)] * n,
        transfer=[(None, 1)] * n,  # its design never flies: the worst
        default=[(0.2, 10)] * n,
    )
    (d48,) = [r for r in targets.check("default", runs) if r["arm"] == "ar1-eps01-d48"]
    assert d48["targets"] == {"half": True, "lab": True, "transfer": True, "transfer-better": True}
    assert d48["lab_prototypes_ratio"] == pytest.approx(0.4)
    assert (d48["against_lab"]["regret_lower"], d48["against_lab"]["regret_higher"]) == (n, 0)
    assert d48["transfer_does_not_fly"] == n and d48["transfer_misses_1pct"] == n


def test_decided_worse_fails_and_undecided_is_not_worse(targets):
    # 15 of 20 seeds worse than lab-only: p = 0.041, decided worse; 12 / 8 is not decided
    worse = [(0.5, 8)] * 15 + [(0.1, 8)] * 5
    runs = rows("large", mine=worse, lab=[(0.3, 20)] * 20, transfer=[(0.3, 1)] * 20)
    (r,) = [x for x in targets.check("large", runs) if x["arm"] == "ar1-eps01-d48"]
    assert r["targets"]["lab"] is False and r["targets"]["transfer"] is False
    assert "half" not in r["targets"] and "batch" not in r["targets"]
    level = [(0.5, 8)] * 8 + [(0.1, 8)] * 12
    runs = rows("large", mine=level, lab=[(0.3, 20)] * 20, transfer=[(0.3, 1)] * 20)
    (r,) = [x for x in targets.check("large", runs) if x["arm"] == "ar1-eps01-d48"]
    assert r["targets"]["lab"] is True and r["targets"]["transfer-better"] is False


def test_about_one_batch_at_none_is_six_prototypes_and_a_transfer_within_1pct_asks_no_more(
    targets,
):
    n = 10
    for built, met in ((6, True), (10, False)):
        runs = rows("none", mine=[(0.01, built)] * n, lab=[(0.3, 20)] * n, transfer=[(0.0, 1)] * n)
        (r,) = [x for x in targets.check("none", runs) if x["arm"] == "ar1-eps01-d48"]
        assert r["targets"]["batch"] is met
        # sim-only transfer at J*_rig in every seed: only "not worse" is asked of the setting
        assert r["transfer_misses_1pct"] == 0 and "transfer-better" not in r["targets"]
        # higher regret in all 10 seeds (0.01 against 0): decided worse
        assert r["targets"]["transfer"] is False
        assert (r["against_transfer"]["regret_lower"], r["against_transfer"]["regret_higher"]) == (
            0,
            n,
        )


def test_the_report_names_what_is_not_met(targets):
    runs = rows("none", mine=[(0.3, 10)] * 10, lab=[(0.3, 20)] * 10, transfer=[(0.5, 1)] * 10)
    text = targets.render(targets.check("none", runs))
    assert "batch **not met**" in text and "transfer-better met" in text
    assert "misses 1 % of J*_rig in 10 of 10 seeds" in text


def test_too_few_common_seeds_measure_no_target(targets):
    runs = rows("large", mine=[(0.9, 8)] * 5, lab=[(0.1, 20)] * 5, transfer=[(0.1, 1)] * 5)
    (r,) = [x for x in targets.check("large", runs) if x["arm"] == "ar1-eps01-d48"]
    assert set(r["targets"].values()) == {None}
    assert "not measured" in targets.render([r])


def test_an_untrusted_run_of_the_default_before_stands_in_only_where_the_default_was_not_flown(
    targets, tmp_path, monkeypatch
):
    """The default searches the simulator's optimum only once the first prototypes agree, so
    a run of the default before whose prototypes disagreed is the default's run; one whose
    prototypes agreed is not, and a seed the default was flown on keeps its own run."""
    before, default = targets.UNTRUSTED_SAME, targets.DEFAULT

    def flown(arm, seed, trusted, regret):
        return run(arm, seed, regret, 6, "large") | {"simulations": {"trusted": trusted}}

    stored = [
        flown(before, 0, False, 0.1),  # stands in
        flown(before, 1, True, 0.2),  # agreed: the default would have searched
        flown(before, 2, False, 0.3),  # the default's own run of seed 2 is kept
        flown(default, 2, False, 0.4),
    ]
    (tmp_path / "runs.json").write_text(__import__("json").dumps({"runs": stored}))
    monkeypatch.setattr(targets, "RESULTS", tmp_path)
    monkeypatch.setitem(targets.SOURCES, "large", ("runs.json",))
    mine = {r["seed"]: r["regret"] for r in targets.level_runs("large") if r["arm"] == default}
    assert mine == {0: 0.1, 2: 0.4}
