"""One writer per output folder: OutputLock refuses a second holder at once, names the first,
and takes over a lock whose holder died."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from codesign_bo.errors import InvalidInputError
from codesign_bo.locking import LOCK_NAME, LockedError, OutputLock

_HOLD = """
import sys, time
from codesign_bo.locking import OutputLock
lock = OutputLock.folder(sys.argv[1], command="holder of the test").acquire()
print("held", flush=True)
time.sleep(600)
"""


def _holder(folder):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(folder)], stdout=subprocess.PIPE, text=True, env=env
    )
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_writer_is_refused_at_once_naming_the_holder(tmp_path):
    proc = _holder(tmp_path)
    try:
        t = time.monotonic()
        with pytest.raises(LockedError) as info:
            OutputLock.folder(tmp_path, command="second").acquire()
        assert time.monotonic() - t < 1.0  # refused, not waiting
        err = info.value
        assert err.field == "out" and err.holder["pid"] == proc.pid
        assert f"process {proc.pid} on " in str(err) and "holder of the test" in str(err)
        assert str(tmp_path) in str(err)
        assert "\n" not in str(err)
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()


def test_a_lock_left_by_a_killed_process_is_taken_over(tmp_path):
    proc = _holder(tmp_path)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    with OutputLock.folder(tmp_path, command="after the crash") as lock:
        assert lock.previous is not None and lock.previous["pid"] == proc.pid
        note = json.loads((tmp_path / LOCK_NAME).read_text())
        assert note["pid"] == os.getpid() and note["command"] == "after the crash"
    # a clean release removes the file: the next holder sees no previous one
    assert not (tmp_path / LOCK_NAME).exists()
    with OutputLock.folder(tmp_path) as lock:
        assert lock.previous is None
    assert list(tmp_path.iterdir()) == []


def test_releasing_deletes_the_file_yet_never_lets_two_hold_it(tmp_path):
    """Threads take and release one lock as fast as they can (each take opens the file
    anew, a separate flock): a taker that opened the file just before its holder deleted it
    must not count as holding it, so at most one thread is ever inside."""
    import threading

    inside, most, taken = [0], [0], [0]
    guard = threading.Lock()
    # each thread keeps trying until it has held the lock 10 times, however the threads are
    # scheduled (a loaded machine makes fewer attempts succeed); the deadline only stops a
    # lock that could never be taken from hanging the suite
    deadline = time.monotonic() + 120

    def worker() -> None:
        held = 0
        while held < 10 and time.monotonic() < deadline:
            try:
                lock = OutputLock.store_run(tmp_path / "s.sqlite", "r", command="t").acquire()
            except LockedError:
                continue
            held += 1
            with guard:
                inside[0] += 1
                most[0] = max(most[0], inside[0])
                taken[0] += 1
            time.sleep(0)
            with guard:
                inside[0] -= 1
            lock.release()

    threads = [threading.Thread(target=worker) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert most[0] == 1 and taken[0] == 60
    assert list(tmp_path.iterdir()) == []


def test_store_run_locks_are_per_run(tmp_path):
    store = tmp_path / "runs.sqlite"
    with OutputLock.store_run(store, "batch-1"):
        with OutputLock.store_run(store, "batch-3"):  # another run of the same store: free
            pass
        with pytest.raises(LockedError) as info:
            OutputLock.store_run(store, "batch-1").acquire()
        assert info.value.field == "run"


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into read-only folders")
def test_a_read_only_folder_is_a_clear_error(tmp_path):
    tmp_path.chmod(0o500)
    try:
        with pytest.raises(InvalidInputError, match="cannot create the lock file"):
            OutputLock.folder(tmp_path).acquire()
    finally:
        tmp_path.chmod(0o700)


def test_a_missing_folder_is_a_clear_error(tmp_path):
    with pytest.raises(InvalidInputError, match="cannot create the lock file"):
        OutputLock.folder(tmp_path / "missing").acquire()


@pytest.mark.parametrize("run", ["sim-informed/b4/s0", "../escape", "a" * 400, "lab b4: ü"])
def test_any_run_name_gives_one_lock_beside_the_store(tmp_path, run):
    store = tmp_path / "runs.sqlite"
    lock = OutputLock.store_run(store, run)
    assert lock.path.parent == tmp_path and len(lock.path.name.encode()) <= 255
    with lock:
        assert [p.name for p in tmp_path.iterdir()] == [lock.path.name]
        with pytest.raises(LockedError):
            OutputLock.store_run(store, run).acquire()
        with OutputLock.store_run(store, run + "x"):  # another name: another lock
            pass
    assert list(tmp_path.iterdir()) == []


def test_a_stored_run_whose_name_has_a_slash_runs_and_resumes(tmp_path):
    from codesign_bo import ConvergenceRule, NestedCoDesign, WindowSchedule
    from codesign_bo.plants.toy import FirstOrderToyPlant
    from codesign_bo.store import Store

    def codesign():
        return NestedCoDesign(
            FirstOrderToyPlant(),
            batch_size=2,
            schedule=WindowSchedule(settle_s=5.0, perform_s=5.0, experiment_s=50.0),
            executor="serial",
            store=tmp_path / "runs.sqlite",
            run_name="lab/b2/s0",
            convergence=ConvergenceRule(epsilon=1e-3, relative=True, max_iterations=1),
            seed=0,
        )

    first = codesign().run()
    again = codesign().run(resume=True)
    assert (again.best_design, again.best_cost) == (first.best_design, first.best_cost)
    with Store(tmp_path / "runs.sqlite") as store:
        assert store.find_run("lab/b2/s0") is not None
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".lock") == []
