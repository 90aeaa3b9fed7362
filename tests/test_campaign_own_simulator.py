"""A campaign whose simulator is the lab's own plant class: ``[simulator] plant =
"module:Class"`` (imported when first needed, from the CLI too), or a table without a plant
whose keys configure a simulator given in Python (``simulator=``).

The lab's class here is a subclass of the toy plant in a module written to a temporary
folder on ``sys.path``, so its simulated designs can be compared with the toy's own.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from codesign_bo.campaign import Campaign, CampaignSpec
from codesign_bo.cli import app
from codesign_bo.errors import InvalidInputError
from codesign_bo.plants.toy import FirstOrderToyPlant

ROOT = Path(__file__).resolve().parents[1]
TOY = (ROOT / "examples" / "campaign" / "toy-space.toml").read_text()
MODULE = '''
from codesign_bo.plants.toy import FirstOrderToyPlant


class LabModel(FirstOrderToyPlant):
    """The lab's own simulator (here: the toy plant under another name)."""


NOT_A_CLASS = 3


class Broken(FirstOrderToyPlant):
    def __init__(self, tau=1.0):
        raise RuntimeError("licence server not reachable")
'''
runner = CliRunner()


def cli(*args: str):
    return runner.invoke(app, list(args))


@pytest.fixture
def lab_module(tmp_path, monkeypatch):
    """``my_lab_sim`` importable (and forgotten again after the test)."""
    folder = tmp_path / "pkg"
    folder.mkdir()
    (folder / "my_lab_sim.py").write_text(MODULE)
    monkeypatch.syspath_prepend(str(folder))
    yield "my_lab_sim"
    sys.modules.pop("my_lab_sim", None)


def space(tmp_path: Path, table: str) -> Path:
    p = tmp_path / "space.toml"
    p.write_text(TOY + "\n[simulator]\n" + table + "\n")
    return p


def simulated(c: Campaign) -> list[tuple]:
    return sorted(
        (tuple(sorted(r["design"].items())), round(r["cost"], 12))
        for r in c.export().get("simulated", [])
        if r["state"] == "complete"
    )


def test_an_imported_class_simulates_from_the_cli_as_the_same_plant_named(tmp_path, lab_module):
    table = 'plant = "my_lab_sim:LabModel"\ndesigns = 4\n[simulator.settings]\ntau = 1.5'
    db = tmp_path / "c.sqlite"
    r = cli("campaign", "init", "c", "--space", str(space(tmp_path, table)), "--db", str(db))
    assert r.exit_code == 0, r.output
    r = cli("campaign", "simulate", "c", "--db", str(db))
    assert r.exit_code == 0, r.output
    with Campaign.load("c", db=db) as c:
        assert type(c.simulator).__name__ == "LabModel" and c.simulator.tau == 1.5
        mine = simulated(c)
    known = CampaignSpec.from_toml(
        TOY + '\n[simulator]\nplant = "toy"\ndesigns = 4\n[simulator.settings]\ntau = 1.5\n'
    )
    with Campaign.init("c", known, db=":memory:") as c:
        c.simulate()
        assert simulated(c) == mine and len(mine) == 4


def test_a_pc_without_the_module_reads_the_campaign_and_is_told_what_is_missing(
    tmp_path, lab_module, monkeypatch
):
    db = tmp_path / "c.sqlite"
    path = space(tmp_path, 'plant = "my_lab_sim:LabModel"\ndesigns = 3')
    assert cli("campaign", "init", "c", "--space", str(path), "--db", str(db)).exit_code == 0
    assert cli("campaign", "simulate", "c", "--db", str(db)).exit_code == 0
    monkeypatch.setattr(sys, "path", [p for p in sys.path if not p.endswith("pkg")])
    sys.modules.pop("my_lab_sim", None)
    r = cli("campaign", "status", "c", "--db", str(db), "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["simulated"]["designs"] == 3
    r = cli("campaign", "simulate", "c", "--db", str(db), "--designs", "5")
    assert r.exit_code == 2
    assert "error: simulator.plant: cannot import module 'my_lab_sim'" in r.output
    assert "PYTHONPATH" in r.output and "Traceback" not in r.output


def test_a_module_in_the_current_directory_is_found_as_python_m_finds_it(tmp_path, monkeypatch):
    """The ``codesign-bo`` command does not have the current directory on its path; a lab's
    module there is found all the same, by the process pool's workers too, and the path is
    left as it was where the module is not there either."""
    folder = tmp_path / "lab"
    folder.mkdir()
    (folder / "my_cwd_sim.py").write_text(MODULE)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", ".", str(folder))])
    monkeypatch.chdir(folder)
    db = tmp_path / "c.sqlite"
    path = space(tmp_path, 'plant = "my_cwd_sim:LabModel"\ndesigns = 4')
    try:
        assert cli("campaign", "init", "c", "--space", str(path), "--db", str(db)).exit_code == 0
        r = cli("campaign", "simulate", "c", "--db", str(db), "--workers", "2")
        assert r.exit_code == 0, r.output
        assert sys.path[-1] == str(folder)  # at the end: it shadows nothing installed
        with Campaign.load("c", db=db) as c:
            assert type(c.simulator).__module__ == "my_cwd_sim"
            assert len(simulated(c)) == 4
        before = list(sys.path)
        r = cli("campaign", "init", "d", "--space", str(space(tmp_path, 'plant = "nowhere_x:M"')))
        assert r.exit_code == 2 and "run the command in its folder" in r.output
        assert sys.path == before
    finally:
        sys.modules.pop("my_cwd_sim", None)


@pytest.mark.parametrize(
    ("table", "words"),
    [
        ('plant = "no_such_lab_module:Model"', "cannot import module 'no_such_lab_module'"),
        ('plant = "my_lab_sim:Nope"', "module 'my_lab_sim' has no 'Nope'"),
        ('plant = "my_lab_sim:NOT_A_CLASS"', "is not a class (got int)"),
        ('plant = "my_lab_sim:Broken"', "failed: RuntimeError: licence server not reachable"),
        (
            'plant = "my_lab_sim:LabModel"\n[simulator.settings]\nspeed = 2',
            "simulator.settings.speed: my_lab_sim:LabModel has no such setting; known: tau",
        ),
        (
            "designs = 3",
            "the [simulator] table names no plant, so the simulator is given in Python",
        ),
    ],
)
def test_init_refuses_a_simulator_it_cannot_build_and_stores_nothing(
    tmp_path, lab_module, table, words
):
    db = tmp_path / "c.sqlite"
    r = cli("campaign", "init", "c", "--space", str(space(tmp_path, table)), "--db", str(db))
    assert r.exit_code == 2, r.output
    assert words in r.output and "Traceback" not in r.output
    r = cli("campaign", "status", "c", "--db", str(db))
    assert r.exit_code != 0  # no campaign was stored


def test_a_table_without_a_plant_configures_the_python_simulator(tmp_path):
    """The trust keys (and the others) of a plant given in Python: the same trusted designs
    as the table that names the toy plant."""
    keys = "designs = 6\ntrust_tolerance = 0.5\ntrusted_designs = 10\n"
    db = tmp_path / "c.sqlite"
    runs = {}
    for name, table, sim in (
        ("python", keys, FirstOrderToyPlant()),
        ("named", 'plant = "toy"\n' + keys, None),
    ):
        spec = CampaignSpec.from_toml(TOY + "\n[simulator]\n" + table)
        with Campaign.init(name, spec, db=db, simulator=sim) as c:
            c.simulate()
            for a in c.suggest():
                c.tune(a.id, FirstOrderToyPlant(tau=2.0).start(a.design))
            trust = c.trust()
            assert trust["trusted"] is True and trust["simulated_now"] == 4
            runs[name] = (simulated(c), [a.design for a in c.suggest()])
    assert runs["python"] == runs["named"] and len(runs["python"][0]) > 10
    assert (
        "plant"
        not in CampaignSpec.from_toml(TOY + "\n[simulator]\n" + keys).to_mapping()["simulator"]
    )
    # reopened without its plant: read, but not simulated
    r = cli("campaign", "status", "python", "--db", str(db))
    assert r.exit_code == 0, r.output
    r = cli("campaign", "simulate", "python", "--db", str(db), "--designs", "12")
    assert r.exit_code == 2 and "pass simulator=plant to Campaign.init or Campaign.load" in r.output
    with pytest.raises(InvalidInputError, match="simulator.plant: the .simulator. table names"):
        Campaign.init("other", CampaignSpec.from_toml(TOY + "\n[simulator]\n" + keys), db=db)
    with Campaign.load("python", db=db, simulator=FirstOrderToyPlant()) as c:
        assert c.simulate(12)["designs"] == 2


def test_plant_class_refuses_what_is_neither_known_nor_an_import_path():
    from codesign_bo.campaign.simulator import plant_class

    for bad in ("cfd", 3, ""):
        with pytest.raises(
            InvalidInputError, match='simulator.plant: must be one of .*"module:Class"'
        ):
            plant_class(bad)
    assert plant_class("toy") is FirstOrderToyPlant
