"""A simulated water channel running a lab campaign through the ``codesign-bo campaign`` CLI.

It does what the lab does, with the BAT simulator in place of the channel: ``init`` the
campaign, then until it stops: ``suggest`` a batch (CSV), and fly each design: one
``BATPlant`` session per flight (a fresh one after a crash, as an operator relaunches the
model), driving ``campaign tune`` through its pipe (one JSON line per window each way).
Finally ``status --json`` and ``report``.

    python examples/campaign/simulated_lab.py --space examples/campaign/bat-space.toml \\
        --db /tmp/lab.sqlite --name bat --batch-size 3
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
from pathlib import Path


def cli(*args: str, **kw) -> subprocess.CompletedProcess:
    """Run ``codesign-bo ARGS`` (fails loudly on a non-zero exit)."""
    return subprocess.run([sys.executable, "-m", "codesign_bo", *args], check=True, text=True, **kw)


def fly(name: str, db: str, design_id: int, design: dict[str, float], plant) -> dict:
    """One flight: answer each window the tuner asks for with the simulator's cost."""
    tuner = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "codesign_bo",
            "campaign",
            "tune",
            name,
            "--design",
            str(design_id),
            "--db",
            db,
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        bufsize=1,
    )
    session = None
    for line in tuner.stdout:
        msg = json.loads(line)
        if msg.get("done"):
            break
        if session is None:
            session = plant.start(design)  # launch (or relaunch after a crash)
        res = session.run_window(msg["control"], msg["settle_s"], msg["perform_s"])
        if res.success:
            answer = {"window": msg["window"], "cost": res.cost}
        else:
            answer = {"window": msg["window"], "failed": res.message or "crashed"}
            session = None
        tuner.stdin.write(json.dumps(answer) + "\n")
        tuner.stdin.flush()
    tuner.stdin.close()
    if tuner.wait() != 0:
        raise SystemExit(f"campaign tune exited with {tuner.returncode}")
    return msg


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--space", default=str(Path(__file__).with_name("bat-space.toml")))
    ap.add_argument("--db", default="campaigns.sqlite")
    ap.add_argument("--name", default="bat")
    ap.add_argument("--batch-size", type=int, default=None)
    ap.add_argument("--report", default=None, help="write the campaign report to this directory")
    args = ap.parse_args(argv)

    from codesign_bo.plants.bat import BATPlant

    plant = BATPlant()
    init = ["campaign", "init", args.name, "--space", args.space, "--db", args.db]
    cli(*init, *(["--batch-size", str(args.batch_size)] if args.batch_size else []))
    batch = Path(args.db).with_suffix(".batch.csv")
    while True:
        batch.unlink(missing_ok=True)
        cli("campaign", "suggest", args.name, "--db", args.db, "--out", str(batch))
        if not batch.exists():  # the campaign has stopped (Eq. 24 or its budget)
            break
        with batch.open() as f:
            for row in csv.DictReader(f):
                design = {k: float(v) for k, v in row.items() if k != "id"}
                done = fly(args.name, args.db, int(row["id"]), design, plant)
                print(f"design {row['id']}: J = {done['best_cost']}", file=sys.stderr)
    status = json.loads(
        cli("campaign", "status", args.name, "--json", "--db", args.db, capture_output=True).stdout
    )
    if args.report:
        cli("campaign", "report", args.name, "--db", args.db, "--out", args.report)
    print(json.dumps(status))
    return status


if __name__ == "__main__":
    main()
