"""Store conformance suite: states, out-of-order results, reopen, version check, atomicity,
exact JSON round trips, and a SIGKILL crash test."""

from __future__ import annotations

import math
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codesign_bo import InvalidInputError, Space, StateError
from codesign_bo.store import (
    SCHEMA_VERSION,
    EvaluationState,
    SchemaVersionError,
    Store,
    TransitionError,
    Window,
)

SRC = str(Path(__file__).resolve().parents[1] / "src")


@pytest.fixture(params=["file", "memory"])
def store(request, tmp_path):
    s = Store(tmp_path / "runs.db") if request.param == "file" else Store.memory()
    yield s
    s.close()


def designs(n, offset=0.0):
    return [{"A_H": 1.0 + i + offset, "x_cm": -0.01 * i} for i in range(n)]


# --- runs and batches ---------------------------------------------------------------------
def test_create_and_get_run(store):
    space = Space({"A_H": (0.5, 3.0, "m^2")})
    run = store.create_run("bat", {"batch_size": 3, "seed": 7, "plant_space": space})
    rec = store.get_run(run)
    assert rec == store.get_run("bat") == store.find_run("bat")
    assert rec.config["batch_size"] == 3
    assert Space.from_json(__import__("json").dumps(rec.config["plant_space"])) == space
    assert datetime.fromisoformat(rec.created_at).utcoffset() == timedelta(0)
    assert store.find_run("nope") is None
    with pytest.raises(InvalidInputError) as err:
        store.get_run("nope")
    assert err.value.field == "run"
    with pytest.raises(InvalidInputError) as err:
        store.create_run("bat", {})
    assert err.value.field == "name" and "already exists" in str(err.value)


def test_add_batch_inserts_pending_in_order(store):
    run = store.create_run("r")
    ids = store.add_batch(run, 0, designs(3), {"L_hat": 2.5, "R_M": -0.1, "radii": [0.1, 0.2]})
    evs = store.evaluations(run)
    assert [e.id for e in evs] == ids
    assert [e.index for e in evs] == [0, 1, 2]
    assert all(e.state is EvaluationState.PENDING and e.cost is None for e in evs)
    assert [e.design for e in evs] == designs(3)
    (batch,) = store.batches(run)
    assert batch.iteration == 0 and batch.diagnostics["radii"] == [0.1, 0.2]
    assert store.next_iteration(run) == 1
    with pytest.raises(InvalidInputError) as err:
        store.add_batch(run, 0, designs(1))
    assert err.value.field == "iteration"
    with pytest.raises(InvalidInputError) as err:
        store.add_batch(run, 1, [])
    assert err.value.field == "designs"


# --- state transitions --------------------------------------------------------------------
def test_full_lifecycle_with_windows(store):
    run = store.create_run("r")
    (eid,) = store.add_batch(run, 0, designs(1))
    store.mark_running(eid)
    e = store.get_evaluation(eid)
    assert e.state is EvaluationState.RUNNING and e.started_at is not None
    store.record_windows(
        eid, [Window(0, {"theta": 0.1}, 3.0), {"k": 1, "control": {"theta": 0.2}, "cost": 2.0}]
    )
    store.record_windows(eid, [Window(2, {"theta": 0.15}, 1.5, info={"min_tension": 12.0})])
    store.complete(
        eid,
        1.5,
        {"theta": 0.15},
        {"n_windows": 3},
        wall_time_s=12.5,
        windows=[Window(3, {"theta": 0.15}, 1.6)],
    )
    e = store.get_evaluation(eid)
    assert (e.state, e.cost, e.control_best, e.result, e.wall_time_s) == (
        EvaluationState.COMPLETE,
        1.5,
        {"theta": 0.15},
        {"n_windows": 3},
        12.5,
    )
    assert e.finished and e.finished_at >= e.started_at
    ws = store.windows(eid)
    assert [w.k for w in ws] == [0, 1, 2, 3]
    assert [w.cost for w in ws] == [3.0, 2.0, 1.5, 1.6]
    assert ws[2].info == {"min_tension": 12.0} and all(w.success for w in ws)


def test_complete_twice_identical_is_idempotent_different_raises(store):
    run = store.create_run("r")
    (eid,) = store.add_batch(run, 0, designs(1))
    store.complete(eid, 0.25, {"theta": 1.0}, {"a": [1, 2]})
    before = store.get_evaluation(eid)
    store.complete(eid, 0.25, {"theta": 1.0}, {"a": [1, 2]})  # no error, no change
    assert store.get_evaluation(eid) == before
    with pytest.raises(TransitionError) as err:
        store.complete(eid, 0.26, {"theta": 1.0}, {"a": [1, 2]})
    assert err.value.evaluation_id == eid and f"evaluation {eid}" in str(err.value)
    assert isinstance(err.value, StateError) and isinstance(err.value, ValueError)
    with pytest.raises(TransitionError):
        store.complete(eid, 0.25, {"theta": 2.0})
    with pytest.raises(TransitionError):
        store.fail(eid, "late failure report")
    with pytest.raises(TransitionError):
        store.mark_running(eid)
    assert store.get_evaluation(eid) == before


def test_failed_is_final(store):
    run = store.create_run("r")
    (eid,) = store.add_batch(run, 0, designs(1))
    store.mark_running(eid)
    store.fail(eid, "slack tether", result={"t_fail": 31.2, "state": [float("nan"), 1.0]})
    e = store.get_evaluation(eid)
    assert e.state is EvaluationState.FAILED and e.failure_reason == "slack tether"
    assert e.cost is None and math.isnan(e.result["state"][0])
    store.fail(eid, "slack tether", result={"t_fail": 31.2, "state": [float("nan"), 1.0]})
    with pytest.raises(TransitionError) as err:
        store.complete(eid, 1.0)
    assert f"evaluation {eid}" in str(err.value)
    with pytest.raises(TransitionError):
        store.fail(eid, "another reason")
    with pytest.raises(InvalidInputError) as err:
        store.fail(store.add_batch(run, 1, designs(1))[0], "  ")
    assert err.value.field == "reason"


def test_unknown_evaluation_raises(store):
    store.create_run("r")
    for call in (
        lambda: store.complete(999, 1.0),
        lambda: store.fail(999, "x"),
        lambda: store.mark_running(999),
        lambda: store.record_windows(999, [Window(0, {}, 1.0)]),
        lambda: store.get_evaluation(999),
    ):
        with pytest.raises(InvalidInputError) as err:
            call()
        assert err.value.field == "evaluation_id" and "999" in str(err.value)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), "abc", None, True])
def test_non_finite_cost_rejected_and_record_unchanged(store, bad):
    run = store.create_run("r")
    (eid,) = store.add_batch(run, 0, designs(1))
    store.mark_running(eid)
    before = store.get_evaluation(eid)
    with pytest.raises(InvalidInputError) as err:
        store.complete(eid, bad, windows=[Window(0, {"t": 1.0}, 1.0)])
    assert err.value.field == "cost"
    assert store.get_evaluation(eid) == before
    assert store.windows(eid) == []


def test_windows_are_write_once(store):
    run = store.create_run("r")
    (eid,) = store.add_batch(run, 0, designs(1))
    store.record_windows(eid, [Window(0, {"t": 1.0}, 2.0)])
    store.record_windows(eid, [Window(0, {"t": 1.0}, 2.0)])  # identical: fine
    with pytest.raises(TransitionError):
        store.record_windows(eid, [Window(1, {"t": 1.0}, 1.0), Window(0, {"t": 1.0}, 9.0)])
    assert [w.k for w in store.windows(eid)] == [0]  # window 1 rolled back with the conflict
    # a failed window may have no (or a non-finite) cost; a successful one must have one
    store.record_windows(
        eid, [Window(1, {"t": 2.0}, float("nan"), success=False, message="unstable")]
    )
    assert store.windows(eid)[1].cost is None and not store.windows(eid)[1].success
    with pytest.raises(InvalidInputError):
        store.record_windows(eid, [Window(2, {"t": 2.0}, float("inf"))])
    from codesign_bo.nested.protocols import WindowResult

    res = WindowResult(True, 0.75, info={"min_tension": np.float64(3.5)}, t=np.arange(3.0))
    store.record_windows(eid, [Window.from_result(2, {"t": 3.0}, res)])
    assert store.windows(eid)[2].cost == 0.75 and store.windows(eid)[2].info == {"min_tension": 3.5}
    store.complete(eid, 2.0)
    with pytest.raises(TransitionError):
        store.record_windows(eid, [Window(5, {"t": 1.0}, 1.0)])


def test_out_of_order_completion_and_week_long_pending(tmp_path):
    path = tmp_path / "campaign.db"
    with Store(path) as store:
        run = store.create_run("water-channel", {"batch_size": 3})
        b0 = store.add_batch(run, 0, designs(3))
        b1 = store.add_batch(run, 1, designs(3, offset=10))
        # results typed in by hand, in any order, across batches
        store.complete(b1[2], 5.0)
        store.complete(b0[1], 3.0)
        store.fail(b1[0], "model cracked in the channel")
    # a week later, another process opens the campaign: the rest is still pending
    with Store(path) as store:
        pending = store.evaluations("water-channel", state="pending")
        assert [e.id for e in pending] == [b0[0], b0[2], b1[1]]
        flown = datetime.now(UTC) + timedelta(days=7)
        store.complete(b0[0], 4.0, finished_at=flown)
        e = store.get_evaluation(b0[0])
        assert datetime.fromisoformat(e.finished_at) == flown.replace(microsecond=flown.microsecond)
        assert store.counts(run) == {"pending": 2, "running": 0, "complete": 3, "failed": 1}
        assert [e.cost for e in store.evaluations(run, state=["complete"])] == [4.0, 3.0, 5.0]
        assert [e.id for e in store.evaluations(run, iteration=1)] == b1
        with pytest.raises(InvalidInputError) as err:
            store.complete(b0[2], 1.0, finished_at="yesterday")
        assert err.value.field == "finished_at"
        with pytest.raises(InvalidInputError) as err:
            store.evaluations(run, state="done")
        assert err.value.field == "state"


def test_reopen_keeps_everything_and_resume(tmp_path):
    path = tmp_path / "r.db"
    store = Store(path)
    run = store.create_run("r", {"seed": 1})
    ids = store.add_batch(run, 0, designs(4), {"L_hat": 1.0})
    store.mark_running(ids[0])
    store.mark_running(ids[1])
    store.record_windows(ids[1], [Window(0, {"t": 0.5}, 7.0)])
    store.complete(ids[2], 1.0, {"t": 0.5}, {"ok": True}, 3.0)
    snapshot = (store.runs(), store.batches(run), store.evaluations(run), store.windows(ids[1]))
    store.close()
    with pytest.raises(StateError):
        store.evaluations(run)
    store = Store(path)
    assert (
        store.runs(),
        store.batches(run),
        store.evaluations(run),
        store.windows(ids[1]),
    ) == snapshot
    assert store.requeue_running(run) == [ids[0], ids[1]]
    assert [e.id for e in store.evaluations(run, state="pending")] == [ids[0], ids[1], ids[3]]
    assert store.windows(ids[1])[0].cost == 7.0  # the trace so far is kept
    store.close()


class Crash(Exception):
    pass


def orchestrate(store, name, n_batches, batch_size, evaluate, crash_at=None):
    """The resume recipe of the package docstring, as an orchestrator would run it."""
    run = store.find_run(name)
    run = store.create_run(name, {"batch_size": batch_size}) if run is None else run.id
    store.requeue_running(run)
    steps = 0
    while True:
        todo = store.evaluations(run, state="pending")
        if not todo:
            it = store.next_iteration(run)
            if it == n_batches:
                return run
            store.add_batch(run, it, [{"x": it * 10.0 + i} for i in range(batch_size)])
            continue
        for e in todo:
            store.mark_running(e.id)
            steps += 1
            if steps == crash_at:  # crash before the evaluation runs
                raise Crash
            cost = evaluate(e.design)
            steps += 1
            if steps == crash_at:  # crash after it ran, before its result was stored
                raise Crash
            store.complete(e.id, cost)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 25), max_size=3))
def test_resume_after_crashes_neither_loses_nor_repeats(crash_points):
    calls = []
    with Store.memory() as store:

        def evaluate(design):
            finished = [e.design for e in store.evaluations("r", state="complete")]
            assert design not in finished, "a finished evaluation was repeated"
            calls.append(design["x"])
            return design["x"] ** 2

        for crash_at in [*crash_points, None]:
            try:
                run = orchestrate(store, "r", 4, 3, evaluate, crash_at)
            except Crash:
                continue
        evs = store.evaluations(run)
        assert len(evs) == 12 and all(e.state is EvaluationState.COMPLETE for e in evs)
        assert {e.design["x"] for e in evs} == set(calls)  # none lost
        # only an evaluation whose result was not yet stored when a crash hit runs twice
        assert len(calls) - 12 <= sum(1 for c in crash_points if c % 2 == 0)
        assert all(e.cost == e.design["x"] ** 2 for e in evs)
        assert store.best(run).design == {"x": 0.0}


# --- schema version -----------------------------------------------------------------------
def test_schema_version_recorded_and_checked(tmp_path):
    path = tmp_path / "v.db"
    Store(path).close()
    conn = sqlite3.connect(path)
    assert conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone() == (
        str(SCHEMA_VERSION),
    )
    conn.execute(
        "UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),)
    )
    conn.commit()
    conn.close()
    with pytest.raises(SchemaVersionError) as err:
        Store(path)
    assert err.value.field == "schema_version" and "newer" in str(err.value)

    other = tmp_path / "other.db"
    conn = sqlite3.connect(other)
    conn.execute("CREATE TABLE t (x)")
    conn.commit()
    conn.close()
    with pytest.raises(SchemaVersionError) as err:
        Store(other)
    assert "not a codesign-bo store" in str(err.value)

    junk = tmp_path / "junk.db"
    junk.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(InvalidInputError) as err:
        Store(junk)
    assert err.value.field == "path"
    with pytest.raises(InvalidInputError):
        Store(tmp_path / "missing-dir" / "x.db")


def test_store_uses_wal_and_foreign_keys(tmp_path):
    with Store(tmp_path / "w.db") as store:
        assert store.conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert store.conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1


# --- atomicity ----------------------------------------------------------------------------
def test_exception_mid_batch_leaves_no_partial_batch(store):
    run = store.create_run("r")
    bad = designs(3) + [{"A_H": float("nan")}]  # the 4th design fails inside the transaction
    with pytest.raises(InvalidInputError) as err:
        store.add_batch(run, 0, bad)
    assert err.value.field == "designs[3]"
    assert store.batches(run) == [] and store.evaluations(run) == []
    assert store.add_batch(run, 0, designs(2))  # the iteration index is free again
    assert len(store.evaluations(run)) == 2


def test_exception_inside_transaction_rolls_back(store):
    run = store.create_run("r")
    with pytest.raises(RuntimeError, match="boom"):
        with store._write() as conn:
            conn.execute(
                "INSERT INTO batches (run_id, iteration, created_at, diagnostics) "
                "VALUES (?, 5, 'x', '{}')",
                (run,),
            )
            raise RuntimeError("boom")
    assert store.batches(run) == []
    assert not store.conn.in_transaction


# --- exact round trips --------------------------------------------------------------------
any_float = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.dictionaries(st.text(min_size=1, max_size=8), any_float, min_size=1, max_size=4),
        min_size=1,
        max_size=4,
    ),
    any_float,
)
def test_float_round_trip_is_exact(design_list, cost):
    with Store.memory() as store:
        run = store.create_run("r")
        ids = store.add_batch(run, 0, design_list)
        store.complete(ids[0], cost, control_best={"c": cost})
        evs = store.evaluations(run)
        for e, d in zip(evs, design_list, strict=True):
            assert e.design.keys() == d.keys()
            for k, v in d.items():
                assert e.design[k] == v and math.copysign(1, e.design[k]) == math.copysign(1, v)
                assert e.design[k].hex() == float(v).hex()
        if cost == 0:  # an SQLite REAL keeps the value of -0.0, not the sign of the zero
            assert evs[0].cost == 0.0
        else:
            assert evs[0].cost.hex() == float(cost).hex()
        assert evs[0].control_best["c"].hex() == float(cost).hex()


def test_numpy_values_are_stored_as_plain_numbers(store):
    run = store.create_run("r", {"bounds": np.array([[0.0, 1.0], [2.0, 3.0]])})
    (eid,) = store.add_batch(
        run, 0, [{"a": np.float64(0.1), "b": np.float32(0.5), "n": np.int64(3)}]
    )
    assert store.get_evaluation(eid).design == {"a": 0.1, "b": 0.5, "n": 3}
    assert store.get_run(run).config["bounds"] == [[0.0, 1.0], [2.0, 3.0]]
    with pytest.raises(InvalidInputError) as err:
        store.create_run("r2", {"x": object()})
    assert err.value.field == "config"


# --- crash safety and a second writer -----------------------------------------------------
# Child processes import only the store: a stub parent package skips codesign_bo/__init__.py,
# which pulls in torch (seconds per process) for the optimizer and is irrelevant here.
PRELUDE = textwrap.dedent(
    """
    import os, sys, types
    _pkg = types.ModuleType("codesign_bo")
    _pkg.__path__ = [os.environ["CODESIGN_BO_PKG"]]
    sys.modules["codesign_bo"] = _pkg
    """
)


def child_process(script: str, *args: str, **popen_kwargs) -> subprocess.Popen:
    env = {**os.environ, "CODESIGN_BO_PKG": str(Path(SRC) / "codesign_bo")}
    return subprocess.Popen(
        [sys.executable, "-c", PRELUDE + script, *args], env=env, **popen_kwargs
    )


CHILD = textwrap.dedent(
    """
    import sys
    from codesign_bo.store import Store
    store = Store(sys.argv[1])
    run = store.create_run("crash", {"batch_size": 40})
    it = 0
    while True:
        ids = store.add_batch(run, it, [{"x": it + i / 40} for i in range(40)], {"it": it})
        for i, eid in enumerate(ids):
            store.mark_running(eid)
            store.complete(eid, cost=(it + i / 40) ** 2, result={"i": i})
            print(eid, flush=True)
        it += 1
    """
)


def test_sigkill_mid_run_keeps_exactly_the_committed(tmp_path):
    path = tmp_path / "crash.db"
    child = child_process(CHILD, str(path), stdout=subprocess.PIPE, text=True)
    reported = []
    deadline = time.monotonic() + 30
    try:
        while len(reported) < 150 and time.monotonic() < deadline:
            line = child.stdout.readline()
            if not line:
                break
            reported.append(int(line))
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
        child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    assert len(reported) >= 150, "the child did not get far enough"

    with Store(path) as store:
        assert store.conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        complete = store.evaluations("crash", state="complete")
        done = {e.id for e in complete}
        # everything the child reported is there; at most the one in flight besides
        assert set(reported) <= done
        assert len(done - set(reported)) <= 1
        for e in complete:
            assert e.cost == e.design["x"] ** 2 and e.result == {"i": e.index}
        # no partial batch: every stored batch has all 40 evaluations
        for b in store.batches("crash"):
            assert len(store.evaluations("crash", iteration=b.iteration)) == 40
        # the run can resume: requeue the one in flight, continue with the next iteration
        store.requeue_running("crash")
        assert store.counts("crash")["running"] == 0
        assert store.next_iteration("crash") == len(store.batches("crash"))


BIG_BATCHES = textwrap.dedent(
    """
    import sys
    from codesign_bo.store import Store
    store = Store(sys.argv[1])
    run = store.create_run("big")
    print("ready", flush=True)
    it = 0
    while True:
        store.add_batch(run, it, [{"x": float(i), "it": it} for i in range(2000)])
        it += 1
    """
)


@pytest.mark.parametrize("delay_s", [0.05, 0.45])
def test_sigkill_during_large_batch_inserts_leaves_whole_batches(tmp_path, delay_s):
    path = tmp_path / "big.db"
    child = child_process(BIG_BATCHES, str(path), stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        time.sleep(delay_s)  # the child inserts batches all the time, each in one transaction
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
        child.stdout.close()
    with Store(path) as store:
        assert store.conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        n_batches = len(store.batches("big"))
        evs = store.evaluations("big")
        assert len(evs) == 2000 * n_batches
        assert all(e.design["it"] == e.iteration and e.design["x"] == e.index for e in evs)


WRITER = textwrap.dedent(
    """
    import sys
    from codesign_bo.store import Store
    store = Store(sys.argv[1])
    run = store.create_run(sys.argv[2])
    for it in range(25):
        for eid in store.add_batch(run, it, [{"x": float(it)}, {"x": it + 0.5}]):
            store.complete(eid, cost=1.0)
    """
)


def test_two_writer_processes_do_not_corrupt(tmp_path):
    path = tmp_path / "two.db"  # not created yet: the writers and the reader race to create it
    procs = [child_process(WRITER, str(path), name) for name in ("a", "b")]
    # a concurrent reader meanwhile
    time.sleep(0.3)
    with Store(path) as reader:
        for _ in range(20):
            for r in reader.runs():
                assert all(e.state in EvaluationState for e in reader.evaluations(r.id))
            time.sleep(0.01)
    assert [p.wait(timeout=60) for p in procs] == [0, 0]
    with Store(path) as store:
        assert store.conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        for name in ("a", "b"):
            assert store.counts(name) == {"pending": 0, "running": 0, "complete": 50, "failed": 0}


def test_a_full_disk_is_a_clear_error_and_keeps_what_was_committed(tmp_path):
    # SQLite reports a database that reached max_page_count as it reports a full disk
    from codesign_bo.errors import InvalidInputError

    path = tmp_path / "full.sqlite"
    with Store(path) as store:
        run = store.create_run("r", {"x": 1})
        store.add_batch(run, 0, [{"x": 0.5}])
        pages = store.conn.execute("PRAGMA page_count").fetchone()[0]
        store.conn.execute(f"PRAGMA max_page_count = {pages}")
        with pytest.raises(InvalidInputError, match="disk is full.*free space.*resume") as info:
            store.create_run("big", {"blob": "x" * 200_000})
        assert info.value.field == "store"
    with Store(path) as store:  # nothing half-written: the committed rows, nothing else
        assert [r.name for r in store.runs()] == ["r"]
        assert len(store.evaluations("r")) == 1
        assert store.conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
