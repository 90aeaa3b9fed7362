"""Explore interpretations of the paper's cost model (Eq. 46 to 50) against Table 5.

The paper does not state N_convergence.  For each interpretation this prints, for N = 1, 3, 4,
the integer iteration count k (1..200) whose total is nearest the paper's number, and the
residual in dollars.  The interpretations:

* rate-day: hours in the "day" of the per-day rates c_recharge, c_Wrecharge, c_lostTime
  (24 h calendar day, or an 8, 10 or 12 h working day);
* lead-day: hours in a "day" of the 5-day lead time (24 or 8);
* C3D: the main-body print C_3D paid every iteration (as Eq. 50 is written) or once
  (the text says "prior to running any experiments");
* lead: C_lead paid every iteration or once.

The cost model itself is codesign_bo.economics (the one home of Eq. 46 to 50).

Run: PYTHONPATH=src python scripts/table5_interpretations.py
"""

from __future__ import annotations

import itertools

from codesign_bo.economics import PAPER_TABLE5, TABLE4, CostParameters, c_total


def total(day_h: float, lead_day_h: float, c3d_once: bool, lead_once: bool, n: int, k: int):
    # a lead time of T days of lead_day_h hours, priced at c_lostTime per day of day_h hours
    params = CostParameters(
        **{
            **TABLE4.to_dict(),
            "hours_per_day": day_h,
            "t_lead_days": TABLE4.t_lead_days * lead_day_h / day_h,
        }
    )
    b = c_total(n, 1, params)
    per_iter = b.c_3d_fins + b.c_wchannel
    once = 0.0
    if c3d_once:
        once += b.c_3d
    else:
        per_iter += b.c_3d
    if lead_once:
        once += b.c_lead
    else:
        per_iter += b.c_lead
    return k * per_iter + once


def main() -> None:
    rows = []
    for day_h, lead_day_h, c3d_once, lead_once in itertools.product(
        (24.0, 8.0, 10.0, 12.0), (24.0, 8.0), (False, True), (False, True)
    ):
        fits = []
        for n, target in PAPER_TABLE5.items():
            best = min(
                range(1, 201),
                key=lambda k, n=n, target=target: abs(
                    total(day_h, lead_day_h, c3d_once, lead_once, n, k) - target
                ),
            )
            fits.append((n, best, total(day_h, lead_day_h, c3d_once, lead_once, n, best) - target))
        exact = all(
            round(target + r) == target
            for (_, _, r), target in zip(fits, PAPER_TABLE5.values(), strict=True)
        )
        rows.append((exact, day_h, lead_day_h, c3d_once, lead_once, fits))
    for exact, day_h, lead_day_h, c3d_once, lead_once, fits in sorted(rows, key=lambda r: -r[0]):
        desc = ", ".join(f"N={n}: k={k} resid={r:+.2f}" for n, k, r in fits)
        print(
            f"{'EXACT' if exact else '     '} rate-day={day_h:>4}h lead-day={lead_day_h:>4}h "
            f"C3D={'once  ' if c3d_once else 'per-it'} lead={'once  ' if lead_once else 'per-it'}"
            f"  {desc}"
        )
    print(f"{sum(r[0] for r in rows)} of {len(rows)} interpretations reproduce Table 5 exactly")
    worst = [max(abs(r) for _, _, r in row[-1]) for row in rows if not row[0]]
    print(f"closest other interpretation: largest residual ${min(worst):.2f}")


if __name__ == "__main__":
    main()
