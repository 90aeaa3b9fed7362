"""One campaign, several lab PCs: backups taken while a tuner flies, the network-share rule,
a resumed tuner that tolerates last-digit differences, and campaign names that stay plain."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from typer.testing import CliRunner

from codesign_bo.campaign import Campaign
from codesign_bo.campaign.protocol import LabHungUp
from codesign_bo.cli import app
from codesign_bo.errors import InvalidInputError, StateError
from codesign_bo.filesystems import ALLOW_ENV, check_local, network_filesystem
from codesign_bo.plants.toy import FirstOrderToyPlant
from codesign_bo.store import Store

TOY = Path(__file__).resolve().parents[1] / "examples" / "campaign" / "toy-space.toml"
runner = CliRunner()


def _windows(db: Path, design: int) -> list[tuple]:
    conn = sqlite3.connect(db)
    try:
        rows = conn.execute(
            "SELECT k, control, cost, success FROM windows WHERE evaluation_id = ? ORDER BY k",
            (design,),
        ).fetchall()
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        return rows
    finally:
        conn.close()


# --------------------------------------------------------------------------- backup
def test_a_backup_taken_while_a_tuner_flies_is_consistent(tmp_path):
    """A real ``campaign tune`` process flies design 1; after every answered window a backup
    is taken (and more backups run in a thread all the while): each copy is a sound campaign
    file holding exactly the windows committed when it was taken, a prefix of the flight."""
    db = tmp_path / "c.sqlite"
    with Campaign.init("lab", TOY, db=db) as c:
        (a, other) = c.suggest()
    session = FirstOrderToyPlant().start(a.design)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    tuner = subprocess.Popen(
        [sys.executable, "-m", "codesign_bo", "campaign", "tune", "lab"]
        + ["--design", str(a.id), "--db", str(db)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    copies: list[tuple[Path, int | None]] = []  # (copy, windows committed when it was taken)
    stop = threading.Event()

    def keep_backing_up() -> None:  # the API in this thread (CliRunner swaps sys.stdout)
        i = 0
        while not stop.is_set():
            i += 1
            target = tmp_path / f"bg-{i}.sqlite"
            with Campaign.load("lab", db=db, read_only=True) as c:
                c.store.backup(target, run=c.run_id)
            copies.append((target, None))

    bg = threading.Thread(target=keep_backing_up)
    bg.start()
    try:
        for line in tuner.stdout:
            msg = json.loads(line)
            if msg.get("done"):
                break
            k = msg["window"]
            # windows 0..k-1 are committed and the tuner waits for window k: back it up now
            target = tmp_path / f"at-{k}.sqlite"
            r = runner.invoke(
                app, ["campaign", "backup", "lab", "--to", str(target), "--db", str(db)]
            )
            assert r.exit_code == 0 and "copied to" in r.stdout, r.output
            copies.append((target, k))
            res = session.run_window(msg["control"], msg["settle_s"], msg["perform_s"])
            tuner.stdin.write(json.dumps({"window": k, "cost": res.cost}) + "\n")
            tuner.stdin.flush()
        tuner.stdin.close()
        assert tuner.wait(timeout=60) == 0
    finally:
        stop.set()
        bg.join()
        if tuner.poll() is None:
            tuner.kill()
    final = _windows(db, a.id)
    assert len(final) >= 2
    at = [(p, k) for p, k in copies if k is not None]
    assert [k for _, k in at] == list(range(len(final)))
    for p, k in copies:
        got = _windows(p, a.id)
        assert got == final[: len(got)]  # a prefix of the flight, exactly as committed
        if k is not None:
            assert len(got) == k
        with Campaign.load("lab", db=p) as copy:  # a campaign file of its own
            assert {x["id"] for x in copy.status()["pending"]} >= {other.id}
    assert len(copies) > len(at)  # the thread's backups ran during the flight too
    leftovers = {x.name for x in tmp_path.iterdir()} - {p.name for p, _ in copies} - {"c.sqlite"}
    assert not {n for n in leftovers if "backup" in n or n.endswith((".tmp", "-journal"))}


def test_a_backup_holds_only_its_campaign_and_never_overwrites_the_store(tmp_path):
    db = tmp_path / "c.sqlite"
    with Campaign.init("one", TOY, db=db) as c:
        c.suggest()
    Campaign.init("two", TOY, db=db).close()
    r = runner.invoke(
        app, ["campaign", "backup", "one", "--to", str(tmp_path / "b.sqlite"), "--db", str(db)]
    )
    assert r.exit_code == 0, r.output
    with Store(tmp_path / "b.sqlite") as copy:
        assert [x.name for x in copy.runs()] == ["one"]
        assert len(copy.evaluations("one")) == 2
    before = db.read_bytes()
    r = runner.invoke(app, ["campaign", "backup", "one", "--to", str(db), "--db", str(db)])
    assert r.exit_code == 2 and r.stderr == "error: --to: is the store itself; give another file\n"
    assert db.read_bytes() == before
    r = runner.invoke(
        app,
        ["campaign", "backup", "one", "--to", str(tmp_path / "no" / "b.sqlite"), "--db", str(db)],
    )
    assert r.exit_code == 2 and r.stderr.startswith("error: --to: folder ")


# --------------------------------------------------------------------------- network shares
MOUNTS = """/dev/sda1 / ext4 rw 0 0
srv:/export/lab {share} nfs4 rw,relatime 0 0
//nas/lab\\040data {smb} cifs rw 0 0
"""


def test_network_file_systems_are_told_from_the_mount_table(tmp_path):
    share, smb = tmp_path / "share", tmp_path / "lab data"
    mounts = MOUNTS.format(share=share, smb=str(smb).replace(" ", "\\040"))
    assert network_filesystem(share / "c.sqlite", mounts) == "nfs4"
    assert network_filesystem(share / "deeper" / "c.sqlite", mounts) == "nfs4"
    assert network_filesystem(smb / "c.sqlite", mounts) == "cifs"  # \040 is a space
    assert network_filesystem(tmp_path / "share2" / "c.sqlite", mounts) is None
    assert network_filesystem(tmp_path / "c.sqlite", mounts) is None
    # a local file system mounted inside the share is local again (the longest mount wins)
    inner = mounts + f"/dev/sdb1 {share / 'local'} ext4 rw 0 0\n"
    assert network_filesystem(share / "local" / "c.sqlite", inner) is None
    # a symbolic link is followed to where the file really is
    share.mkdir()
    (tmp_path / "link").symlink_to(share)
    assert network_filesystem(tmp_path / "link" / "c.sqlite", mounts) == "nfs4"
    with pytest.raises(InvalidInputError, match=r"network file system \(nfs4\)"):
        check_local(share / "c.sqlite", mounts=mounts)


def test_no_mount_table_means_no_refusal(tmp_path, monkeypatch):
    monkeypatch.setattr("codesign_bo.filesystems._MOUNTS", str(tmp_path / "none"))
    assert network_filesystem(tmp_path / "c.sqlite") is None


@pytest.fixture
def on_a_share(tmp_path, monkeypatch):
    """A campaign in ``tmp_path/share``, which the mount table says is an NFS share."""
    share = tmp_path / "share"
    share.mkdir()
    db = share / "c.sqlite"
    with Campaign.init("lab", TOY, db=db) as c:
        a, _ = c.suggest()
        c.tune(a.id, FirstOrderToyPlant().start(a.design))
    table = tmp_path / "mounts"
    table.write_text(f"/dev/sda1 / ext4 rw 0 0\nsrv:/lab {share} nfs rw 0 0\n")
    monkeypatch.setattr("codesign_bo.filesystems._MOUNTS", str(table))
    monkeypatch.delenv(ALLOW_ENV, raising=False)
    (tmp_path / "r.csv").write_text("id,cost\n2,1.5\n")
    return db


WRITERS = [
    ["init", "lab2", "--space", str(TOY)],
    ["init", "lab", "--space", str(TOY)],
    ["suggest", "lab"],
    ["tune", "lab", "--design", "2"],
    ["record", "lab", "{tmp}/r.csv"],
    ["retry", "lab", "--design", "1"],
]


@pytest.mark.parametrize("args", WRITERS, ids=lambda a: " ".join(a[:2]))
def test_commands_that_write_refuse_a_campaign_file_on_a_share(on_a_share, tmp_path, args):
    before = on_a_share.read_bytes()
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args]
    r = runner.invoke(app, ["campaign", *argv, "--db", str(on_a_share)], input="")
    assert r.exit_code == 2 and r.stdout == "", r.output
    assert r.stderr.splitlines() == [r.stderr.strip()]
    # the path as given, or shortened in the middle when it is long (a deep temporary folder)
    head, tail = r.stderr.split(" is on a network file system (nfs)", 1)
    shown = head.removeprefix("error: --db: ").strip("'")
    assert head.startswith("error: --db: '") and tail
    assert shown == str(on_a_share) or (
        "..." in shown
        and str(on_a_share).startswith(shown.split("...")[0])
        and str(on_a_share).endswith(shown.split("...")[-1])
    )
    assert "one lab PC" in r.stderr and "campaign backup NAME --to FILE" in r.stderr
    assert on_a_share.read_bytes() == before
    assert sorted(p.name for p in on_a_share.parent.iterdir()) == ["c.sqlite"]


def test_commands_that_read_still_open_a_file_on_a_share(on_a_share, tmp_path):
    for args in (
        ["status", "lab", "--json"],
        ["export", "lab", "--format", "json"],
        ["backup", "lab", "--to", str(tmp_path / "copy.sqlite")],
    ):
        r = runner.invoke(app, ["campaign", *args, "--db", str(on_a_share)])
        assert r.exit_code == 0, (args, r.output)
    assert (
        json.loads(
            runner.invoke(
                app, ["campaign", "status", "lab", "--json", "--db", str(on_a_share)]
            ).stdout
        )["designs"]["complete"]
        == 1
    )
    # the copy, on a local disk, is a campaign file the commands that write accept
    r = runner.invoke(app, ["campaign", "suggest", "lab", "--db", str(tmp_path / "copy.sqlite")])
    assert r.exit_code == 0, r.output


def test_the_escape_hatch_lets_one_machine_write_on_a_share(on_a_share, monkeypatch):
    monkeypatch.setenv(ALLOW_ENV, "1")
    r = runner.invoke(app, ["campaign", "suggest", "lab", "--db", str(on_a_share)])
    assert r.exit_code == 0, r.output


# --------------------------------------------------------------------------- resumed tuner
class Stops:
    """A toy flight that hangs up after ``n`` windows (the tuner is left mid-flight)."""

    def __init__(self, design, n: int | None) -> None:
        self.session, self.n, self.flown = FirstOrderToyPlant().start(design), n, 0

    def run_window(self, control, settle_s, perform_s):
        if self.n is not None and self.flown == self.n:
            raise LabHungUp("stop")
        self.flown += 1
        return self.session.run_window(control, settle_s, perform_s)

    def close(self) -> None:
        pass


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """A campaign whose design 1 flew 3 windows, and the result of resuming it as stored."""
    d = tmp_path_factory.mktemp("replay")
    with Campaign.init("lab", TOY, db=d / "cut.sqlite") as c:
        a, _ = c.suggest()
        with pytest.raises(LabHungUp):
            c.tune(a.id, Stops(a.design, 3))
    shutil.copy(d / "cut.sqlite", d / "as-stored.sqlite")
    with Campaign.load("lab", db=d / "as-stored.sqlite") as c:
        resumed = c.tune(a.id, Stops(a.design, None))
    return d / "cut.sqlite", a, resumed


def _nudge(db: Path, k: int, delta: float) -> None:
    """Move window k's stored setting by ``delta`` (as another machine's last digits)."""
    conn = sqlite3.connect(db)
    with conn:
        (text,) = conn.execute("SELECT control FROM windows WHERE k = ?", (k,)).fetchone()
        control = {n: v + delta for n, v in json.loads(text).items()}
        conn.execute("UPDATE windows SET control = ? WHERE k = ?", (json.dumps(control), k))
    conn.close()


@pytest.mark.parametrize("k", [0, 2])  # a space-filling window, and one the GP chose
def test_a_resumed_tuner_accepts_settings_that_differ_in_their_last_digits(
    interrupted, tmp_path, k
):
    cut, a, resumed = interrupted
    db = tmp_path / "c.sqlite"
    shutil.copy(cut, db)
    _nudge(db, k, 3e-10)  # far below 1e-6 of the range [0, 1], far above float rounding
    stored = _windows(db, a.id)
    with Campaign.load("lab", db=db) as c:
        done = c.tune(a.id, Stops(a.design, None))
        summary = c.design(a.id).result
    assert summary["replayed_windows"] == 3
    assert _windows(db, a.id)[:3] == stored  # the stored windows are kept as they are
    assert done == resumed  # the flight goes on exactly as from the settings asked again


def test_a_resumed_tuner_refuses_windows_that_are_not_its_own(interrupted, tmp_path):
    cut, a, _ = interrupted
    db = tmp_path / "c.sqlite"
    shutil.copy(cut, db)
    _nudge(db, 1, 1e-3)
    stored = _windows(db, a.id)
    with (
        Campaign.load("lab", db=db) as c,
        pytest.raises(StateError, match="window 1 was committed"),
    ):
        c.tune(a.id, Stops(a.design, None))
    assert _windows(db, a.id) == stored


# --------------------------------------------------------------------------- names
BAD_NAMES = ["a/b", "..", ".hidden", "x/../../../escaped", "a\nb", "tab\there", "", " a", "é"]
BAD_NAMES += ["x" * 65, "x" * 20000, "a b", "a\x00b", "a\\b", "nul\x7f"]


@pytest.mark.parametrize("name", BAD_NAMES, ids=lambda n: repr(n)[:20])
def test_campaign_names_are_refused_in_one_line(tmp_path, name):
    db = tmp_path / "c.sqlite"
    r = runner.invoke(app, ["campaign", "init", name, "--space", str(TOY), "--db", str(db)])
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert r.stderr.splitlines() == [r.stderr.strip()] and len(r.stderr) < 400
    assert r.stderr.startswith("error: name: ") and "letters A-Z a-z, digits" in r.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ["bat", "bat-2026.v2", "B_1", "x" * 64, "9"])
def test_plain_names_are_accepted(tmp_path, name):
    r = runner.invoke(
        app, ["campaign", "init", name, "--space", str(TOY), "--db", str(tmp_path / "c.sqlite")]
    )
    assert r.exit_code == 0, r.output


def test_a_stored_name_that_breaks_the_rule_opens_read_only(tmp_path):
    """A campaign an older version stored as ``x/../y\\nz`` is shown (with repr) by the
    commands that read; those that write refuse it in one line, and no lock file is made."""
    db = tmp_path / "c.sqlite"
    with Campaign.init("ok", TOY, db=db) as c:
        a, _ = c.suggest()
    bad = "x/../y\nz"
    conn = sqlite3.connect(db)
    with conn:
        conn.execute("UPDATE runs SET name = ? WHERE name = 'ok'", (bad,))
    conn.close()
    r = runner.invoke(app, ["campaign", "status", bad, "--db", str(db)])
    assert r.exit_code == 0 and r.stdout.startswith(f"campaign {bad!r}: 1 batch(es)"), r.output
    assert (
        runner.invoke(
            app, ["campaign", "export", bad, "--format", "json", "--db", str(db)]
        ).exit_code
        == 0
    )
    r = runner.invoke(
        app, ["campaign", "backup", bad, "--to", str(tmp_path / "b.sqlite"), "--db", str(db)]
    )
    assert r.exit_code == 0 and r.stdout.startswith(f"campaign {bad!r} copied"), r.output
    for args in (["tune", bad, "--design", str(a.id)], ["suggest", bad]):
        r = runner.invoke(app, ["campaign", *args, "--db", str(db)], input="")
        assert r.exit_code == 2 and r.stderr.splitlines() == [r.stderr.strip()], r.output
        assert r.stderr.startswith(f"error: name: {bad!r} is not a campaign name")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.sqlite", "c.sqlite"]
    # an unknown name lists the stored ones with repr: one line, whatever they hold
    r = runner.invoke(app, ["campaign", "status", "nope", "--db", str(db)])
    assert r.exit_code == 2 and r.stderr.splitlines() == [r.stderr.strip()]
    assert f"campaigns there: {bad!r}" in r.stderr


@pytest.mark.skipif(sys.platform != "linux", reason="needs RLIMIT_FSIZE")
def test_a_backup_that_cannot_be_written_is_one_line_and_leaves_the_old_copy(tmp_path):
    """The file-size limit plays a full disk: the copy's writes fail part way."""
    import resource
    import signal

    db = tmp_path / "c.sqlite"
    with Campaign.init("lab", TOY, db=db) as c:
        c.suggest()
    old = tmp_path / "b.sqlite"
    old.write_text("yesterday's copy")
    size = db.stat().st_size

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write beyond the limit fails instead
        resource.setrlimit(resource.RLIMIT_FSIZE, (size - 8192, size - 8192))

    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    r = subprocess.run(
        [sys.executable, "-m", "codesign_bo", "campaign", "backup", "lab", "--to", str(old)]
        + ["--db", str(db)],
        preexec_fn=limit,
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert r.returncode == 2 and r.stdout == "", r.stderr
    assert r.stderr.startswith(f"error: --to: cannot write {str(old)!r}: ")
    assert len(r.stderr.splitlines()) == 1
    assert old.read_text() == "yesterday's copy"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.sqlite", "c.sqlite"]


def test_a_batch_file_the_disk_cannot_hold_is_one_line_and_asking_again_gives_it(
    tmp_path, monkeypatch
):
    import errno

    db, out = tmp_path / "c.sqlite", tmp_path / "batch.csv"
    Campaign.init("lab", TOY, db=db).close()
    real = Path.write_text

    def full(self, *args, **kwargs):
        if self.name.startswith(".batch.csv."):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", full)
    argv = ["campaign", "suggest", "lab", "--out", str(out), "--db", str(db)]
    r = runner.invoke(app, argv)
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert r.stderr.startswith(f"error: --out: cannot write {str(out)!r}: No space left")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.sqlite"]
    monkeypatch.setattr(Path, "write_text", real)
    r = runner.invoke(app, argv)
    assert r.exit_code == 0, r.output
    with Campaign.load("lab", db=db) as c:
        ids = [a.id for a in c.suggest()]
    assert [int(line.split(",")[0]) for line in out.read_text().splitlines()[1:]] == ids
