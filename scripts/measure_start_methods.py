"""Measure ProcessPoolExecutor start-up with spawn vs forkserver for a task importing torch+casadi.

Run: PYTHONPATH=src python scripts/measure_start_methods.py
"""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor


def task(x: float) -> float:
    import casadi
    import torch

    return float(torch.tensor([x]).sum()) + float(casadi.DM(x))


def main() -> None:
    for method in ("forkserver", "spawn", "forkserver", "spawn"):
        t0 = time.perf_counter()
        with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context(method)) as ex:
            list(ex.map(task, [1.0, 2.0]))
            t1 = time.perf_counter()
            list(ex.map(task, range(20)))
            t2 = time.perf_counter()
        print(
            f"{method:>10}: first batch (start + imports) {t1 - t0:.2f} s, next 20 tasks {t2 - t1:.3f} s"
        )


if __name__ == "__main__":
    main()
