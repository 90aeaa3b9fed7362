"""docs/campaigns.md: its plain-Python client flies designs through ``campaign tune``, and its
Python API example runs a campaign to its end."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import pytest

from codesign_bo.campaign import Campaign
from codesign_bo.plants.toy import FirstOrderToyPlant

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "campaigns.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", DOC, flags=re.S)
TOY = ROOT / "examples" / "campaign" / "toy-space.toml"


def test_the_client_is_twenty_lines_of_plain_python():
    client = BLOCKS[0]
    assert "codesign_bo" not in client and len(client.strip().splitlines()) <= 22


def test_the_client_flies_a_batch(tmp_path):
    ns: dict = {}
    exec(compile(BLOCKS[0], "docs/campaigns.md", "exec"), ns)
    db = str(tmp_path / "c.sqlite")
    plant = FirstOrderToyPlant(fail_u_above=0.8)  # settings above 0.8 crash the model
    with Campaign.init("doc", TOY, db=db) as c:
        batch = c.suggest()
    crashes = []
    for a in batch:
        session = plant.start(a.design)

        def measure(control, settle_s, perform_s, session=session):
            res = session.run_window(control, settle_s, perform_s)
            if not res.success:
                crashes.append(res.message)
                raise RuntimeError(res.message)
            return res.cost

        done = ns["fly"]("doc", a.id, measure, db=db)
        assert done["done"] is True
    with Campaign.load("doc", db=db) as c:
        st = c.status()
        windows = [w for a in batch for w in c.store.windows(a.id)]
    assert st["designs"]["pending"] + st["designs"]["running"] == 0
    assert st["designs"]["complete"] + st["designs"]["failed"] == 2
    assert [w.message for w in windows if not w.success] == crashes
    assert all(w.control["u"] > 0.8 for w in windows if not w.success)


def test_the_python_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code = BLOCKS[1].replace('"examples/campaign/toy-space.toml"', repr(str(TOY)))
    exec(compile(code, "docs/campaigns.md", "exec"), {})
    best = capsys.readouterr().out
    with Campaign.load("toy", db=tmp_path / "toy.sqlite") as c:
        st = c.status()
    assert st["stopped"] and str(st["best"]["cost"]) in best


def _client():
    ns: dict = {}
    exec(compile(BLOCKS[0], "docs/campaigns.md", "exec"), ns)
    return ns["fly"]


def _campaign(tmp_path):
    db = str(tmp_path / "c.sqlite")
    with Campaign.init("doc", TOY, db=db) as c:
        batch = c.suggest()
    return db, batch


def test_the_client_fails_a_window_whose_cost_is_nan(tmp_path):
    """``json.dumps(float("nan"))`` writes ``NaN``, which the tuner refuses: the client sends
    such a window as failed instead, and the flight ends with its done line."""
    fly = _client()
    db, batch = _campaign(tmp_path)
    session = FirstOrderToyPlant().start(batch[0].design)
    calls = []

    def measure(control, settle_s, perform_s):
        calls.append(control)
        return float("nan") if len(calls) == 2 else session.run_window(control, 5, 5).cost

    done = fly("doc", batch[0].id, measure, db=db)
    assert done["done"] is True
    with Campaign.load("doc", db=db) as c:
        windows = c.store.windows(batch[0].id)
        state = c.design(batch[0].id).state.value
    assert [w.success for w in windows][:2] == [True, False]  # no restarts: the flight ends
    assert len(windows) == 2 and state == "complete"
    assert windows[1].message.startswith("Out of range float values")


def test_the_client_raises_on_a_refused_answer_and_nothing_is_recorded(tmp_path):
    """A cost beyond the optimizer's limit is refused; the tuner says so on stdout too, so a
    client that reads one stream stops instead of waiting for ever."""
    fly = _client()
    db, batch = _campaign(tmp_path)
    with pytest.raises(RuntimeError, match=r"design 1: cost: 1e\+200 is beyond the limit"):
        fly("doc", batch[0].id, lambda control, settle_s, perform_s: 1e200, db=db)
    with Campaign.load("doc", db=db) as c:
        assert c.store.windows(batch[0].id) == []
        assert not c.design(batch[0].id).state.final


def test_the_client_raises_when_the_tuner_refuses_to_start(tmp_path):
    fly = _client()
    db, _ = _campaign(tmp_path)
    with pytest.raises(RuntimeError, match="design 999: exit 2"):
        fly("doc", 999, lambda control, settle_s, perform_s: 1.0, db=db)


@pytest.mark.parametrize(
    ("ending", "expected"),
    [("os.kill(os.getpid(), signal.SIGKILL)", "exit -9"), ("sys.exit(0)", "exit 0")],
)
def test_the_client_raises_when_the_tuner_ends_without_done(
    tmp_path, monkeypatch, ending, expected
):
    """A tuner that dies mid-flight, or ends without a done line, is not a result: the last
    request is never returned as one."""
    fake = tmp_path / "bin" / "codesign-bo"
    fake.parent.mkdir()
    fake.write_text(
        f"#!{sys.executable}\nimport json, os, signal, sys\n"
        'print(json.dumps({"window": 0, "control": {"u": 0.5}, "settle_s": 1, "perform_s": 1}))\n'
        f"sys.stdout.flush()\nsys.stdin.readline()\n{ending}\n"
    )
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake.parent}{os.pathsep}{os.environ['PATH']}")
    fly = _client()
    with pytest.raises(RuntimeError, match=f"design 1: {expected}$"):
        fly("doc", 1, lambda control, settle_s, perform_s: 1.0, db=str(tmp_path / "x.sqlite"))


def test_the_simulator_example_runs(capsys):
    (code,) = [b for b in BLOCKS if "simulator=FirstOrderToyPlant()" in b]
    code = code.replace('"examples/campaign/toy-space.toml"', repr(str(TOY)))
    exec(compile(code, "docs/campaigns.md", "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 3 and "'designs': 6" in out[-1] and "'flights': 2" in out[-1]
