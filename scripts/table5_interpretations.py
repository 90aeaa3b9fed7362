"""Explore interpretations of the paper's cost model (Eq. 46 to 50) against Table 5.

For each interpretation (hours per "day" in the per-day rates and the lead time; whether the main-body
print C_3D is paid every iteration, as Eq. 50 literally says, or once; whether the lead time is paid
per iteration) this prints, for N = 1, 3, 4, the per-iteration cost and the integer iteration count
k (1..30) whose total is nearest the paper's number, with the residual in dollars.

Run: PYTHONPATH=src python scripts/table5_interpretations.py
"""

from __future__ import annotations

import itertools

TABLE5 = {1: 54293, 3: 49200, 4: 44533}

C_ENG = 30.0  # $/h
RECHARGE = 240.0  # $/day
WRECHARGE = 2400.0  # $/day
LOST = 1200.0  # $/day
T_PRINT, T_FINS = 12.0, 4.0  # h
T_LEAD_DAYS = 5.0
T_SETUP, T_RECONFIG, T_EXP = 0.5, 5 / 60, 1200 / 3600  # h
M, M2 = 1, 2


def totals(day_h: float, lead_day_h: float, c3d_once: bool, lead_once: bool, n: int, k: int):
    rate = M * C_ENG + RECHARGE / day_h
    c3d = rate * n * T_PRINT
    fins = rate * n * T_FINS
    # rate per hour from a "day" of day_h hours; the lead time of 5 days as calendar days of lead_day_h hours
    lead = LOST / day_h * (T_LEAD_DAYS * lead_day_h)
    wch = (M2 * C_ENG + WRECHARGE / day_h) * (T_SETUP + n * T_EXP + n * T_RECONFIG)
    per_iter = fins + wch + (0 if c3d_once else c3d) + (0 if lead_once else lead)
    return k * per_iter + (c3d if c3d_once else 0) + (lead if lead_once else 0)


def main() -> None:
    rows = []
    for day_h, lead_day_h, c3d_once, lead_once in itertools.product(
        (24.0, 8.0, 10.0, 12.0), (24.0, 8.0), (False, True), (False, True)
    ):
        fits = []
        for n, target in TABLE5.items():
            best = min(
                range(1, 31),
                key=lambda k: abs(totals(day_h, lead_day_h, c3d_once, lead_once, n, k) - target),
            )
            fits.append((n, best, totals(day_h, lead_day_h, c3d_once, lead_once, n, best) - target))
        exact = all(abs(r) < 0.5 for _, _, r in fits)
        rows.append((exact, day_h, lead_day_h, c3d_once, lead_once, fits))
    for exact, day_h, lead_day_h, c3d_once, lead_once, fits in sorted(rows, key=lambda r: -r[0]):
        desc = ", ".join(f"N={n}: k={k} resid={r:+.2f}" for n, k, r in fits)
        print(
            f"{'EXACT' if exact else '     '} rate-day={day_h:>4}h lead-day={lead_day_h:>4}h C3D={'once ' if c3d_once else 'per-it'}"
            f" lead={'once ' if lead_once else 'per-it'}  {desc}"
        )


if __name__ == "__main__":
    main()
