"""A campaign with a simulator: the ``[simulator]`` table, ``campaign simulate`` (and
``--from`` imports), suggest on both sources, warm-started flights, and kills during simulate.

On the toy plant (the simulator) beside a toy rig whose lag differs (``tau``), so that every
run takes seconds; the imports also read the committed BAT benchmark store.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import sqlite3
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from codesign_bo import NestedCoDesign
from codesign_bo.campaign import Campaign, CampaignSpec
from codesign_bo.cli import app
from codesign_bo.errors import InvalidInputError
from codesign_bo.nested.simulation import WARM_EPSILON
from codesign_bo.plants.toy import FirstOrderToyPlant
from codesign_bo.store import Store

ROOT = Path(__file__).resolve().parents[1]
TOY = (ROOT / "examples" / "campaign" / "toy-space.toml").read_text()
SIM = '\n[simulator]\nplant = "toy"\ndesigns = 6\n'
BENCHMARK = ROOT / "docs" / "benchmark" / "benchmark.sqlite"
runner = CliRunner()


def cli(*args: str):
    return runner.invoke(app, list(args))


def space(tmp_path: Path, extra: str = SIM, name: str = "space.toml") -> Path:
    p = tmp_path / name
    p.write_text(TOY + extra)
    return p


def fingerprint(db: Path) -> str:
    conn = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True)
    try:
        return hashlib.sha256("\n".join(conn.iterdump()).encode()).hexdigest()
    finally:
        conn.close()


def simulated_rows(c: Campaign) -> list[tuple]:
    return sorted(
        (tuple(sorted(r["design"].items())), round(r["cost"], 12))
        for r in c.export().get("simulated", [])
        if r["state"] == "complete"
    )


# ---------------------------------------------------------------- the [simulator] table
@pytest.mark.parametrize(
    ("table", "field", "words"),
    [
        ('plant = "cfd"', "simulator.plant", "must be one of bat, spring-mass, toy"),
        ("plant = 3", "simulator.plant", '"module:Class"'),
        ('plant = "my lab:Model"', "simulator.plant", "dotted Python names"),
        ("designs = 3\n[simulator.settings]\ntau = 1.0", "simulator.settings", "names no plant"),
        ('plant = "toy"\ndesigns = 0', "simulator.designs", "integer >= 1"),
        ('plant = "toy"\nmodel = "kriging"', "simulator.model", "ar1"),
        ('plant = "toy"\nwarm_start = "yes"', "simulator.warm_start", "true or false"),
        ('plant = "toy"\ncolour = 1', "simulator.colour", "unknown key"),
        ('plant = "toy"\nconvergence_n = 0', "simulator.convergence_n", "integer >= 1"),
        ('plant = "toy"\nconvergence_n = true', "simulator.convergence_n", "integer >= 1"),
        ('plant = "toy"\n[simulator.settings]\nspeed = 2', "simulator.settings.speed", "tau"),
    ],
)
def test_a_bad_simulator_table_is_refused_by_its_key(table, field, words):
    with pytest.raises(InvalidInputError) as err:
        CampaignSpec.from_toml(TOY + "\n[simulator]\n" + table + "\n", where="s.toml")
    assert err.value.field == f"s.toml: {field}"
    assert words in err.value.problem


def test_the_table_round_trips_and_a_campaign_without_one_is_unchanged():
    spec = CampaignSpec.from_toml(TOY + SIM + "[simulator.settings]\ntau = 1.5\n")
    assert spec.simulator.plant == "toy" and spec.simulator.designs == 6
    assert spec.simulator.build().tau == 1.5
    again = CampaignSpec.from_mapping(spec.to_mapping())
    assert again.simulator == spec.simulator and again.differences(spec) == []
    plain = CampaignSpec.from_toml(TOY)
    assert plain.simulator is None and "simulator" not in plain.to_mapping()
    assert spec.differences(plain) == [
        "simulator.designs",
        "simulator.model",
        "simulator.plant",
        "simulator.settings.tau",
        "simulator.trusted_optimum",
        "simulator.untrusted_designs",
        "simulator.warm_epsilon",
        "simulator.warm_start",
    ]


def test_a_simulator_over_other_parameters_is_refused_and_nothing_is_stored(tmp_path):
    other = TOY.replace("[plant.b]", "[plant.c]")
    p = tmp_path / "other.toml"
    p.write_text(other + SIM)
    db = tmp_path / "c.sqlite"
    r = cli("campaign", "init", "c", "--space", str(p), "--db", str(db))
    assert r.exit_code == 2
    assert "error: simulator: its plant_space has parameters a, b, the space's a, c" in r.output
    assert not db.exists() or Store(db).find_run("c") is None
    wide = tmp_path / "wide.toml"
    wide.write_text(TOY.replace("upper = 1.0\n\n[plant.b]", "upper = 2.0\n\n[plant.b]") + SIM)
    r = cli("campaign", "init", "c", "--space", str(wide), "--db", str(db))
    assert r.exit_code == 2 and "a spans 0 to 2, beyond the simulator's 0 to 1" in r.output
    # in Python: any plant object, checked the same way
    from codesign_bo.plants.spring_mass import SpringMassPlant

    with pytest.raises(InvalidInputError, match="simulator: its plant_space"):
        Campaign.init("c", CampaignSpec.from_toml(TOY), db=":memory:", simulator=SpringMassPlant())


def test_with_simulated_data_eq24_asks_the_tables_n(tmp_path):
    """Eq. 24's n on the rig: the paper's 2 until simulated data exist, then the table's
    convergence_n (default 1, as sim-informed); written to the stored spec only when set."""
    for extra, n in ((SIM, 1), (SIM + "convergence_n = 2\n", 2)):
        spec = CampaignSpec.from_toml(TOY + extra)
        assert ("convergence_n" in spec.to_mapping()["simulator"]) == (n != 1)
        with Campaign.init("c", spec, db=":memory:") as c:
            assert c.journal.optimizer.convergence.n == 2  # nothing simulated yet
            c.simulate(4)
            c.journal.reload()
            assert c.journal.optimizer.convergence.n == n
            assert c.journal.optimizer.convergence.epsilon == spec.convergence.epsilon


def test_simulate_without_a_simulator_says_how_to_add_one(tmp_path):
    db = tmp_path / "c.sqlite"
    assert (
        cli("campaign", "init", "c", "--space", str(space(tmp_path, "")), "--db", str(db)).exit_code
        == 0
    )
    before = fingerprint(db)
    r = cli("campaign", "simulate", "c", "--db", str(db))
    assert r.exit_code == 2 and "error: simulator: campaign 'c' has no simulator" in r.output
    assert fingerprint(db) == before


# ---------------------------------------------------------------- simulate, suggest, tune
def test_simulated_designs_inform_suggest_and_are_never_prototypes(tmp_path):
    db = tmp_path / "c.sqlite"
    p = space(tmp_path)
    assert cli("campaign", "init", "c", "--space", str(p), "--db", str(db)).exit_code == 0
    r = cli("campaign", "simulate", "c", "--db", str(db))
    assert r.exit_code == 0, r.output
    assert "simulated 6 design(s)" in r.output and "not prototypes, not priced" in r.output
    with Campaign.load("c", db=db) as c:
        st = c.status()
        assert st["batches"] == 0 and st["spend_usd"] == 0.0
        assert st["designs"] == {"pending": 0, "running": 0, "complete": 0, "failed": 0}
        assert st["simulated"]["designs"] == 6 and st["simulated"]["flights"] == 0
        batch = c.suggest()
        # the first batch starts at the best simulated design (kind "simulated")
        sims = [r for r in c.export()["simulated"] if r["state"] == "complete"]
        best = min(sims, key=lambda r: r["cost"])
        assert batch[0].design == pytest.approx(best["design"], abs=1e-12)
        assert c.store.batches(c.run_id)[0].diagnostics["kind"] == "simulated"
        assert len(batch) == c.spec.batch_size
    # the same campaign without simulated data asks the plain space-filling batch
    with Campaign.init("plain", CampaignSpec.from_toml(TOY), db=":memory:") as plain:
        assert [a.design for a in plain.suggest()] != [a.design for a in batch]
    # more designs later: the Sobol sequence's next points, the first six kept
    with Campaign.load("c", db=db) as c:
        first = simulated_rows(c)
        r = c.simulate(8)
        assert (r["designs"], r["total_designs"]) == (2, 8)
        assert set(first) <= set(simulated_rows(c))
        assert c.simulate(8)["designs"] == 0  # already there: nothing to do


def test_the_same_seed_gives_the_same_simulated_campaign(tmp_path):
    out = []
    for k in range(2):
        with Campaign.init(
            "c", CampaignSpec.from_toml(TOY + SIM), db=tmp_path / f"{k}.sqlite"
        ) as c:
            c.simulate(workers=2 if k else None)  # a process pool or this process: the same
            out.append((simulated_rows(c), [a.design for a in c.suggest()]))
    assert out[0] == out[1]


def test_a_flight_warm_starts_from_its_simulated_flight(tmp_path):
    rig = FirstOrderToyPlant(tau=3.0)  # the rig is not the model
    with Campaign.init("c", CampaignSpec.from_toml(TOY + SIM), db=tmp_path / "c.sqlite") as c:
        c.simulate()
        a = c.suggest()[0]
        asked: list[dict] = []

        class Recording:
            def __init__(self) -> None:
                self.s = rig.start(a.design)

            def run_window(self, control, settle_s, perform_s):
                asked.append(dict(control))
                return self.s.run_window(control, settle_s, perform_s)

            def close(self) -> None:
                pass

        done = c.tune(a.id, Recording())
        assert done["done"] and done["best_cost"] is not None
        flight = [r for r in c.export()["simulated"] if r["kind"] == "flight"]
        assert len(flight) == 1 and flight[0]["prototype"] == a.id
        assert flight[0]["design"] == pytest.approx(a.design, abs=1e-12)
        # the first window flies the simulator's best setting of this design
        assert asked[0] == pytest.approx(flight[0]["control_best"], abs=1e-12)
        e = c.design(a.id)
        assert e.result["warm_start"] is True and e.result["windows_flown"] == len(asked)
        assert c.status()["simulated"]["flights"] == 1


def test_as_built_values_are_what_the_simulator_flies(tmp_path):
    rig = FirstOrderToyPlant(tau=3.0)
    spec = CampaignSpec.from_toml(TOY + SIM)
    with Campaign.init("c", spec, db=tmp_path / "c.sqlite") as c:
        a = c.suggest()[0]
        built = {"a": round(a.design["a"], 2) + 0.01}
        c.tune(a.id, rig.start(a.design | built), as_built=built)
        (flight,) = [r for r in c.export()["simulated"] if r["kind"] == "flight"]
        assert flight["design"] == pytest.approx(a.design | built, abs=1e-12)


def test_simulate_flies_the_pending_prototypes_ahead_and_tune_reuses_them(tmp_path):
    with Campaign.init("c", CampaignSpec.from_toml(TOY + SIM), db=tmp_path / "c.sqlite") as c:
        batch = c.suggest()
        r = c.simulate(0)
        assert (r["designs"], r["flights"]) == (0, len(batch))
        assert c.simulate(0)["flights"] == 0  # each prototype once
        c.tune(batch[0].id, FirstOrderToyPlant().start(batch[0].design))
        assert c.status()["simulated"]["flights"] == len(batch)  # reused, not flown again


def test_warm_start_off_leaves_the_flights_as_they_were(tmp_path):
    spec = CampaignSpec.from_toml(TOY + SIM + "warm_start = false\n")
    plain = CampaignSpec.from_toml(TOY)
    results = []
    for s in (spec, plain):
        with Campaign.init("c", s, db=tmp_path / f"{len(results)}.sqlite") as c:
            a = c.suggest()[0]
            results.append(c.tune(a.id, FirstOrderToyPlant().start(a.design)))
            assert "simulated" not in c.status() or c.status()["simulated"]["flights"] == 0
    assert results[0] == results[1]


# ---------------------------------------------------------------- imports
def _reference_store(tmp_path: Path, perform_s: float = 5.0) -> Path:
    path = tmp_path / "runs.sqlite"
    spec = CampaignSpec.from_toml(TOY.replace("perform_s = 5.0", f"perform_s = {perform_s}"))
    NestedCoDesign(
        FirstOrderToyPlant(), settings=spec, store=path, run_name="n_b=2", executor="serial"
    ).run()
    return path


def test_import_from_a_co_design_store_all_or_nothing_and_once(tmp_path):
    src = _reference_store(tmp_path)
    with Store(src) as s:
        run = s.find_run("n_b=2")
        finished = [e for e in s.evaluations(run.id) if e.state.final]
    db = tmp_path / "c.sqlite"
    assert (
        cli("campaign", "init", "c", "--space", str(space(tmp_path, "")), "--db", str(db)).exit_code
        == 0
    )
    r = cli("campaign", "simulate", "c", "--from", str(src), "--db", str(db))
    assert r.exit_code == 0, r.output
    assert f"imported {sum(e.state.value == 'complete' for e in finished)} simulated" in r.output
    with Campaign.load("c", db=db) as c:
        rows = c.export()["simulated"]
        assert len(rows) == len(finished) and {r["kind"] for r in rows} == {"imported"}
        assert all(r["imported"]["run"] == "n_b=2" for r in rows)
        assert c.status()["simulated"]["imported"] == len(finished)
        assert c.suggest()  # suggest on both sources (no simulator needed for the data)
    before = fingerprint(db)
    r = cli("campaign", "simulate", "c", "--from", str(src), "--db", str(db))
    assert r.exit_code == 0 and "imported 0" in r.output and "1 run(s) imported before" in r.output
    assert fingerprint(db) == before
    r = cli("campaign", "simulate", "c", "--from", str(src), "--run", "nope", "--db", str(db))
    assert r.exit_code == 2 and "error: --run: 'nope' is not an importable run" in r.output
    assert fingerprint(db) == before


def test_import_refuses_costs_on_another_scale(tmp_path):
    src = _reference_store(tmp_path, perform_s=10.0)
    db = tmp_path / "c.sqlite"
    assert (
        cli("campaign", "init", "c", "--space", str(space(tmp_path, "")), "--db", str(db)).exit_code
        == 0
    )
    before = fingerprint(db)
    r = cli("campaign", "simulate", "c", "--from", str(src), "--db", str(db))
    assert r.exit_code == 2
    assert "error: --from: run 'n_b=2' flew windows of 5 s settle and 10 s performance" in r.output
    assert fingerprint(db) == before


@pytest.mark.skipif(not BENCHMARK.exists(), reason="the committed benchmark store")
def test_import_from_the_benchmark_store_takes_each_tasks_best(tmp_path):
    source = tmp_path / "benchmark.sqlite"  # a copy: reading a WAL store leaves -shm beside it
    shutil.copyfile(BENCHMARK, source)
    before = fingerprint(source)
    conn = sqlite3.connect(f"{source.as_uri()}?mode=ro", uri=True)
    try:
        runs = conn.execute("SELECT name, config FROM runs ORDER BY id").fetchall()
    finally:
        conn.close()
    tasks = [(n, json.loads(c)) for n, c in runs if "task" in json.loads(c)]
    bat = (ROOT / "examples" / "campaign" / "bat-space.toml").read_text()
    with Campaign.init("bat", CampaignSpec.from_toml(bat), db=tmp_path / "c.sqlite") as c:
        r = c.import_simulated(source, runs=[tasks[0][0], tasks[1][0]])
        assert r["runs"] == 2 and r["imported"] + r["outside"] == 2
        rows = c.export()["simulated"]
        assert rows[0]["cost"] == pytest.approx(tasks[0][1]["metrics"]["best_cost"])
        assert rows[0]["design"] == pytest.approx(tasks[0][1]["metrics"]["best_design"])
    assert fingerprint(source) == before  # the source is only read


# ---------------------------------------------------------------- kills and backups
@pytest.mark.skipif(sys.platform == "win32", reason="needs fork and SIGKILL")
def test_a_kill_during_simulate_loses_nothing(tmp_path):
    extra = '\n[simulator]\nplant = "toy"\ndesigns = 24\n'
    ref_db, db = tmp_path / "ref.sqlite", tmp_path / "c.sqlite"
    p = space(tmp_path, extra)
    with Campaign.init("c", p, db=ref_db) as c:
        c.simulate()
        reference = simulated_rows(c)
    assert cli("campaign", "init", "c", "--space", str(p), "--db", str(db)).exit_code == 0
    argv = ["campaign", "simulate", "c", "--db", str(db)]
    pid = os.fork()
    if pid == 0:  # the child: the CLI, killed part way
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            app(argv, prog_name="codesign-bo")
        finally:
            os._exit(0)
    deadline = time.monotonic() + 60
    done = 0
    while time.monotonic() < deadline and done < 3:
        time.sleep(0.02)
        try:
            conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
            done = conn.execute(
                "SELECT count(*) FROM evaluations e JOIN runs r ON e.run_id = r.id "
                "WHERE r.name = 'c/simulator' AND e.state = 'complete'"
            ).fetchone()[0]
            conn.close()
        except sqlite3.Error:
            pass
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    assert done >= 3
    with Campaign.load("c", db=db) as c:
        kept = simulated_rows(c)
        assert 3 <= len(kept) < 24 or len(kept) == 24
        assert set(kept) <= set(reference)  # what was committed is right
    r = cli("campaign", "simulate", "c", "--db", str(db))
    assert r.exit_code == 0, r.output
    with Campaign.load("c", db=db) as c:
        assert simulated_rows(c) == reference
        assert c.status()["simulated"]["designs"] == 24


def test_a_backup_keeps_the_simulated_runs(tmp_path):
    db = tmp_path / "c.sqlite"
    with Campaign.init("c", CampaignSpec.from_toml(TOY + SIM), db=db) as c:
        c.simulate()
        Campaign.init("other", CampaignSpec.from_toml(TOY), db=c.store)
        c.backup(tmp_path / "copy.sqlite")
        rows = simulated_rows(c)
    with Store(tmp_path / "copy.sqlite") as s:
        assert sorted(r.name for r in s.runs()) == ["c", "c/simulator", "c/simulator-flights"]
    with Campaign.load("c", db=tmp_path / "copy.sqlite") as c:
        assert simulated_rows(c) == rows


def test_export_and_status_json_mark_the_simulated(tmp_path):
    db = tmp_path / "c.sqlite"
    assert (
        cli("campaign", "init", "c", "--space", str(space(tmp_path)), "--db", str(db)).exit_code
        == 0
    )
    assert cli("campaign", "simulate", "c", "--designs", "3", "--db", str(db)).exit_code == 0
    st = json.loads(cli("campaign", "status", "c", "--json", "--db", str(db)).output)
    assert st["simulated"]["designs"] == 3 and st["designs"]["complete"] == 0
    ex = json.loads(cli("campaign", "export", "c", "--format", "json", "--db", str(db)).output)
    assert ex["designs"] == [] and len(ex["simulated"]) == 3
    assert all(r["source"] == "simulator" and r["kind"] == "design" for r in ex["simulated"])
    text = cli("campaign", "status", "c", "--db", str(db)).output
    assert "simulated (not prototypes, not priced): 3 designs" in text


def test_warm_epsilon_is_the_warm_flights_tolerance(tmp_path):
    """[simulator] warm_epsilon: a warm-started flight stops at that relative tolerance (its
    stop says so; default 1 %, false: the space's own); a value outside (0, 1) is refused by
    name."""
    spec = CampaignSpec.from_toml(TOY + SIM + "warm_epsilon = 0.2\n")
    assert spec.simulator.warm_epsilon == 0.2
    assert spec.simulator.to_mapping()["warm_epsilon"] == 0.2
    default = CampaignSpec.from_toml(TOY + SIM).simulator
    assert default.warm_epsilon == WARM_EPSILON == 0.01
    assert default.to_mapping()["warm_epsilon"] == 0.01
    own = CampaignSpec.from_toml(TOY + SIM + "warm_epsilon = false\n").simulator
    assert own.warm_epsilon is None and own.to_mapping()["warm_epsilon"] is False
    flown = {}
    for name, extra in (("coarse", "warm_epsilon = 0.2\n"), ("own", "warm_epsilon = false\n")):
        s = CampaignSpec.from_toml(TOY + SIM + extra)
        with Campaign.init(name, s, db=tmp_path / f"{name}.sqlite") as c:
            c.simulate()
            a = c.suggest()[0]
            c.tune(a.id, FirstOrderToyPlant(tau=3.0).start(a.design))
            flown[name] = c.design(a.id).result
    assert flown["coarse"]["warm_start"] and flown["own"]["warm_start"]
    assert "0.2 (relative)" in flown["coarse"]["stop_reason"]
    assert "0.2 (relative)" not in flown["own"]["stop_reason"]
    assert flown["coarse"]["windows_flown"] <= flown["own"]["windows_flown"]
    for bad in ("0", "1.5", "true", '"0.1"'):
        with pytest.raises(InvalidInputError, match="simulator.warm_epsilon"):
            CampaignSpec.from_toml(TOY + SIM + f"warm_epsilon = {bad}\n")


def _store_as_before(db, key: str) -> None:
    """Campaign ``c`` in ``db`` as a version before ``[simulator] key`` existed stored it."""
    con = sqlite3.connect(db)
    (config,) = con.execute("SELECT config FROM runs WHERE name = 'c'").fetchone()
    config = json.loads(config)
    del config["spec"]["simulator"][key]
    con.execute("UPDATE runs SET config = ? WHERE name = 'c'", (json.dumps(config),))
    con.commit()
    con.close()


def test_a_simulator_table_stored_before_warm_epsilon_keeps_the_spaces_tolerance(tmp_path):
    """A campaign stored before ``warm_epsilon`` defaulted to 1 % has no such key: loaded
    again, its warm flights keep the space's own tolerance; the same space file given again
    (now meaning 1 %) is refused by name, and ``warm_epsilon = false`` matches it."""
    db = tmp_path / "c.sqlite"
    Campaign.init("c", CampaignSpec.from_toml(TOY + SIM), db=db).close()
    _store_as_before(db, "warm_epsilon")
    with Campaign.load("c", db=db) as c:
        assert c.warm_epsilon is None
    with pytest.raises(InvalidInputError, match=r"simulator\.warm_epsilon"):
        Campaign.init("c", CampaignSpec.from_toml(TOY + SIM), db=db)
    with Campaign.init(
        "c", CampaignSpec.from_toml(TOY + SIM + "warm_epsilon = false\n"), db=db
    ) as c:
        assert c.warm_epsilon is None


def test_a_simulator_table_stored_before_untrusted_designs_keeps_every_design(tmp_path):
    """A campaign stored before ``untrusted_designs`` defaulted to 12 (of more designs) has no
    such key: loaded again it keeps every simulated design whatever the first prototypes say;
    the same space file given again (now meaning 12) is refused by name, and
    ``untrusted_designs = false`` matches it."""
    table = TOY + '\n[simulator]\nplant = "toy"\ndesigns = 20\n'
    db = tmp_path / "c.sqlite"
    with Campaign.init("c", CampaignSpec.from_toml(table), db=db) as c:
        assert c.spec.simulator.untrusted_designs == 12  # today's default for 20 designs
    _store_as_before(db, "untrusted_designs")
    with Campaign.load("c", db=db) as c:
        assert c.spec.simulator.untrusted_designs is None
        assert c.spec.simulator.designs == 20
    with pytest.raises(InvalidInputError, match=r"simulator\.untrusted_designs"):
        Campaign.init("c", CampaignSpec.from_toml(table), db=db)
    with Campaign.init(
        "c", CampaignSpec.from_toml(table + "untrusted_designs = false\n"), db=db
    ) as c:
        assert c.spec.simulator.untrusted_designs is None
