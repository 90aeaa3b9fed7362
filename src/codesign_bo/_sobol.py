"""Scrambled Sobol draws without SciPy's power-of-two warning (no torch import here)."""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from scipy.stats import qmc

__all__ = ["sobol_draw", "sobol_engine"]


def sobol_engine(d: int, seed: int) -> qmc.Sobol:
    """A scrambled Sobol engine (SciPy's: float64 whatever torch's default dtype is)."""
    from scipy.stats import qmc  # scipy.stats takes half a second to import

    return qmc.Sobol(d=d, scramble=True, seed=int(seed) % 2**32)


def sobol_draw(engine: qmc.Sobol, n: int) -> np.ndarray:
    """The next ``n`` points of ``engine``.

    SciPy warns when ``n`` is not a power of two (the sequence's balance needs whole blocks);
    the designs here are taken one by one or in odd numbers on purpose, so that is silenced.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*balance properties of Sobol")
        return engine.random(n)
