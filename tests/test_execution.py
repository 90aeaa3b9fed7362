"""Executors: serial, process pool and Dask give the same results and surface task exceptions."""

from __future__ import annotations

import importlib.util
import math
import os
from concurrent.futures import Future

import pytest

from codesign_bo import InvalidInputError
from codesign_bo.execution import SerialExecutor, available_cores, make_executor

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


@pytest.fixture(scope="module")
def dask_executor():
    with make_executor("dask", workers=2) as ex:
        yield ex


@pytest.fixture(scope="module", params=KINDS)
def executor(request):
    if request.param == "dask":
        yield request.getfixturevalue("dask_executor")
        return
    with make_executor(request.param, workers=None if request.param == "serial" else 2) as ex:
        yield ex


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


def test_process_pool_caps_threads_and_shuts_down():
    with make_executor("process", workers=1) as ex:
        cap = ex.submit(thread_cap, 0).result(timeout=60)
        assert cap in ("1", os.environ.get("OMP_NUM_THREADS"))
    with pytest.raises(RuntimeError):  # leaving the block shut the pool down
        ex.submit(pure, 1.0)
    assert available_cores() >= 1


@pytest.mark.skipif(not HAS_DASK, reason="dask not installed")
def test_dask_context_manager_closes_cluster():
    with make_executor("dask", workers=1) as ex:
        assert ex.submit(pure, 2.0).result(timeout=60) == pure(2.0)
        client, cluster = ex.client, ex.cluster
    assert client.status in ("closed", "closing")
    assert cluster.status.name in ("closed", "closing")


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
