"""A campaign's ``[simulator]`` trust keys: ``trusted_designs`` (more simulated designs once
the first prototypes agree with their simulated flights), ``untrusted_designs`` (fewer when
they do not) and ``trust_tolerance``.

On the toy plant (the simulator) beside a toy rig of the same lag (``tau = 2``: the first
prototypes' gaps are 3 % and 14 %, the second near the optimum's zero cost) or a far one
(``tau = 40``: 77 %), at ``trust_tolerance = 0.5`` so the two fall on either side.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from codesign_bo.campaign import Campaign, CampaignSpec
from codesign_bo.cli import app
from codesign_bo.errors import InvalidInputError
from codesign_bo.plants.toy import FirstOrderToyPlant

ROOT = Path(__file__).resolve().parents[1]
TOY = (ROOT / "examples" / "campaign" / "toy-space.toml").read_text()
SIM = '\n[simulator]\nplant = "toy"\ndesigns = 6\ntrust_tolerance = 0.5\n'
SAME, FAR = 2.0, 40.0
runner = CliRunner()


def spec(extra: str = "") -> CampaignSpec:
    return CampaignSpec.from_toml(TOY + SIM + extra)


def designs_of(c: Campaign) -> list[tuple]:
    """The simulated space-filling designs (not the prototypes' flights), rounded."""
    return sorted(
        (tuple(sorted(r["design"].items())), round(r["cost"], 12))
        for r in c.export().get("simulated", [])
        if r["kind"] == "design" and r["state"] == "complete"
    )


def first_batch_flown(c: Campaign, tau: float) -> None:
    c.simulate()
    for a in c.suggest():
        c.tune(a.id, FirstOrderToyPlant(tau=tau).start(a.design))


@pytest.mark.parametrize(
    ("table", "field", "words"),
    [
        ("trusted_designs = 6", "simulator.trusted_designs", "above designs (6)"),
        ("trusted_designs = true", "simulator.trusted_designs", "above designs"),
        ("untrusted_designs = 6", "simulator.untrusted_designs", "below designs (6)"),
        ("untrusted_designs = 0", "simulator.untrusted_designs", "from 1"),
        (
            "trusted_designs = 12\nuntrusted_designs = 3",
            "simulator.untrusted_designs",
            "not both",
        ),
        ("trust_tolerance = 0", "simulator.trust_tolerance", "number > 0"),
        ('trust_tolerance = "8 %"', "simulator.trust_tolerance", "number > 0"),
    ],
)
def test_a_bad_trust_key_is_refused_by_its_name(table, field, words):
    with pytest.raises(InvalidInputError) as err:
        CampaignSpec.from_toml(TOY + '\n[simulator]\nplant = "toy"\ndesigns = 6\n' + table)
    assert err.value.field == f"space file: {field}" and words in err.value.problem


def test_the_keys_round_trip_and_a_table_without_them_is_unchanged():
    s = spec("trusted_designs = 10\n")
    table = s.simulator.to_mapping()
    assert (table["trusted_designs"], table["trust_tolerance"]) == (10, 0.5)
    assert table["untrusted_designs"] is False  # "auto" with trusted_designs: keep them all
    plain = CampaignSpec.from_toml(TOY + '\n[simulator]\nplant = "toy"\n').simulator.to_mapping()
    assert not {"trusted_designs", "trust_tolerance"} & set(plain)
    assert (plain["designs"], plain["untrusted_designs"]) == (48, 12)  # the defaults, written


def test_agreeing_first_prototypes_add_the_trusted_designs_before_the_next_batch(tmp_path):
    with Campaign.init("c", spec("trusted_designs = 10\n"), db=tmp_path / "c.sqlite") as c:
        assert c.trust() is None  # nothing flown yet: undecided
        first_batch_flown(c, SAME)
        assert c.status()["simulator_trust"]["trusted"] is True  # read-only: nothing added
        assert c.status()["simulated"]["designs"] == 6
        batch = c.suggest()
        st = c.status()
        assert st["simulated"]["designs"] == 10
        gaps = [r["gap"] for r in st["simulator_trust"]["prototypes"]]
        assert len(gaps) == 2 and all(0 <= g < 0.5 for g in gaps)
        trusted = designs_of(c)
        for a in batch:
            c.tune(a.id, FirstOrderToyPlant(tau=SAME).start(a.design))
        c.suggest()
        assert designs_of(c) == trusted  # decided once, before the second batch
    # the added designs are the next points of the same sequence, tuned as designs=10 tunes them
    with Campaign.init("ref", spec(), db=":memory:") as ref:
        ref.simulate(10)
        assert trusted == designs_of(ref)


def test_disagreeing_first_prototypes_leave_the_campaign_as_without_the_key(tmp_path):
    batches = []
    for extra in ("trusted_designs = 10\n", ""):
        with Campaign.init("c", spec(extra), db=tmp_path / f"{len(batches)}.sqlite") as c:
            first_batch_flown(c, FAR)
            batches.append([a.design for a in c.suggest()])
            if extra:
                t = c.status()["simulator_trust"]
                assert t["trusted"] is False and max(r["gap"] for r in t["prototypes"]) > 0.5
                assert c.status()["simulated"]["designs"] == 6
    assert batches[0] == batches[1]


@pytest.mark.parametrize(("tau", "rows"), [(SAME, 6 + 2), (FAR, 3 + 2)])
def test_untrusted_designs_keep_the_first_ones_where_the_prototypes_disagree(tau, rows):
    with Campaign.init("c", spec("untrusted_designs = 3\n"), db=":memory:") as c:
        c.simulate()
        assert len(c._simulated_settings()["simulated"]) == 6  # undecided: all of them
        first_batch_flown(c, tau)
        assert len(c._simulated_settings()["simulated"]) == rows  # designs kept + 2 flights
        kept = {tuple(sorted(r["design"].items())) for r in c._simulated_settings()["simulated"]}
        phase = [r for r in c.export()["simulated"] if r["kind"] == "design"]
        assert {tuple(sorted(r["design"].items())) for r in phase[:3]} <= kept


def test_a_prototype_that_did_not_fly_means_no_trust():
    with Campaign.init("c", spec("trusted_designs = 10\n"), db=":memory:") as c:
        c.simulate()
        batch = c.suggest()
        c.tune(batch[0].id, FirstOrderToyPlant().start(batch[0].design))
        unsafe = FirstOrderToyPlant(fail_u_above=-1.0)  # every window fails: it never flies
        c.tune(batch[1].id, unsafe.start(batch[1].design))
        assert c.design(batch[1].id).state.value == "failed"
        t = c.trust()
        assert t["trusted"] is False and t["prototypes"][1]["cost"] is None
        assert c.status()["simulated"]["designs"] == 6


def test_an_interrupted_trust_keeps_what_finished_and_the_next_suggest_completes_it(tmp_path):
    db = tmp_path / "c.sqlite"
    with Campaign.init("c", spec("trusted_designs = 10\n"), db=db) as c:
        first_batch_flown(c, SAME)

        def stop(done: int, total: int) -> None:
            if done == 2:
                raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            c.trust(progress=stop)
    with Campaign.load("c", db=db) as c:
        assert c.status()["simulated"]["designs"] == 8  # the two that finished are kept
        c.suggest()
        assert c.status()["simulated"]["designs"] == 10
        resumed = designs_of(c)
    with Campaign.init("ref", spec(), db=":memory:") as ref:
        ref.simulate(10)
        assert resumed == designs_of(ref)


def test_the_cli_says_what_the_first_prototypes_decided(tmp_path):
    db = tmp_path / "c.sqlite"
    p = tmp_path / "space.toml"
    p.write_text(TOY + SIM + "trusted_designs = 10\n")
    assert (
        runner.invoke(app, ["campaign", "init", "c", "--space", str(p), "--db", str(db)]).exit_code
        == 0
    )
    with Campaign.load("c", db=db) as c:
        first_batch_flown(c, SAME)
    r = runner.invoke(app, ["campaign", "suggest", "c", "--db", str(db)])
    assert r.exit_code == 0, r.output
    assert "simulator trusted" in r.output and "simulated 4 more design(s)" in r.output
    with Campaign.load("c", db=db) as c:  # the second batch flown: suggest says no more
        for a in c.status()["pending"]:
            c.tune(a["id"], FirstOrderToyPlant(tau=SAME).start(a["design"]))
    r = runner.invoke(app, ["campaign", "suggest", "c", "--db", str(db)])
    assert r.exit_code == 0, r.output
    assert "simulator trusted" not in r.output
    r = runner.invoke(app, ["campaign", "status", "c", "--db", str(db)])
    assert "simulator trusted" in r.output and "tolerance 50 %" in r.output
    r = runner.invoke(app, ["campaign", "status", "c", "--json", "--db", str(db)])
    assert json.loads(r.output)["simulator_trust"]["trusted"] is True
