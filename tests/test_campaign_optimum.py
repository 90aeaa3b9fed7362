"""A campaign's ``[simulator] trusted_optimum``: once the first prototypes agree with their
simulated flights, the simulator's optimum of design and setting is searched (into the
campaign file), the next batch starts exactly at its design, and once that prototype flies as
the simulator says it is the recommendation at the simulator's setting and the campaign stops.

The simulator is the noisy toy without its noise (``NoisyToyPlant(noise_sd=0.0)``), the rig the
noisy toy (``noise_sd=0.02``): the first prototypes agree within 2 %.  A toy of another lag
(``FirstOrderToyPlant(tau=40.0)``, whose costs near the optimum are near zero) disagrees.
"""

from __future__ import annotations

import html
import json
import sqlite3
from pathlib import Path

import pytest
from _simulators import Counting as _Counting
from typer.testing import CliRunner

from codesign_bo.campaign import Campaign, CampaignSpec
from codesign_bo.campaign.optimum import optimum_books, simulator_optimum
from codesign_bo.campaign.report import design_text
from codesign_bo.campaign.simulator import books_of
from codesign_bo.cli import app
from codesign_bo.errors import InvalidInputError
from codesign_bo.locking import LockedError, OutputLock
from codesign_bo.nested.codesign import OPTIMUM_FLOWN
from codesign_bo.nested.sim_optimum import OPTIMUM_EVALUATIONS, SimulatorOptimum
from codesign_bo.plants.toy import NoisyToyPlant
from codesign_bo.store import Store

ROOT = Path(__file__).resolve().parents[1]
TOY = (ROOT / "examples" / "campaign" / "toy-space.toml").read_text()


def _answer(found):
    """An answer without its compute time (which no two runs share)."""
    return None if found is None else {k: v for k, v in found.items() if k != "wall_time_s"}


def exact(keys: str = "trusted_optimum = 24\n") -> str:
    """The ``[simulator]`` table of the toy without its noise, with ``keys``."""
    return (
        '\n[simulator]\nplant = "codesign_bo.plants.toy:NoisyToyPlant"\ndesigns = 6\n'
        f"{keys}[simulator.settings]\nnoise_sd = 0.0\n"
    )


def far(keys: str = "") -> str:
    """The ``[simulator]`` table of the toy of another lag, with ``keys``."""
    return f'\n[simulator]\nplant = "toy"\ndesigns = 6\n{keys}[simulator.settings]\ntau = 40.0\n'


EXACT = exact()
RIG = NoisyToyPlant(noise_sd=0.02)
runner = CliRunner()


def spec(table: str = EXACT) -> CampaignSpec:
    return CampaignSpec.from_toml(TOY + table)


def fly(c: Campaign, batch, rig=RIG) -> None:
    for a in batch:
        c.tune(a.id, rig.start(a.design))


def first_batch_flown(c: Campaign):
    c.simulate()
    batch = c.suggest()
    fly(c, batch)
    return batch


def rows(c: Campaign) -> list[tuple]:
    return [(e.design, e.state.value, e.cost, e.control_best) for e in c.journal.evaluations()]


class _Grounded(_Counting):
    """A simulator none of whose sessions flies."""

    def start(self, design):
        raise RuntimeError("the model does not start")


# ---------------------------------------------------------------- the key
@pytest.mark.parametrize("bad", ["3", "0", "true", '"64"', "2.5", "-8"])
def test_a_bad_trusted_optimum_is_refused_by_its_name(bad):
    with pytest.raises(InvalidInputError) as err:
        spec(exact(f"trusted_optimum = {bad}\n"))
    assert err.value.field == "space file: simulator.trusted_optimum"
    assert "must be false (off) or a number of simulated windows >= 4" in err.value.problem


def test_the_key_defaults_to_64_is_always_written_and_round_trips():
    default = spec(far()).simulator
    assert default.trusted_optimum == OPTIMUM_EVALUATIONS == 64
    assert default.to_mapping()["trusted_optimum"] == 64
    off = spec(far("trusted_optimum = false\n")).simulator
    assert off.trusted_optimum is None and off.to_mapping()["trusted_optimum"] is False
    for s in (spec(), spec(far()), spec(far("trusted_optimum = false\n"))):
        again = CampaignSpec.from_mapping(s.to_mapping())
        assert again.simulator == s.simulator and again.differences(s) == []
    assert spec().differences(spec(exact("trusted_optimum = 32\n"))) == [
        "simulator.trusted_optimum"
    ]


# ---------------------------------------------------------------- trusted
def test_a_trusted_campaign_searches_leads_recommends_at_the_simulators_setting_and_stops():
    with Campaign.init("c", spec(), db=":memory:") as c:
        first = first_batch_flown(c)
        st = c.status()
        assert st["simulator_trust"]["trusted"] is True
        assert "simulator_optimum" not in st  # status only reads: searched by suggest
        assert c.store.find_run("c/simulator-optimum") is None
        start = books_of(c).best()
        t = c.trust()
        optimum = t["optimum"]
        assert t["searched_now"] == 24 and optimum["evaluations"] == 24
        assert (optimum["prototype"], optimum["gap"], optimum["recommended"]) == (
            None,
            None,
            False,
        )
        # the search is SimulatorOptimum's from the campaign's best simulated evaluation,
        # over one window of the space's schedule
        sim = NoisyToyPlant(noise_sd=0.0)
        ref = SimulatorOptimum(Store.memory(), "ref").search(
            sim, sim.plant_space, sim.control_space, (5.0, 5.0), 24, start
        )
        assert {k: optimum[k] for k in _answer(ref)} == _answer(ref)
        assert abs(ref["design"]["a"] - 0.3) < 0.05 and abs(ref["design"]["b"] - 0.6) < 0.05
        # the next batch starts exactly at its design
        batch = c.suggest()
        assert len(batch) == 2 and batch[0].design == optimum["design"]
        assert c.trust()["searched_now"] == 0  # kept: asked again, nothing flies
        st = c.status()
        assert st["simulator_optimum"]["prototype"] == batch[0].id
        assert not st["stopped"] and st["best"]["id"] in {a.id for a in first}
        fly(c, batch)
        st = c.status()
        lead = c.design(batch[0].id)
        o = st["simulator_optimum"]
        assert o["recommended"] is True and 0 <= o["gap"] <= 0.08
        assert st["best"]["id"] == lead.id and st["best"]["design"] == optimum["design"]
        assert st["best"]["control"] == optimum["control"] != lead.control_best
        assert st["best"]["cost"] == lead.cost
        assert (st["converged"], st["stopped"], st["stop_reason"]) == (True, True, OPTIMUM_FLOWN)
        assert c.optimum_flown() and c.suggest() == []  # nothing could change it
        assert c.status()["batches"] == 2
        ex = c.export()
        assert ex["simulator_optimum"] == o
        windows = [r for r in ex["simulated"] if r["kind"] == "optimum"]
        assert len(windows) == 24 and all(r["control"] for r in windows)
        assert min(r["cost"] for r in windows if r["cost"] is not None) == optimum["cost"]
        assert st["simulated"]["optimum_windows"] == 24
        # asked for by hand, more designs are asked; the recommendation stays
        assert len(c.suggest(more=1)) == 1
        assert c.status()["best"] == st["best"] and c.status()["stop_reason"] == OPTIMUM_FLOWN


def test_the_report_shows_the_same_best(tmp_path):
    with Campaign.init("c", spec(), db=tmp_path / "c.sqlite") as c:
        first_batch_flown(c)
        batch = c.suggest()
        fly(c, batch)
        st = c.status()
        page = html.unescape(c.report(tmp_path / "rep").read_text())
        setting = design_text(c.spec.control_space, st["simulator_optimum"]["control"])
    assert f"Converged: {OPTIMUM_FLOWN}." in page
    assert f"design {batch[0].id}: " in page and f"best setting {setting}; " in page
    assert "Simulator's optimum" in page and "the best, at the simulator's setting" in page


def test_a_lead_that_does_not_fly_as_the_simulator_says_is_not_the_recommendation():
    """The rig's cost offset doubles at the optimum's prototype: it is built and flown, its gap
    is over the tolerance, and the campaign goes on as Eq. 24 says, with its own best."""
    with Campaign.init("c", spec(), db=":memory:") as c:
        first_batch_flown(c)
        batch = c.suggest()
        far = NoisyToyPlant(noise_sd=0.02, offset=2.0)
        c.tune(batch[0].id, far.start(batch[0].design))
        fly(c, batch[1:])
        st = c.status()
        o = st["simulator_optimum"]
        assert o["prototype"] == batch[0].id and o["recommended"] is False and o["gap"] > 0.5
        assert st["stop_reason"] != OPTIMUM_FLOWN and not c.optimum_flown()
        best = c.store.best(c.run_id)
        assert st["best"]["id"] == best.id and st["best"]["control"] == best.control_best


def test_an_optimum_no_window_flies_is_none_and_the_batch_is_chosen_as_without_it(tmp_path):
    made = {}
    for name, table in (("on", EXACT), ("off", exact("trusted_optimum = false\n"))):
        db = tmp_path / f"{name}.sqlite"
        with Campaign.init("c", spec(table), db=db) as c:
            first_batch_flown(c)
        with Campaign.load("c", db=db, simulator=_Grounded(RIG)) as c:
            made[name] = [a.design for a in c.suggest()]
            if name == "on":
                assert c.trust()["optimum"] is None
                tried = c.store.evaluations("c/simulator-optimum")
                assert len(tried) >= 4 and {e.state.value for e in tried} == {"failed"}
                assert "simulator_optimum" not in c.status()
    assert made["on"] == made["off"]


# ---------------------------------------------------------------- not trusted, or off
def test_an_untrusted_campaign_is_the_campaign_with_the_key_off(tmp_path):
    done = {}
    for name, table in (("default", far()), ("off", far("trusted_optimum = false\n"))):
        with Campaign.init("c", spec(table), db=tmp_path / f"{name}.sqlite") as c:
            c.simulate()
            for _ in range(4):
                batch = c.suggest()
                if not batch:
                    break
                fly(c, batch)
            st = dict(c.status())
            st["simulated"].pop("wall_time_s")  # the simulator's compute time
            if name == "default":
                assert st.pop("simulator_trust")["trusted"] is False
                assert c.trust()["optimum"] is None
            assert "simulator_optimum" not in st
            assert c.store.find_run("c/simulator-optimum") is None
            done[name] = (rows(c), st)
    assert done["default"][0] == done["off"][0] and len(done["off"][0]) >= 4
    assert done["default"][1] == done["off"][1]


def test_a_python_simulator_without_a_table_searches_nothing():
    with Campaign.init("c", spec(""), db=":memory:", simulator=NoisyToyPlant(noise_sd=0.0)) as c:
        c.simulate(6)
        fly(c, c.suggest())
        assert c.trust() is None
        c.suggest()
        assert c.store.find_run("c/simulator-optimum") is None
        assert "simulator_trust" not in c.status() and "simulator_optimum" not in c.status()


def _store_as_before(db: Path) -> None:
    """Campaign ``c`` in ``db`` as a version before ``[simulator] trusted_optimum`` stored it."""
    con = sqlite3.connect(db)
    (config,) = con.execute("SELECT config FROM runs WHERE name = 'c'").fetchone()
    config = json.loads(config)
    del config["spec"]["simulator"]["trusted_optimum"]
    con.execute("UPDATE runs SET config = ? WHERE name = 'c'", (json.dumps(config),))
    con.commit()
    con.close()


def test_a_campaign_stored_before_the_key_searches_no_optimum(tmp_path):
    """Stored without the key, a campaign loads with it off and searches nothing where its
    first prototypes agree; its space file given again (now meaning 64) is refused by name,
    and ``trusted_optimum = false`` matches it."""
    db = tmp_path / "c.sqlite"
    with Campaign.init("c", spec(exact("")), db=db) as c:
        assert c.spec.simulator.trusted_optimum == 64
    _store_as_before(db)
    with Campaign.load("c", db=db) as c:
        assert c.spec.simulator.trusted_optimum is None
        first_batch_flown(c)
        c.suggest()
        assert c.store.find_run("c/simulator-optimum") is None
        assert "simulator_optimum" not in c.status()
    with pytest.raises(InvalidInputError, match=r"simulator\.trusted_optimum"):
        Campaign.init("c", spec(exact("")), db=db)
    with Campaign.init("c", spec(exact("trusted_optimum = false\n")), db=db) as c:
        assert c.spec.simulator.trusted_optimum is None


# ---------------------------------------------------------------- kills, two at once
def test_a_kill_during_the_search_loses_nothing_and_the_next_suggest_finishes_it(tmp_path):
    """Killed at its 10th simulated window, the search keeps the 9 it flew and no batch is
    asked; the next suggest flies the other 15 and asks the batch of a campaign never
    killed, starting at the same optimum."""
    whole = {}
    with Campaign.init("c", spec(), db=tmp_path / "whole.sqlite") as c:
        first_batch_flown(c)
        whole["batch"] = [a.design for a in c.suggest()]
        whole["optimum"] = simulator_optimum(c)
    db = tmp_path / "c.sqlite"
    with Campaign.init("c", spec(), db=db) as c:
        first_batch_flown(c)
    killed = _Counting(NoisyToyPlant(noise_sd=0.0), stop=10)
    with Campaign.load("c", db=db, simulator=killed) as c:
        with pytest.raises(KeyboardInterrupt):
            c.suggest()
        kept = c.store.evaluations("c/simulator-optimum")
        assert sum(e.state.final for e in kept) == 9
        assert optimum_books(c).result() is None and c.status()["batches"] == 1
    again = _Counting(NoisyToyPlant(noise_sd=0.0))
    with Campaign.load("c", db=db, simulator=again) as c:
        batch = [a.design for a in c.suggest()]
        assert again.started == 24 - 9
        assert batch == whole["batch"] and batch[0] == whole["optimum"]["design"]
        assert _answer(simulator_optimum(c)) == _answer(whole["optimum"])


def test_a_second_search_at_once_is_refused_naming_the_first(tmp_path):
    db = tmp_path / "c.sqlite"
    with Campaign.init("c", spec(), db=db) as c:
        first_batch_flown(c)
        with OutputLock.store_run(db, "c.simulator-optimum"):
            with pytest.raises(LockedError) as err:
                c.suggest()
        assert err.value.field == "simulator" and "is in use by" in err.value.problem
        assert c.status()["batches"] == 1 and c.trust()["optimum"] is not None


# ---------------------------------------------------------------- the command line
def test_the_cli_searches_leads_and_status_shows_the_optimum_as_the_best(tmp_path):
    db, p = tmp_path / "c.sqlite", tmp_path / "space.toml"
    p.write_text(TOY + EXACT)

    def cli(*args: str):
        r = runner.invoke(app, ["campaign", *args, "c", "--db", str(db)])
        assert r.exit_code == 0, r.output
        return r.output

    runner.invoke(app, ["campaign", "init", "c", "--space", str(p), "--db", str(db)])
    cli("simulate")
    cli("suggest")
    with Campaign.load("c", db=db) as c:
        fly(c, c.suggest())
    out = cli("suggest")
    assert "simulator trusted" in out
    assert "simulator's optimum (24 simulated windows)" in out and "the batch starts at it" in out
    with Campaign.load("c", db=db) as c:
        o = simulator_optimum(c)
        batch = c.suggest()
        assert batch[0].design == o["design"]
        assert f"{batch[0].id},{batch[0].design['a']!r}" in out.replace(" ", "")
        fly(c, batch)
    text = cli("status")
    assert f"best: design {batch[0].id}:" in text
    assert f"stopped: {OPTIMUM_FLOWN}" in text
    assert f"design {batch[0].id} flew as the simulator says" in text
    assert "the recommendation, at the simulator's setting" in text
    assert "24 windows searching its optimum" in text
    st = json.loads(cli("status", "--json"))
    assert st["simulator_optimum"]["recommended"] is True
    assert st["best"]["control"] == st["simulator_optimum"]["control"]
    assert st["stop_reason"] == OPTIMUM_FLOWN
    assert "has stopped (the simulator's optimum flew" in cli("suggest")
    ex = json.loads(cli("export", "--format", "json"))
    assert ex["simulator_optimum"] == st["simulator_optimum"]
