"""The strategies benchmark: executors agree, the CLI end to end, resume, recommend."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys

import pytest

from codesign_bo.benchmark.recommend import (
    cell_summary,
    first_reach_cost,
    recommend,
    render_text,
    to_json,
)
from codesign_bo.benchmark.runner import load_results, run_benchmark
from codesign_bo.benchmark.statistics import (
    cells_of,
    claims,
    holm,
    paired,
    seeds_to_decide,
    unpaired,
)
from codesign_bo.benchmark.tasks import Task
from codesign_bo.execution import make_executor

CLI = [sys.executable, "-c", "from codesign_bo.cli import main; main()"]
TASKS = [Task("local-penalization", 2, 0), Task("doe-es", 9, 1)]


def _essence(rows):
    drop = {"wall_time_s", "worker_pid"}
    return [{k: v for k, v in r.items() if k not in drop} for r in rows]


@pytest.mark.skipif(importlib.util.find_spec("distributed") is None, reason="no dask.distributed")
def test_dask_local_cluster_and_process_pool_give_identical_results(tmp_path):
    with make_executor("process", 2) as pool:
        run_benchmark(TASKS, "spring-mass", tmp_path / "pool", quick=True, executor=pool)
    with make_executor("dask", 2) as dask:
        run_benchmark(TASKS, "spring-mass", tmp_path / "dask", quick=True, executor=dask)
    _, a = load_results(tmp_path / "pool")
    _, b = load_results(tmp_path / "dask")
    assert len(a) == 2 and _essence(a) == _essence(b)
    assert all("error" not in r for r in a)


def _cli(*args, timeout=600):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


def test_cli_end_to_end_quick_on_spring_mass_and_resume(tmp_path):
    out = tmp_path / "bench"
    args = ["benchmark", "--plant", "spring-mass", "--quick", "--strategies",
            "local-penalization,doe-es", "--batch-sizes", "2", "--seeds", "0", "--workers", "2",
            "--out", str(out)]  # fmt: skip
    proc = _cli(*args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "benchmark: 2 tasks run (2 stored, 0 failed)" in proc.stderr
    res = json.loads((out / "results.json").read_text())
    assert {(r["strategy"], r["batch_size"]) for r in res["summary"]} == {
        ("local-penalization", 2),
        ("doe-es", 9),
    }
    for r in res["runs"]:
        for key in ("iterations", "experiments", "failures", "inner_windows", "lab_hours",
                    "regret", "priced_cost_usd", "wall_time_s", "trace"):  # fmt: skip
            assert r[key] is not None, key
        assert r["regret"] >= -1e-9  # never below the known optimum
    assert res["wall_time_s"]["total_s"] > 0 and res["wall_time_s"]["task_median_s"] > 0
    for name in ("regret_vs_experiments.png", "regret_vs_dollars.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    assert "claims" in (out / "report.html").read_text()
    # the same command again: refused without --resume, nothing run with it
    again = _cli(*args)
    assert again.returncode == 2 and again.stderr.startswith("error: --out:")
    resumed = _cli(*args, "--resume")
    assert resumed.returncode == 0 and "benchmark: 0 tasks run (2 stored" in resumed.stderr
    assert json.loads((out / "results.json").read_text())["runs"] == res["runs"]
    rec = _cli("recommend", "--results", str(out), "--target-regret", "1e9")
    assert rec.returncode == 0, rec.stderr
    assert "recommendation:" in rec.stdout
    assert json.loads((out / "recommendation.json").read_text())["best"] is not None


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--strategies", "annealing"], "--strategies"),
        (["--seeds", "5-2"], "--seeds"),
        (["--plant", "moon"], "--plant"),
        (["--batch-sizes", "0"], "--batch-sizes"),
        (["--address", "x:1"], "--address"),
    ],
)
def test_cli_bad_input_is_one_line(tmp_path, args, field):
    proc = _cli("benchmark", "--out", str(tmp_path / "x"), *args, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"error: {field}:") and proc.stderr.count("\n") == 1


@pytest.mark.parametrize(
    ("args", "field", "problem"),
    [
        (["--out", ""], "--out", "must be a folder name"),
        (["--out", "x" * 300], "--out", "File name too long"),
        (["--seeds", "0-100000000"], "--seeds", "more than the limit of 10,000"),
        (["--workers", "1000000"], "--workers", "more than this machine's limit"),
        (["--batch-sizes", "1000"], "--batch-sizes", "more than the limit of 256"),
        (["--batch-sizes", "1 3"], "--batch-sizes", "comma-separated positive integers"),
    ],
)
def test_cli_refuses_before_writing_anything(tmp_path, monkeypatch, args, field, problem):
    from typer.testing import CliRunner

    from codesign_bo.cli import app

    monkeypatch.chdir(tmp_path)
    base = ["benchmark", "--quick", "--plant", "spring-mass", "--strategies", "random"]
    result = CliRunner().invoke(app, [*base, *args])
    assert result.exit_code == 2, result.output
    line = result.output.strip()
    assert line.startswith(f"error: {field}: ") and problem in line and "\n" not in line, line
    assert list(tmp_path.iterdir()) == []  # no folder, store or lock file left behind


def _run(strategy, b, seed, costs, total, regrets):
    trace = [
        {"usd": c, "regret": r, "experiments": i + 1}
        for i, (c, r) in enumerate(zip(costs, regrets, strict=True))
    ]
    return {"strategy": strategy, "batch_size": b, "seed": seed, "priced_cost_usd": total,
            "trace": trace, "iterations": len(trace), "converged": True}  # fmt: skip


def _camp(strategy, b, seed, total, regret, first=None):
    """One campaign run to its stop: its priced cost and the regret of its recommendation;
    ``first`` = (dollars, regret) of an earlier iteration for the hindsight column."""
    trace = ([{"usd": first[0], "regret": first[1]}] if first else []) + [
        {"usd": total, "regret": regret}
    ]
    return {"strategy": strategy, "batch_size": b, "seed": seed, "priced_cost_usd": total,
            "regret": regret, "trace": trace, "iterations": len(trace), "converged": True}  # fmt: skip


def test_recommend_cells_that_never_and_always_reach_the_target():
    never = [_camp("A", 1, s, 10e3 + 100 * s, 0.5) for s in range(20)]
    always = [_camp("B", 4, s, 30e3, 0.01, first=(12e3, 0.05)) for s in range(20)]
    a = cell_summary(never, 0.1, n_boot=300)
    assert (a["reached"], a["p_reach"], a["p_reach_ci95"]) == (0, 0.0, [0.0, 0.0])
    assert a["expected_cost_usd"] == pytest.approx(10e3 + 100 * 9.5)
    lo, hi = a["expected_cost_ci95_usd"]
    assert 10e3 < lo < a["expected_cost_usd"] < hi < 12e3
    assert a["regret_median"] == a["regret_p90"] == 0.5 and a["hindsight_first_reach_usd"] is None
    b = cell_summary(always, 0.1, n_boot=300)
    assert (b["reached"], b["p_reach"], b["p_reach_ci95"]) == (20, 1.0, [1.0, 1.0])
    assert b["expected_cost_ci95_usd"] == [30e3, 30e3]  # every campaign pays all of it
    assert b["hindsight_first_reach_usd"] == 12e3  # the oracle's figure, shown apart
    out = recommend(never + always, 0.1, n_boot=300)
    assert out["best"]["strategy"] == "B"  # dearer, but the only one that reaches
    assert [c["strategy"] for c in out["cells"]] == ["A", "B"]  # cheapest first
    assert first_reach_cost(always[0], 0.1) == 12e3 and first_reach_cost(never[0], 0.1) is None


def test_recommend_prints_an_unbounded_interval_as_unbounded():
    # 3 of 10 campaigns recommend nothing (no design flew): infinite regret, so the 90th
    # percentile is infinite and so is the top of every interval that reaches it
    rows = [_camp("C", 4, s, 20e3, None if s < 3 else 0.02) for s in range(10)]
    c = cell_summary(rows, 0.1, n_boot=500)
    assert c["p_reach"] == pytest.approx(0.7)
    assert math.isinf(c["regret_p90"]) and math.isinf(c["regret_p90_ci95"][1])
    assert c["regret_median"] == 0.02 and math.isinf(c["regret_median_ci95"][1])
    out = recommend(rows, 0.1, n_boot=500)
    text = render_text(out)
    assert "unbounded" in text and "inf" not in text
    assert "]unbounded" not in text and "]u" not in text  # columns stay apart when wide
    head = text.splitlines()[3]
    assert head.split()[:3] == ["strategy", "N", "seeds"]
    doc = json.loads(json.dumps(to_json(out)))  # strict JSON: no Infinity
    assert doc["cells"][0]["regret_p90"] is None and doc["cells"][0]["regret_p90_ci95"][1] is None


def test_recommend_takes_the_cheapest_cell_at_the_confidence():
    def cell(name, cost, hits):  # 20 campaigns, ``hits`` of them within the target
        return [_camp(name, 4, s, cost, 0.01 if s < hits else 1.0) for s in range(20)]

    rows = cell("cheap", 10e3, 12) + cell("mid", 20e3, 17) + cell("dear", 40e3, 20)
    best = {c: recommend(rows, 0.1, confidence=c, n_boot=100)["best"] for c in (0.5, 0.8, 0.9, 1.0)}
    assert {c: b["strategy"] for c, b in best.items()} == {
        0.5: "cheap", 0.8: "mid", 0.9: "dear", 1.0: "dear"
    }  # fmt: skip
    assert best[0.8] == {"strategy": "mid", "batch_size": 4, "expected_cost_usd": 20e3,
                         "p_reach": 0.85}  # fmt: skip
    none = recommend(cell("cheap", 10e3, 12), 0.1, confidence=0.8, n_boot=100)
    assert none["best"] is None
    assert "none of the cells reaches" in render_text(none)
    # the old rows without a "recommended" record and with one give the same answer
    rec = [{**r, "recommended": {"regret": r["regret"], "rule": "best-observed"}} for r in rows]
    assert recommend(rec, 0.1, n_boot=100)["best"] == best[0.8]


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--confidence", "0"], "--confidence"),
        (["--confidence", "1.5"], "--confidence"),
        (["--confidence", "nan"], "--confidence"),
        (["--n-boot", "5"], "--n-boot"),
        (["--target-regret", "-1"], "--target-regret"),
        (["--target-regret", "inf"], "--target-regret"),
        ([], "--results"),  # a folder without a benchmark
    ],
)
def test_recommend_cli_bad_input_is_one_line(tmp_path, args, field):
    from typer.testing import CliRunner

    from codesign_bo.cli import app

    result = CliRunner().invoke(app, ["recommend", "--results", str(tmp_path), *args])
    assert result.exit_code == 2, result.output
    line = result.output.strip()
    assert line.startswith(f"error: {field}: ") and "\n" not in line, line
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_paired_comparisons_and_claim_verdicts():
    a = [{"seed": s, "iterations": 4, "priced_cost_usd": 1.0, "converged": True} for s in range(12)]
    b = [{"seed": s, "iterations": 6, "priced_cost_usd": 1.0, "converged": True} for s in range(12)]
    p = paired(a, b, "iterations")
    assert (p["lower"], p["equal"], p["higher"]) == (12, 0, 0) and p["p"] < 1e-3
    rows = [{**r, "strategy": "local-penalization", "batch_size": 4} for r in a]
    rows += [{**r, "strategy": "local-penalization", "batch_size": 1} for r in b]
    # N=8 needs more iterations than N=1 in every seed: the claim is contradicted
    rows += [{**r, "iterations": 9, "strategy": "local-penalization", "batch_size": 8} for r in a]
    out = {(c["claim"], c["comparison"]): c for c in claims(cells_of(rows))}
    c2 = out[(2, "local-penalization N=4 against local-penalization N=1: outer iterations")]
    assert c2["verdict"] == "supported" and c2["p_holm"] < 0.05 <= c2["p_holm"] * 1e3
    # four tested comparisons (claims 2 and 4 at N = 4 and 8): Holm multiplies the smaller
    # of the two equal sign-test p-values by 4, then by 3 (the running maximum keeps 4 p)
    assert c2["p_raw"] == pytest.approx(2 * 0.5**12) and c2["p_holm"] == pytest.approx(
        4 * c2["p_raw"]
    )
    c2_8 = out[(2, "local-penalization N=8 against local-penalization N=1: outer iterations")]
    assert c2_8["verdict"] == "contradicted"
    c4 = out[(4, "local-penalization N=4 against local-penalization N=1: priced cost")]
    assert c4["verdict"].startswith("undecided — the observed effect is nil")
    assert out[(1, "local-penalization N=1")]["verdict"] == "supported"


def test_a_recommendation_that_does_not_fly_counts_as_the_higher_regret():
    # bat-lab: a run's regret is None when its recommendation fails on the true cost
    a = [{"seed": s, "regret": 0.1} for s in range(10)]
    b = [{"seed": s, "regret": None if s < 7 else 0.05} for s in range(10)]
    p = paired(a, b, "regret")
    assert (p["lower"], p["equal"], p["higher"]) == (7, 0, 3) and p["n"] == 10
    assert p["median_difference"] == pytest.approx(0.05)  # over the finite pairs only
    assert paired(b, b, "regret")["equal"] == 10  # two that do not fly tie
    u = unpaired(a, b, "regret")
    assert (u["n_a"], u["n_b"]) == (10, 10) and u["p_lower"] == pytest.approx(0.7)
    # where no run has a regret (no ground truth) there is nothing to compare
    none = [{"seed": s, "regret": None} for s in range(5)]
    assert paired(none, none, "regret") is None and unpaired(none, none, "regret") is None
    # other metrics keep leaving out what is missing
    c = [{"seed": s, "iterations": None if s < 2 else 3} for s in range(5)]
    assert paired(c, c, "iterations")["n"] == 3


def test_holm_against_a_hand_worked_example():
    # sorted: 0.005 x 4 = 0.02; 0.01 x 3 = 0.03; 0.03 x 2 = 0.06; 0.04 x 1 = 0.04 -> max 0.06
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.6]) == [1.0, 1.0]  # capped at 1 (0.5 x 2), order kept
    assert holm([0.2]) == [0.2] and holm([]) == []
    assert holm([2.7e-18, 0.5])[0] == pytest.approx(5.4e-18)  # tiny p stays tiny, not 0


def test_seeds_to_decide_gives_the_sign_test_its_power():
    from scipy.stats import binom, binomtest

    def power(n, pi, alpha):  # exact, by enumerating the outcomes
        return sum(binom.pmf(k, n, pi) for k in range(n + 1) if binomtest(k, n).pvalue < alpha)

    t = {"kind": "paired", "n": 20, "lower": 12, "equal": 0, "higher": 8}
    n = seeds_to_decide(t, m=2)
    assert power(n, 0.6, 0.025) >= 0.8 > max(power(k, 0.6, 0.025) for k in range(n - 8, n))
    tied = seeds_to_decide({**t, "n": 40, "equal": 20}, m=2)  # half the seeds tie
    assert tied == 2 * n
    assert seeds_to_decide({**t, "lower": 10, "higher": 10}) is None  # no effect observed


BENCH_ARGS = ["benchmark", "--plant", "spring-mass", "--quick", "--strategies", "random",
              "--seeds", "0-5", "--workers", "2"]  # fmt: skip


def _runs(out):
    rows = json.loads((out / "results.json").read_text())["runs"]
    keep = ("strategy", "batch_size", "seed", "iterations", "experiments", "regret")
    return sorted(tuple(r.get(k) for k in keep) for r in rows)


@pytest.fixture(scope="module")
def bench_reference(tmp_path_factory):
    ref = tmp_path_factory.mktemp("bench-ref")
    assert _cli(*BENCH_ARGS, "--out", str(ref)).returncode == 0
    return ref


# SIGTERM's graceful path is the same as SIGINT's here, and test_reproduce_cli kills with it
@pytest.mark.parametrize(("sig", "after_tasks"), [("SIGKILL", 1), ("SIGINT", 3)])
def test_benchmark_killed_leaves_no_process_and_resumes_exactly(
    bench_reference, tmp_path, sig, after_tasks
):
    import signal
    import sqlite3
    import time

    from _process_tools import group_pids, wait_gone

    ref = bench_reference
    out = tmp_path / "run"
    proc = subprocess.Popen([*CLI, *BENCH_ARGS, "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip

    def done() -> int:
        try:
            con = sqlite3.connect(f"file:{out / 'benchmark.sqlite'}?mode=ro", uri=True, timeout=1)
            try:
                return con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] - 1  # less meta
            finally:
                con.close()
        except sqlite3.Error:
            return 0

    deadline = time.monotonic() + 120
    while done() < after_tasks and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGSTOP)  # held mid-run while the signal is aimed
    assert proc.poll() is None, "the benchmark finished before it could be stopped"
    pids = group_pids(proc.pid)
    if sig == "SIGINT":
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C in a terminal reaches the whole group
    else:
        proc.send_signal(getattr(signal, sig))
    if sig != "SIGKILL":
        os.kill(proc.pid, signal.SIGCONT)
    _, err = proc.communicate(timeout=30)
    assert wait_gone(pids, timeout=5.0) == [], "a process of the benchmark outlived it by 5 s"
    if sig != "SIGKILL":
        assert proc.returncode == 128 + getattr(signal, sig)
        line = err.strip().splitlines()[-1]
        assert line.startswith("interrupted (") and line.endswith("--resume"), line
        assert "Traceback" not in err
    resumed = _cli(*BENCH_ARGS, "--out", str(out), "--resume")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert _runs(out) == _runs(ref)


def test_tasks_are_started_largest_batches_first(tmp_path, monkeypatch):
    """The pool gets the longest tasks (the largest batches) first, so it does not end waiting
    on one long task started last; the stored results do not depend on the order."""
    from codesign_bo.benchmark import runner

    started = []

    def fake_task(task, plant, quick):
        started.append((task["strategy"], task["batch_size"], task["seed"]))
        return {**task, "iterations": 1, "regret": 0.0, "wall_time_s": 0.0}

    monkeypatch.setattr(runner, "run_task", fake_task)
    tasks = [Task("local-penalization", b, s) for b in (1, 4, 3) for s in (1, 0)]
    tasks.append(Task("doe-es", 9, 0))
    with make_executor("serial") as one:
        run_benchmark(tasks, "spring-mass", tmp_path, quick=True, executor=one)
    assert started == [("doe-es", 9, 0)] + [
        ("local-penalization", b, s) for b in (4, 3, 1) for s in (0, 1)
    ]
    _, rows = load_results(tmp_path)
    assert [(r["strategy"], r["batch_size"], r["seed"]) for r in rows] == sorted(started)


def test_a_joint_run_on_bat_lab_is_judged_on_the_truth_of_its_own_setting():
    """joint-qlognei's designs carry the setting (theta_sp): the true cost of its
    recommendation is that of its plant part flown at that setting (it used to raise)."""
    from codesign_bo.benchmark.problems import load_problem
    from codesign_bo.benchmark.tasks import run_task

    out = run_task({"strategy": "joint-qlognei", "batch_size": 4, "seed": 0}, "bat-lab", True)
    assert "error" not in out, out.get("traceback")
    problem = load_problem("bat-lab", quick=True)
    design = dict(out["best_design"])
    control = {"theta_sp": design.pop("theta_sp")}
    assert set(design) == {"x_cm_offset", "area_h"}
    assert out["true_cost"] == problem.true_cost(design, control)
    assert out["regret"] == pytest.approx(out["true_cost"] - problem.optimum_cost)


def test_a_resumed_cell_whose_strategy_settings_changed_is_refused_by_name(tmp_path):
    """Each stored task records its strategy's settings; resuming a cell whose strategy has
    other settings today (a default changed since) is refused, naming them, so one cell never
    mixes two settings; a task stored before tasks recorded settings is taken as today's."""
    import sqlite3

    from codesign_bo.benchmark.problems import load_problem
    from codesign_bo.benchmark.runner import strategy_config

    out = tmp_path / "bench"
    args = ["benchmark", "--plant", "spring-mass", "--quick", "--strategies", "random",
            "--batch-sizes", "2", "--seeds", "0", "--workers", "1", "--executor", "serial",
            "--out", str(out)]  # fmt: skip
    assert _cli(*args).returncode == 0
    db = out / "benchmark.sqlite"
    con = sqlite3.connect(db)
    (config,) = con.execute("SELECT config FROM runs WHERE name = 'random/b2/s0'").fetchone()
    config = json.loads(config)
    today = strategy_config("random", load_problem("spring-mass", quick=True))
    assert config["strategy"] == today
    changed = config | {"strategy": today | {"batch_rule": "thompson"}}
    con.execute("UPDATE runs SET config = ? WHERE name = 'random/b2/s0'", (json.dumps(changed),))
    con.commit()
    refused = _cli(*args, "--resume")
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1, refused.stderr
    assert refused.stderr.startswith("error: --resume: the random tasks in ")
    assert "other settings than random's today (batch_rule, e.g. random/b2/s0)" in refused.stderr
    # the stored task is untouched, and one stored without settings resumes
    (kept,) = con.execute("SELECT config FROM runs WHERE name = 'random/b2/s0'").fetchone()
    assert json.loads(kept) == changed
    older = {k: v for k, v in config.items() if k != "strategy"}
    con.execute("UPDATE runs SET config = ? WHERE name = 'random/b2/s0'", (json.dumps(older),))
    con.commit()
    con.close()
    resumed = _cli(*args, "--resume")
    assert resumed.returncode == 0 and "benchmark: 0 tasks run (1 stored" in resumed.stderr


def test_a_stored_task_is_compared_with_the_simulator_keys_added_since_at_what_it_flew(tmp_path):
    """A sim-transfer task stored before trusted_optimum existed flew what sim-transfer flies
    today (it never searches the optimum), so its cell resumes; a sim-informed task stored
    then did not search it either, which the default does today: refused by name."""
    from codesign_bo.benchmark.problems import load_problem
    from codesign_bo.benchmark.runner import STORE_NAME, check_settings, strategy_config
    from codesign_bo.benchmark.tasks import Task
    from codesign_bo.errors import InvalidInputError
    from codesign_bo.store import Store

    problem = load_problem("bat-lab", quick=True)
    tasks = [Task("sim-transfer", 4, 0), Task("sim-informed", 4, 0)]
    with Store(tmp_path / STORE_NAME) as store:
        for t in tasks:
            today = strategy_config(t.strategy, problem)
            before = today | {
                "simulator": {k: v for k, v in today["simulator"].items() if k != "trusted_optimum"}
            }
            store.create_run(t.name, {"task": t.name, "strategy": before})
    check_settings(tasks[:1], tmp_path, "bat-lab", quick=True)  # resumes
    with pytest.raises(InvalidInputError, match=r"simulator\.trusted_optimum"):
        check_settings(tasks, tmp_path, "bat-lab", quick=True)
