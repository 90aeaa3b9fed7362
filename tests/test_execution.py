"""Executors: serial, process pool and Dask give the same results and surface task exceptions."""

from __future__ import annotations

import importlib.util
import math
import os
import subprocess
import sys
from concurrent.futures import Future

import pytest

from codesign_bo import InvalidInputError
from codesign_bo.execution import DaskExecutor, SerialExecutor, available_cores, make_executor

HAS_DASK = importlib.util.find_spec("distributed") is not None
INPUTS = [0.0, 0.1, 1.0 / 3.0, 2.5, -7.25, 1e-300, 123456.789]


def pure(x: float) -> tuple[float, float]:
    """Deterministic, float-exact: results from any process must be bit-identical."""
    return (math.sin(x) * math.exp(-abs(x)), x**3 - 2 * x)


class TaskFailed(RuntimeError):
    pass


def fails_on_negative(x: float) -> float:
    if x < 0:
        raise TaskFailed(f"negative input {x}")
    return x * 2


def thread_cap(_: int) -> str | None:
    return os.environ.get("OMP_NUM_THREADS")


EXPECTED = [pure(x) for x in INPUTS]

KINDS = [
    "serial",
    "process",
    pytest.param("dask", marks=pytest.mark.skipif(not HAS_DASK, reason="dask not installed")),
]


# Worker processes are expensive to start (each imports the package, torch included), so each
# kind gets one executor per module, shared by the tests.
@pytest.fixture(scope="module")
def process_executor():
    with make_executor("process", workers=2) as ex:
        yield ex


@pytest.fixture(scope="module")
def dask_executor():
    with make_executor("dask", workers=2) as ex:
        yield ex
    # leaving the block closed what make_executor created
    assert ex.client.status in ("closed", "closing")
    assert ex.cluster.status.name in ("closed", "closing")


@pytest.fixture(scope="module", params=KINDS)
def executor(request):
    if request.param == "serial":
        with make_executor("serial") as ex:
            yield ex
    else:
        yield request.getfixturevalue(f"{request.param}_executor")


def test_map_gives_identical_results(executor):
    assert list(executor.map(pure, INPUTS)) == EXPECTED


def test_submit_gives_identical_results(executor):
    futures = [executor.submit(pure, x) for x in INPUTS]
    assert [f.result(timeout=60) for f in futures] == EXPECTED


def test_task_exception_surfaces_as_the_tasks_exception(executor):
    ok = executor.submit(fails_on_negative, 3.0)
    bad = executor.submit(fails_on_negative, -1.0)
    assert ok.result(timeout=60) == 6.0
    exc = bad.exception(timeout=60)
    assert isinstance(exc, TaskFailed)
    assert "negative input -1.0" in str(exc)
    with pytest.raises(TaskFailed):
        bad.result()
    # the executor keeps working after a failed task
    assert executor.submit(fails_on_negative, 1.5).result(timeout=60) == 3.0


def test_serial_runs_at_submit_time():
    calls = []
    ex = SerialExecutor()
    fut = ex.submit(calls.append, 1)
    assert calls == [1] and isinstance(fut, Future) and fut.done()
    ex.shutdown()
    with pytest.raises(RuntimeError):
        ex.submit(calls.append, 2)


def test_process_workers_cap_threads(process_executor):
    caps = set(process_executor.map(thread_cap, range(4)))
    assert caps == {os.environ.get("OMP_NUM_THREADS", "1")}
    assert available_cores() >= 1


def test_process_pool_context_manager_shuts_down():
    with make_executor("process", workers=1) as ex:  # its worker started and stopped
        pass
    with pytest.raises(RuntimeError):
        ex.submit(pure, 1.0)


_WORKER_MODULE = """
import atexit, logging, logging.handlers, pathlib, sys

def task(folder):
    print("unflushed output of a worker")  # a pipe: block-buffered, not yet written
    log = logging.getLogger("plant")
    log.addHandler(logging.FileHandler(pathlib.Path(folder) / "plant.log"))
    log.warning("window 3 done")
    # a buffered handler writes only when flushed or closed: at logging's shutdown
    buffered = logging.handlers.MemoryHandler(
        capacity=1000, target=logging.FileHandler(pathlib.Path(folder) / "buffered.log")
    )
    logging.getLogger("rig").addHandler(buffered)
    logging.getLogger("rig").warning("tension ok")
    atexit.register(lambda: (pathlib.Path(folder) / "atexit.txt").write_text("ran"))
    return 42
"""

_MAIN_SCRIPT = """
import sys
from codesign_bo.execution import make_executor
from worker_tasks import task

if __name__ == "__main__":
    with make_executor("process", workers=1, fast_exit=True) as ex:
        print("result", ex.submit(task, sys.argv[1]).result(), flush=True)
"""


def test_process_workers_exit_without_losing_output(tmp_path):
    # fast_exit: workers leave by os._exit after their exit handlers; what they printed, logged
    # or registered to run at exit must still happen
    (tmp_path / "worker_tasks.py").write_text(_WORKER_MODULE)
    (tmp_path / "main.py").write_text(_MAIN_SCRIPT)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    done = subprocess.run(
        [sys.executable, "main.py", str(tmp_path)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "result 42" in done.stdout
    assert "unflushed output of a worker" in done.stdout
    assert (tmp_path / "plant.log").read_text().strip() == "window 3 done"
    assert (tmp_path / "buffered.log").read_text().strip() == "tension ok"
    assert (tmp_path / "atexit.txt").read_text() == "ran"


class _Fake:
    def __init__(self, log, name):
        self.log, self.name = log, name

    def close(self):
        self.log.append(f"{self.name}.close")

    def shutdown(self, wait=True):
        self.log.append(f"{self.name}.shutdown")

    def get_executor(self, pure):
        assert pure is False  # a stochastic evaluation submitted twice must run twice
        return _Fake(self.log, "executor")


def test_dask_executor_shutdown_closes_what_it_owns_once():
    log = []
    with DaskExecutor(_Fake(log, "client"), _Fake(log, "cluster")):
        pass
    assert log == ["executor.shutdown", "client.close", "cluster.close"]
    log.clear()
    ex = DaskExecutor(_Fake(log, "client"))  # given an address: no cluster of its own
    ex.shutdown()
    ex.shutdown()
    assert log == ["executor.shutdown", "client.close"]


@pytest.mark.skipif(not HAS_DASK, reason="dask not installed")
def test_dask_address_does_not_close_a_cluster_it_did_not_create(dask_executor):
    address = dask_executor.cluster.scheduler_address
    with make_executor("dask", address=address) as ex:
        assert list(ex.map(pure, INPUTS[:3])) == EXPECTED[:3]
        assert ex.cluster is None
    assert ex.client.status in ("closed", "closing")  # its own client is closed ...
    assert dask_executor.cluster.status.name == "running"  # ... the cluster is not
    assert dask_executor.submit(pure, 0.5).result(timeout=60) == pure(0.5)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"kind": "threads"}, "executor"),
        ({"kind": "serial", "workers": 2}, "workers"),
        ({"kind": "process", "workers": 0}, "workers"),
        ({"kind": "process", "address": "tcp://x:1"}, "address"),
        ({"kind": "process", "start_method": "fork"}, "start_method"),
    ],
)
def test_bad_arguments(kwargs, field):
    with pytest.raises(InvalidInputError) as err:
        make_executor(**kwargs)
    assert err.value.field == field


def test_missing_dask_is_a_clear_error(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_distributed(name, *args, **kwargs):
        if name == "distributed" or name.startswith("distributed."):
            raise ImportError("No module named 'distributed'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_distributed)
    with pytest.raises(InvalidInputError) as err:
        make_executor("dask")
    assert err.value.field == "executor"
    assert "dask" in str(err.value)


_HOLDER = """
import os, sys, time
from codesign_bo.execution import make_executor

if __name__ == "__main__":
    ex = make_executor(sys.argv[1], workers=2)
    if sys.argv[1] == "dask":
        pids = list(ex.client.run(os.getpid).values())
    else:
        for f in [ex.submit(time.sleep, 0.2) for _ in range(2)]:
            f.result()
        pids = [p.pid for p in ex._processes.values()]
    ex.submit(time.sleep, 600)  # a worker busy when the parent dies
    print(" ".join(map(str, pids)), flush=True)
    time.sleep(600)
"""


def _kill_holder(tmp_path, kind, sig):
    from _process_tools import start_in_group, wait_gone

    (tmp_path / "holder.py").write_text(_HOLDER)
    proc = start_in_group(
        [sys.executable, str(tmp_path / "holder.py"), kind], stdout=subprocess.PIPE, text=True
    )
    try:
        pids = [int(p) for p in proc.stdout.readline().split()]
        assert len(pids) == 2 and proc.pid not in pids
        proc.send_signal(sig)
        proc.wait(timeout=30)
        return pids, wait_gone(pids, timeout=5.0)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stdout.close()


@pytest.mark.parametrize("sig", ["SIGKILL", "SIGTERM"])
def test_process_pool_workers_die_with_their_parent(tmp_path, sig):
    import signal

    pids, left = _kill_holder(tmp_path, "process", getattr(signal, sig))
    assert left == [], f"workers {left} of {pids} outlived their parent ({sig}) by 5 s"


@pytest.mark.skipif(not HAS_DASK, reason="dask not installed")
def test_local_dask_workers_die_with_their_parent(tmp_path):
    import signal

    pids, left = _kill_holder(tmp_path, "dask", signal.SIGKILL)
    assert left == [], f"Dask workers {left} of {pids} outlived their parent by 5 s"


def test_die_with_parent_exits_when_the_parent_is_already_gone(tmp_path):
    # a worker whose parent died before its guards were armed leaves at once
    code = "from codesign_bo.execution import die_with_parent; die_with_parent(999999999)"
    done = subprocess.run([sys.executable, "-c", code], timeout=60)
    assert done.returncode == 1


def test_worker_limit_is_refused_with_the_figure_and_the_limit():
    from codesign_bo.execution import MAX_WORKERS

    with pytest.raises(InvalidInputError, match=f"1000000 is more than .* limit of {MAX_WORKERS}"):
        make_executor("process", workers=1_000_000)
