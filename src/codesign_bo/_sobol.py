"""Scrambled Sobol draws without SciPy's power-of-two warning (no torch import here)."""

from __future__ import annotations

import warnings

import numpy as np
from scipy.stats import qmc

__all__ = ["sobol_draw"]


def sobol_draw(engine: qmc.Sobol, n: int) -> np.ndarray:
    """The next ``n`` points of ``engine``.

    SciPy warns when ``n`` is not a power of two (the sequence's balance needs whole blocks);
    the designs here are taken one by one or in odd numbers on purpose, so that is silenced.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*balance properties of Sobol")
        return engine.random(n)
