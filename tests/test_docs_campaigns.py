"""docs/campaigns.md: its plain-Python client flies designs through ``campaign tune``, and its
Python API example runs a campaign to its end."""

from __future__ import annotations

import re
from pathlib import Path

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
