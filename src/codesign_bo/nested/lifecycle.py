"""What a co-design run holds while it runs: its store, its run lock and its executor.

:func:`run_resources` opens them in order (the store, the lock that keeps a second writer of
the same run out, the executor) and releases them in reverse order however the run ends;
:func:`check_stored_run` decides whether a stored run may be continued (it must exist only when
resuming, with the same settings).  The loop itself is
:class:`~codesign_bo.nested.codesign.NestedCoDesign`.

>>> from codesign_bo.store import Store
>>> with run_resources(None, "demo", "serial") as (store, executor):
...     store.path, executor.submit(sum, [1, 2]).result()
(':memory:', 3)
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator, Mapping
from concurrent.futures import Executor
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

from ..errors import InvalidInputError
from ..execution import make_executor
from ..locking import OutputLock
from ..settings import CoDesignSettings, differences, upgrade_config
from ..store import Store

__all__ = ["check_stored_run", "open_store", "plant_settings", "run_resources"]


def plant_settings(plant: Any) -> Any:
    """What identifies a plant's parameters in a run's config (a resumed run must match).

    A plant's own ``config()`` (JSON-able) if it has one; a dataclass's fields; otherwise
    its ``repr`` when that shows values rather than a memory address; else None (only the
    class is then checked on resume).
    """
    if callable(getattr(plant, "config", None)):
        return plant.config()
    if is_dataclass(plant) and not isinstance(plant, type):
        try:
            return json.loads(json.dumps(asdict(plant)))
        except (TypeError, ValueError):
            pass
    text = repr(plant)
    return None if " at 0x" in text else text


def open_store(store: Store | str | os.PathLike[str] | None) -> tuple[Store, bool]:
    """The store (default: in memory) and whether the caller owns it (and closes it)."""
    if store is None:
        return Store.memory(), True
    if isinstance(store, Store):
        return store, False
    Path(store).parent.mkdir(parents=True, exist_ok=True)
    return Store(store), True


@contextlib.contextmanager
def run_resources(
    store: Store | str | os.PathLike[str] | None,
    run_name: str,
    executor: str | Executor,
    workers: int | None = None,
    address: str | None = None,
) -> Iterator[tuple[Store, Executor]]:
    """The store, the run's lock (one writer per stored run: a second run of this name on this
    file is refused at once) and the executor, released in reverse order at the end.  A store
    or an executor passed in is the caller's and is neither closed nor shut down here."""
    with contextlib.ExitStack() as stack:
        opened, own_store = open_store(store)
        if own_store:
            stack.callback(opened.close)
        if opened.path != ":memory:":
            lock = OutputLock.store_run(opened.path, run_name).acquire()
            stack.callback(lock.release)
        if isinstance(executor, Executor):
            pool = executor
        else:
            pool = make_executor(executor, workers, address)  # type: ignore[arg-type]
            stack.callback(pool.shutdown, wait=True, cancel_futures=True)
        yield opened, pool


def check_stored_run(store: Store, run_name: str, config: Mapping[str, Any], resume: bool) -> Any:
    """The stored run ``run_name`` that a run with ``config`` would continue (None: a new one),
    checked without writing: it must not exist unless ``resume``, and a resumed run must have
    the same config.  A run stored before a setting existed matches when that setting is at
    its default (:meth:`~codesign_bo.settings.CoDesignSettings.default_config`)."""
    run = store.find_run(run_name)
    if run is not None and not resume:
        raise InvalidInputError(
            "run_name",
            f"the store already has a run {run_name!r}; "
            "pass resume=True (--resume) to continue it or choose another name",
        )
    if run is not None:
        stored = upgrade_config(run.config)
        defaults = CoDesignSettings.default_config()
        for k, v in defaults.items():
            stored.setdefault(k, v)
        strategy = stored.get("strategy")
        if isinstance(strategy, Mapping) and isinstance(strategy.get("simulator"), Mapping):
            # simulator settings added since the run was stored match at their defaults, or
            # at what such a run flew where the default came later (SIMULATOR_KEYS_ADDED)
            from .simulation import SIMULATOR_KEYS_ADDED, SimulatorSettings

            simulator = (
                SimulatorSettings().resolved() | SIMULATOR_KEYS_ADDED | dict(strategy["simulator"])
            )
            stored["strategy"] = dict(strategy) | {"simulator": simulator}
        if stored != dict(config):
            raise InvalidInputError(
                "resume",
                f"run {run_name!r} was made with other settings "
                f"({', '.join(differences(stored, config))})",
            )
    return run
