"""Fault injection: ``campaign suggest``, ``tune`` and ``record`` killed (SIGKILL) at random
points, at least 50 times over one campaign.

Each command runs as the real CLI (``codesign_bo.cli.app``) in a forked child process (fast:
the parent has already imported everything) with its stdin and stdout on pipes; this test
plays the lab (it answers the tuner's windows on the toy plant and writes results files) and
kills the child at a random moment.  After every trial: ``PRAGMA integrity_check`` is ok, no
batch is half written, windows are contiguous and exactly what the lab answered, a results
file landed whole or not at all, a finished command's result is there, and ``status``
agrees with the rows.  The campaign then goes on; at the end it has exactly the designs and
costs of the same campaign run without a single kill.
"""

from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import sys
import threading
import time
from pathlib import Path

import pytest

from codesign_bo.campaign import Campaign, CampaignSpec
from codesign_bo.plants.toy import FirstOrderToyPlant, best_control, plant_cost
from codesign_bo.store import Store

TOY = Path(__file__).resolve().parents[1] / "examples" / "campaign" / "toy-space.toml"
pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="needs fork and SIGKILL")


def run_forked(argv: list[str], lab=None, kill_after: float | None = None):
    """Run ``codesign-bo ARGV`` in a forked child; ``lab(msg)`` answers each JSON request.

    Returns (killed, exit code or None, stdout lines)."""
    from codesign_bo.cli import app

    r_in, w_in = os.pipe()
    r_out, w_out = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: the CLI with its stdin/stdout on the pipes
        code = 70
        try:
            os.dup2(r_in, 0)
            os.dup2(w_out, 1)
            devnull = os.open(
                os.environ.get("CAMPAIGN_CHILD_ERR", os.devnull),
                os.O_WRONLY | os.O_CREAT | os.O_APPEND,
            )
            os.dup2(devnull, 2)
            for fd in (r_in, w_in, r_out, w_out, devnull):
                os.close(fd)
            sys.stdin = open(0, encoding="utf-8", closefd=False)  # noqa: SIM115
            sys.stdout = open(1, "w", encoding="utf-8", closefd=False)  # noqa: SIM115
            sys.stderr = open(2, "w", encoding="utf-8", closefd=False)  # noqa: SIM115
            try:
                app(argv, prog_name="codesign-bo")
                code = 0
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            sys.stdout.flush()
        finally:
            os._exit(code)
    os.close(r_in)
    os.close(w_out)
    killed = threading.Event()

    def kill() -> None:
        killed.set()
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

    timer = threading.Timer(kill_after, kill) if kill_after is not None else None
    if timer:
        timer.start()
    lines: list[str] = []
    inp = os.fdopen(w_in, "w", encoding="utf-8")
    with os.fdopen(r_out, encoding="utf-8") as out:
        for line in out:
            lines.append(line)
            msg = json.loads(line) if line.startswith("{") else None
            if msg is not None and msg.get("done") and not inp.closed:
                inp.close()  # the flight is over: the tuner sees the end of its input
            if lab is None or msg is None or inp.closed:
                continue
            try:
                inp.write(json.dumps(lab(msg)) + "\n")
                inp.flush()
            except BrokenPipeError:
                break
    if not inp.closed:
        try:
            inp.close()
        except BrokenPipeError:
            pass
    _, status = os.waitpid(pid, 0)
    if timer:
        timer.cancel()
    was_killed = os.WIFSIGNALED(status)
    assert was_killed or not killed.is_set() or os.WIFEXITED(status)
    return was_killed, (os.WEXITSTATUS(status) if os.WIFEXITED(status) else None), lines


class Lab:
    """The toy water channel: one running session per design, and a log of its answers (a
    window asked again after a tuner restart gets the logged answer, not a second flight)."""

    def __init__(self, spec: CampaignSpec) -> None:
        self.spec, self.plant = spec, FirstOrderToyPlant()
        self.sessions: dict[int, object] = {}
        self.log: dict[tuple[int, int], tuple[dict, float]] = {}

    def answer(self, design_id: int, design: dict, msg: dict) -> dict:
        key = (design_id, msg["window"])
        if key not in self.log:
            session = self.sessions.setdefault(design_id, self.plant.start(design))
            res = session.run_window(msg["control"], msg["settle_s"], msg["perform_s"])
            self.log[key] = (msg["control"], res.cost)
        control, cost = self.log[key]
        assert control == msg["control"], "a restarted tuner asked a different setting"
        return {"window": msg["window"], "cost": cost}

    def session_for(self, design_id: int, design: dict):
        """A session object for the Python API that answers from the same log."""
        lab, k = self, [0]

        class S:
            def run_window(self, control, settle_s, perform_s):
                from codesign_bo.nested.protocols import WindowResult

                msg = {"window": k[0], "control": control, "settle_s": settle_s}
                msg["perform_s"] = perform_s
                k[0] += 1
                return WindowResult(True, lab.answer(design_id, design, msg)["cost"])

            def close(self):
                pass

        return S()

    def results_csv(self, designs, path: Path) -> Path:
        """Results measured by hand: the steady-state cost at the design's best setting."""
        rows = ["id,cost,u"]
        for i, d in designs:
            u = best_control(d["a"], d["b"])
            rows.append(f"{i},{plant_cost(d['a'], d['b']) * self.spec.schedule.perform_s!r},{u!r}")
        path.write_text("\n".join(rows) + "\n")
        return path


def check_books(db: str, lab: Lab, csv_ids: list[list[int]]) -> None:
    conn = sqlite3.connect(db)
    try:
        assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    finally:
        conn.close()
    with Store(db) as s:
        run = s.get_run("f")
        evals = s.evaluations(run.id)
        ids = [e.id for e in evals]
        assert len(ids) == len(set(ids))
        for b in s.batches(run.id):
            mine = [e for e in evals if e.iteration == b.iteration]
            assert [e.index for e in mine] == list(range(len(b.diagnostics["designs"])))
            assert [e.design for e in mine] == b.diagnostics["designs"]
        for e in evals:
            ws = s.windows(e.id)
            assert [w.k for w in ws] == list(range(len(ws)))
            for w in ws:  # every stored window is exactly what the lab answered
                assert lab.log[(e.id, w.k)] == (w.control, w.cost)
        complete = {e.id for e in evals if e.state.value == "complete"}
        for group in csv_ids:  # a results file lands whole or not at all
            assert set(group) <= complete or not set(group) & complete
        with Campaign.load("f", db=db) as c:
            st = c.status()
        assert st["designs"]["complete"] == len(complete)
        if complete:
            best = min((e for e in evals if e.id in complete), key=lambda e: (e.cost, e.id))
            assert st["best"]["id"] == best.id and st["best"]["cost"] == best.cost


def drive(db: str, lab: Lab, attempts: dict, rng: random.Random, tmp: Path) -> tuple[int, int]:
    """Run the campaign to its end; before each step is run to its end, ``attempts[kind]``
    runs of it are killed at a random moment (uniform up to its usual duration).  Returns
    the number of those trials and of the ones where the kill landed before the exit."""
    typical = {"suggest": 1.0, "tune": 0.8, "record": 0.05}
    trials = kills = 0
    csv_ids: list[list[int]] = []
    while True:
        # one step: a suggest, then each pending design (odd ids tuned, even ids recorded)
        with Store(db) as s:
            pending = [(e.id, e.design) for e in s.evaluations("f", state=["pending", "running"])]
        if not pending:
            kind, argv, labf = "suggest", ["campaign", "suggest", "f", "--db", db], None
        else:
            i, design = pending[0]
            if i % 2:
                kind, argv = "tune", ["campaign", "tune", "f", "--design", str(i), "--db", db]
                labf = lambda msg, i=i, design=design: lab.answer(i, design, msg)  # noqa: E731
            else:
                todo = [(j, d) for j, d in pending if j % 2 == 0]
                path = lab.results_csv(todo, tmp / "results.csv")
                kind, argv, labf = (
                    "record",
                    ["campaign", "record", "f", str(path), "--db", db],
                    None,
                )
                csv_ids.append([j for j, _ in todo])
        for _ in range(attempts[kind]):
            trials += 1
            killed, code, _ = run_forked(argv, labf, rng.uniform(0.0, typical[kind]))
            kills += killed
            check_books(db, lab, csv_ids)
        t = time.perf_counter()
        killed, code, lines = run_forked(argv, labf)
        typical[kind] = max(0.02, time.perf_counter() - t)  # kills land before the end
        assert not killed
        if kind == "record" and code == 2:
            pass  # an earlier (killed) record had committed: the file is refused, unchanged
        else:
            assert code == 0, (kind, lines)
        check_books(db, lab, csv_ids)
        if kind == "suggest" and not lines:
            return trials, kills  # the campaign has stopped


def test_sigkill_at_random_points_loses_nothing(tmp_path):
    import torch

    torch.set_num_threads(1)  # forked children must not inherit an OpenMP pool
    spec = CampaignSpec.from_file(TOY)
    db = str(tmp_path / "f.sqlite")
    Campaign.init("f", spec, db=db).close()
    lab = Lab(spec)
    rng = random.Random(20261215)
    trials, kills = drive(db, lab, {"suggest": 2, "tune": 3, "record": 10}, rng, tmp_path)
    print(f"{trials} trials, {kills} killed before they exited")
    assert trials >= 50 and kills >= trials // 2

    # the same campaign without a single kill (the Python API, the same lab log)
    with Campaign.init("f", spec, db=":memory:") as ref:
        while batch := ref.suggest():
            odd = [a for a in batch if a.id % 2]
            for a in odd:
                ref.tune(a.id, lab.session_for(a.id, a.design))
            even = [(a.id, a.design) for a in batch if a.id % 2 == 0]
            if even:
                ref.record_csv(lab.results_csv(even, tmp_path / "ref.csv"))
        want = ref.history_rows()
        want_status = ref.status()
    with Campaign.load("f", db=db) as c:
        got = c.history_rows()
        st = c.status()
    assert [(r["id"], r["design"], r["cost"]) for r in got] == [
        (r["id"], r["design"], r["cost"]) for r in want
    ]
    assert st["best"] == want_status["best"] and st["stop_reason"] == want_status["stop_reason"]
