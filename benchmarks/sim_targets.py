"""Which settings of ``sim-informed`` meet which target of the simulation-informed study.

    python benchmarks/sim_targets.py [--out benchmarks/results/sim_targets.md]

Reads the stored runs of ``benchmarks/sim_informed.py`` and of the bat-lab benchmark (no run
is flown here), pools every file's seeds per mismatch level (``SOURCES``: a seed of an arm is
taken from the first file that has it), and checks each setting against the study's targets
(4 designs per batch, regret on the rig's true cost, a recommendation that does not fly the
worst; sign tests over seeds, ties dropped, p < 0.05).  Where the default was not flown on a
seed, the run of ``UNTRUSTED_SAME`` stands in for it if its first prototypes disagreed with
their simulated flights (then the two are the same run):

* ``half``: at the default mismatch, at most half of lab-only's prototypes (median);
* ``lab``: regret not worse than lab-only's (the sign test does not decide it worse), at the
  default mismatch and at ``large``;
* ``transfer``: never worse than sim-only transfer beyond the seed spread (not decided worse),
  at every level;
* ``transfer-better``: better than sim-only transfer at p < 0.05 at every level where sim-only
  transfer misses 1 % of J*_rig or does not fly in some seed (each level measured here);
* ``batch``: at mismatch ``none``, about one batch: a median of at most the first two
  prototypes and one batch of four.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import sim_informed as si  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"

#: per level, where its runs are: a results file of sim_informed.py (its runs at that level)
#: or "benchmark" (the bat-lab benchmark's cells in docs/benchmark-lab); earlier first
SOURCES: dict[str, tuple[str, ...]] = {
    "default": (
        "benchmark",
        "sim_informed_default_crash_rows.json",
        "sim_informed_default_opt.json",
    ),
    "none": (
        "sim_informed_none_crash_rows.json",
        "sim_informed_none_seeds30_59.json",
        "sim_informed_none_seeds60_164.json",
        "sim_informed_none.json",
        "sim_informed_none_opt.json",
    ),
    "large": (
        "sim_informed_large_crash_rows.json",
        "sim_informed_large_seeds30_59.json",
        "sim_informed_large.json",
        "sim_informed_large_opt.json",
    ),
}

#: the settings checked (arms of sim_informed.py) and what a reader calls them
SETTINGS = {
    "ar1-eps01-d48-untrust-opt": "the default (48 first; 12 once they disagree, the "
    "simulator's optimum once they agree)",
    "ar1-eps01-d48-untrust": "48 first, then 12 once they disagree (the default before)",
    "ar1-eps01": "12 simulated designs first (an earlier default)",
    "ar1-eps01-d48": "48 simulated designs first",
    "ar1-eps01-trust": "12, then 48 once the first prototypes agree",
    "ar1-eps01-opt": "the simulator optimized first",
    "ar1-opt": "the simulator optimized first, warm flights to 0.1 %",
}
LAB, TRANSFER, DEFAULT = "local-penalization", "sim-transfer", "ar1-eps01-d48-untrust-opt"
#: the default is this arm wherever the first prototypes disagree with their simulated
#: flights (nothing is searched then: the same run, tests/test_sim_optimum.py); its untrusted
#: runs stand in for the default's on the seeds the default was not flown on
UNTRUSTED_SAME = "ar1-eps01-d48-untrust"
#: "about one batch" at none: the first two prototypes and one batch of four
ONE_BATCH = 6
#: fewer seeds in common than this: a target is "not measured", not met or missed
MIN_SEEDS = 10


def level_runs(level: str) -> list[dict[str, Any]]:
    """Every stored run at ``level`` of the settings and the two comparators, one per (arm,
    seed), from the first source that has it."""
    wanted = {*SETTINGS, LAB, TRANSFER}
    seen: set[tuple[str, int]] = set()
    out: list[dict[str, Any]] = []
    for source in SOURCES[level]:
        if source == "benchmark":
            runs = si.benchmark_runs(ROOT / "docs" / "benchmark-lab", 4)
            # the cell ran the default; where its first prototypes disagreed that is also the
            # run of the default before (nothing searched), which the cell once held
            runs += [
                {**r, "arm": UNTRUSTED_SAME}
                for r in runs
                if r["arm"] == DEFAULT and (r.get("simulations") or {}).get("trusted") is False
            ]
        else:
            path = RESULTS / source
            if not path.is_file():
                continue
            runs = json.loads(path.read_text()).get("runs", [])
        for r in runs:
            key = (r["arm"], r["seed"])
            ok = r.get("level", "default") == level and r.get("batch_size", 4) == 4
            if ok and r["arm"] in wanted and key not in seen and "error" not in r:
                seen.add(key)
                out.append(r)
    flown = {r["seed"] for r in out if r["arm"] == DEFAULT}
    for r in [r for r in out if r["arm"] == UNTRUSTED_SAME]:
        if r["seed"] not in flown and (r.get("simulations") or {}).get("trusted") is False:
            out.append({**r, "arm": DEFAULT, "stands_in": UNTRUSTED_SAME})
    return out


def _enough(pair: dict[str, Any] | None) -> dict[str, Any] | None:
    """A comparison over at least ``MIN_SEEDS`` common seeds, else None (not measured)."""
    return pair if pair is not None and pair["seeds"] >= MIN_SEEDS else None


def _decided(pair: dict[str, Any] | None) -> str | None:
    """ "better", "worse" or None (not decided) for the setting against the other."""
    if pair is None or not pair["regret_decided"]:  # the sign test's own p < ALPHA
        return None
    return "better" if pair["regret_lower"] > pair["regret_higher"] else "worse"


def _pair_text(pair: dict[str, Any] | None) -> str:
    if pair is None:
        return "not measured"
    return (
        f"{pair['regret_lower']} / {pair['regret_higher']} of {pair['seeds']} "
        f"(p = {pair['regret_sign_test_p']:.2g})"
    )


def check(level: str, runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each setting's targets at ``level`` (see the module docstring)."""
    results = {"runs": runs}
    summ = si.summarize(results)
    transfer = summ.get(TRANSFER)
    transfer_misses = None if transfer is None else transfer["seeds"] - transfer["within_1pct"]
    rows = []
    for arm, label in SETTINGS.items():
        if arm not in summ:
            continue
        m = summ[arm]
        vs_lab = _enough(si.paired(results, arm, LAB))
        vs_transfer = _enough(si.paired(results, arm, TRANSFER))
        vs_default = None if arm == DEFAULT else _enough(si.paired(results, arm, DEFAULT))
        targets: dict[str, bool | None] = {}
        if level == "default":
            targets["half"] = None if vs_lab is None else vs_lab["prototypes_median_ratio"] <= 0.5
        if level in ("default", "large"):
            targets["lab"] = None if vs_lab is None else _decided(vs_lab) != "worse"
        targets["transfer"] = None if vs_transfer is None else _decided(vs_transfer) != "worse"
        if transfer_misses:
            targets["transfer-better"] = (
                None if vs_transfer is None else _decided(vs_transfer) == "better"
            )
        if level == "none":
            targets["batch"] = m["prototypes_median"] <= ONE_BATCH
        rows.append(
            {
                "level": level,
                "arm": arm,
                "setting": label,
                "seeds": m["seeds"],
                "prototypes_median": m["prototypes_median"],
                "lab_prototypes_ratio": None
                if vs_lab is None
                else vs_lab["prototypes_median_ratio"],
                "against_lab": vs_lab,
                "against_transfer": vs_transfer,
                "against_default": vs_default,
                "transfer_misses_1pct": transfer_misses,
                "transfer_seeds": None if transfer is None else transfer["seeds"],
                "transfer_does_not_fly": None if transfer is None else transfer["does_not_fly"],
                "targets": targets,
            }
        )
    return rows


def render(rows: list[dict[str, Any]], stand_ins: dict[str, int] | None = None) -> str:
    mark = {True: "met", False: "**not met**", None: "not measured"}
    stand_ins = {k: v for k, v in (stand_ins or {}).items() if v}
    lines = [
        "| level | setting | seeds | prototypes (median; ratio of medians to lab-only's on "
        "their common seeds) "
        "| regret against lab-only: lower / higher | against sim-only transfer "
        "| against the default | targets |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = r["lab_prototypes_ratio"]
        built = f"{r['prototypes_median']:g}" + ("" if ratio is None else f" ({ratio:.2f})")
        targets = ", ".join(f"{k} {mark[v]}" for k, v in r["targets"].items())
        lines.append(
            f"| {r['level']} | {r['setting']} (`{r['arm']}`) | {r['seeds']} | {built} | "
            f"{_pair_text(r['against_lab'])} | {_pair_text(r['against_transfer'])} | "
            f"{'' if r['arm'] == DEFAULT else _pair_text(r['against_default'])} | {targets} |"
        )
    lines.append("")
    for level, n in stand_ins.items():
        lines.append(
            f"* `{level}`: {n} of the default's seeds are runs of `{UNTRUSTED_SAME}` whose first "
            "prototypes disagreed with their simulated flights (the same run: nothing searched)."
        )
    for level in dict.fromkeys(r["level"] for r in rows):
        r = next(x for x in rows if x["level"] == level)
        if r["transfer_seeds"] is not None:
            lines.append(
                f"* `{level}`: sim-only transfer misses 1 % of J*_rig in "
                f"{r['transfer_misses_1pct']} of {r['transfer_seeds']} seeds (its design does "
                f"not fly in {r['transfer_does_not_fly']})."
            )
    met = [r for r in rows if all(v is True for v in r["targets"].values())]
    lines.append(
        "* Every target at its level: "
        + (", ".join(f"{r['setting']} at `{r['level']}`" for r in met) or "none")
        + "."
    )
    by_arm: dict[str, list[bool | None]] = {}
    for r in rows:
        by_arm.setdefault(r["arm"], []).extend(r["targets"].values())
    counts = {
        arm: (sum(v is True for v in vs), sum(v is not None for v in vs))
        for arm, vs in by_arm.items()
    }
    lines.append(
        "* Targets met over the three levels: "
        + "; ".join(f"{SETTINGS[a]} {k} of the {n} measured" for a, (k, n) in counts.items())
        + "."
    )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="", help="also write the markdown table here")
    ap.add_argument("--json", default="", help="also write the checks as JSON here")
    ap.add_argument(
        "--figures",
        default="",
        help="also draw rig regret against prototypes built, lab-only, the default and "
        "sim-only transfer over every pooled seed, one figure per level, into this folder "
        "(sim_informed_regret.png at the default mismatch, sim_informed_regret_LEVEL.png)",
    )
    a = ap.parse_args()
    runs = {level: level_runs(level) for level in SOURCES}
    rows = [row for level in SOURCES for row in check(level, runs[level])]
    if a.figures:
        for level, level_rows in runs.items():
            name = "sim_informed_regret" + ("" if level == "default" else f"_{level}") + ".png"
            si.plot({"runs": level_rows}, Path(a.figures) / name, level, (LAB, DEFAULT, TRANSFER))
    stand_ins = {lv: sum("stands_in" in r for r in rs) for lv, rs in runs.items()}
    text = render(rows, stand_ins)
    print(text)
    if a.out:
        Path(a.out).write_text(
            "<!-- python benchmarks/sim_targets.py --out benchmarks/results/sim_targets.md -->\n"
            + text
            + "\n"
        )
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1, default=str))
    n = statistics.median([r["seeds"] for r in rows]) if rows else 0
    print(f"\n{len(rows)} settings x levels checked (median {n:g} seeds each)", file=sys.stderr)


if __name__ == "__main__":
    main()
