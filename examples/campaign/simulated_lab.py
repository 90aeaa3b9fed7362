"""A simulated water channel running a lab campaign through the ``codesign-bo campaign`` CLI.

It does what the lab does, with the BAT simulator in place of the channel: ``init`` the
campaign, then until it stops: ``suggest`` a batch (CSV), and fly each design: one
``BATPlant`` session per flight (a fresh one after a crash, as an operator relaunches the
model), driving ``campaign tune`` through its pipe (one JSON line per window each way).
Finally ``status --json`` and ``report``.

    python examples/campaign/simulated_lab.py --space examples/campaign/bat-space.toml \\
        --db /tmp/lab.sqlite --name bat --batch-size 3

With ``--plant bat-lab`` the channel is the virtual water channel
(:class:`codesign_bo.plants.bat.BatLabPlant`: turbulence, camera noise, prototypes not built
as designed, a rig that is not the model) and the lab does what a real one does with it
(space file ``bat-lab-space.toml``, noise-aware): each prototype's as-built values are
measured and given to ``tune --as-built``, each flight gets a ``--note``, the flight software
vetoes one setting (window 1 of the first flight: ``{"window": 1, "skipped": ...}``), the
first design of the second batch is abandoned (a warped print) and replaced with
``suggest --more 1``, and the best design of the first batch is flown again with
``campaign refly``; to convergence.  ``--quick`` shortens the flights and the budget (a
test's run).

    python examples/campaign/simulated_lab.py --plant bat-lab --db /tmp/lab.sqlite --name lab

With ``--simulator`` as well, the campaign has the BAT model as its simulator (a
``[simulator]`` table added to the space file, with its defaults): ``campaign simulate``
tunes 48 simulated designs before the first prototype (only the first 12 count once the first
prototypes disagree with their simulated flights) and simulates each batch's flights after
each ``suggest``, so that every ``tune`` starts warm.  ``--trusted-designs 48`` instead adds
``designs = 12`` and ``trusted_designs = 48`` to that table (``suggest`` then simulates up to
48 designs once the first prototypes agree with their simulated flights); ``--mismatch none``
flies a channel that is the model but for its noise and build error.

    python examples/campaign/simulated_lab.py --plant bat-lab --simulator --mismatch none \\
        --trusted-designs 48 --db /tmp/trust.sqlite --name lab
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


def fly(
    name: str,
    db: str,
    design_id: int,
    design: dict[str, float],
    plant,
    command: str = "tune",
    extra: tuple[str, ...] = (),
    veto=None,
) -> dict:
    """One flight: answer each window the tuner asks for with the simulator's cost
    (``command``: ``tune`` or ``refly``; ``extra``: options such as ``--as-built``;
    ``veto(msg)``: a reason to skip that window's setting, or None)."""
    tuner = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "codesign_bo",
            "campaign",
            command,
            name,
            "--design",
            str(design_id),
            "--db",
            db,
            *extra,
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        bufsize=1,
    )
    session = None
    for line in tuner.stdout:
        msg = json.loads(line)
        if msg.get("done") or "error" in msg:
            break
        reason = veto(msg) if veto is not None else None
        if reason:  # the flight software will not fly this setting
            tuner.stdin.write(json.dumps({"window": msg["window"], "skipped": reason}) + "\n")
            tuner.stdin.flush()
            continue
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
    if tuner.wait() != 0 or "done" not in msg:
        raise SystemExit(f"campaign {command} exited with {tuner.returncode}: {msg}")
    return msg


def _quick_space(space: Path, out: Path) -> Path:
    """The space file with short flights and a small budget (``--quick``)."""
    text = space.read_text()
    for old, new in (
        ("batch_size = 3 ", "batch_size = 2 "),
        ("perform_s = 40.0", "perform_s = 10.0"),
        ("settle_s = 20.0", "settle_s = 5.0"),
        ("experiment_s = 1200.0", "experiment_s = 105.0"),
        ("max_iterations = 15", "max_iterations = 4"),
        ("epsilon = 0.01", "epsilon = 0.05"),
    ):
        text = text.replace(old, new)
    out.write_text(text)
    return out


def bat_lab(args: argparse.Namespace) -> dict:
    """The campaign against the virtual water channel (see the module docstring)."""
    from codesign_bo.plants.bat import BatLabPlant, RigProfile

    plant = BatLabPlant(RigProfile.for_level(args.mismatch, seed=args.seed))
    space = Path(args.space or Path(__file__).with_name("bat-lab-space.toml"))
    if args.quick:
        space = _quick_space(space, Path(args.db).with_suffix(".space.toml"))
    if args.simulator:  # the BAT model beside the channel: the [simulator] table
        text = space.read_text() + '\n[simulator]\nplant = "bat"\n'
        if args.trusted_designs:  # 12 first, more once the first prototypes agree
            text += f"designs = 12\ntrusted_designs = {args.trusted_designs}\n"
        space = Path(args.db).with_suffix(".sim-space.toml")
        space.write_text(text)
    init = ["campaign", "init", args.name, "--space", str(space), "--db", args.db]
    cli(*init, *(["--batch-size", str(args.batch_size)] if args.batch_size else []))
    simulate = ["campaign", "simulate", args.name, "--db", args.db, "--workers", "2"]
    batch = Path(args.db).with_suffix(".batch.csv")
    flights = vetoes = 0
    abandoned = reflown = None
    batches = 0

    def veto(msg: dict) -> str | None:
        nonlocal vetoes
        if flights == 0 and msg["window"] == 1 and not vetoes:
            vetoes += 1
            return "channel pump restarting: not flying this setting now"
        return None

    def tune(ident: int, design: dict, command: str = "tune") -> dict:
        nonlocal flights
        built = plant.as_built(design)  # weighed and balanced after printing
        extra = [f"--as-built={k}={v!r}" for k, v in built.items()]
        note = f"flight {flights + 1} of the channel; prototype {ident}"
        done = fly(
            args.name,
            args.db,
            ident,
            design,
            plant,
            command,
            ("--note", note, *extra),
            veto,
        )
        flights += 1
        print(f"{command} design {ident}: J = {done['best_cost']}", file=sys.stderr)
        return done

    if args.simulator:
        cli(*simulate)  # the table's designs tuned in the simulator, before the first prototype
    while True:
        batch.unlink(missing_ok=True)
        cli("campaign", "suggest", args.name, "--db", args.db, "--out", str(batch))
        if not batch.exists():  # the campaign has stopped (Eq. 24 or its budget)
            break
        if args.simulator:
            cli(*simulate)  # the batch's simulated flights, ready before the rig is
        batches += 1
        with batch.open() as f:
            rows = [
                (int(r["id"]), {k: float(v) for k, v in r.items() if k != "id"})
                for r in csv.DictReader(f)
            ]
        for ident, design in rows:
            if batches == 2 and abandoned is None:  # the print warped: not the design's fault
                abandoned = ident
                cli(
                    "campaign",
                    "abandon",
                    args.name,
                    "--design",
                    str(ident),
                    "--db",
                    args.db,
                    "--reason",
                    "print warped in the printer; not flown",
                )
                batch.unlink(missing_ok=True)
                cli(
                    "campaign",
                    "suggest",
                    args.name,
                    "--db",
                    args.db,
                    "--more",
                    "1",
                    "--out",
                    str(batch),
                )
                with batch.open() as f:
                    new = [int(r["id"]) for r in csv.DictReader(f)]
                more = [(i, d) for i, d in _pending(args) if i in new and i not in dict(rows)]
                rows.extend(more)
                continue
            tune(ident, design)
        if reflown is None:  # fly the first batch's best design once more
            st = json.loads(
                cli(
                    "campaign", "status", args.name, "--json", "--db", args.db, capture_output=True
                ).stdout
            )
            if st["best"] is not None:
                reflown = st["best"]["id"]
                tune(reflown, st["best"]["design"], "refly")
    status = json.loads(
        cli("campaign", "status", args.name, "--json", "--db", args.db, capture_output=True).stdout
    )
    if args.report:
        cli("campaign", "report", args.name, "--db", args.db, "--out", args.report)
    status["lab"] = {
        "flights": flights,
        "vetoes": vetoes,
        "abandoned": abandoned,
        "reflown": reflown,
    }
    print(json.dumps(status))
    return status


def _pending(args: argparse.Namespace) -> list[tuple[int, dict]]:
    st = json.loads(
        cli("campaign", "status", args.name, "--json", "--db", args.db, capture_output=True).stdout
    )
    return [(p["id"], p["design"]) for p in st["pending"]]


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--space",
        default=None,
        help="space file (default: bat-space.toml, or bat-lab-space.toml with --plant bat-lab)",
    )
    ap.add_argument("--db", default="campaigns.sqlite")
    ap.add_argument("--name", default="bat")
    ap.add_argument("--batch-size", type=int, default=None)
    ap.add_argument("--report", default=None, help="write the campaign report to this directory")
    ap.add_argument(
        "--plant",
        default="bat",
        choices=["bat", "bat-lab"],
        help="the channel: the BAT simulator, or the virtual water channel",
    )
    ap.add_argument("--seed", type=int, default=0, help="bat-lab's seed (turbulence, build error)")
    ap.add_argument("--quick", action="store_true", help="bat-lab: short flights, small budget")
    ap.add_argument(
        "--simulator",
        action="store_true",
        help="bat-lab: the BAT model as the campaign's simulator ([simulator] plant = bat)",
    )
    ap.add_argument(
        "--mismatch",
        default="default",
        choices=["none", "default", "large"],
        help="bat-lab: how far the channel is from the model (RigProfile.for_level)",
    )
    ap.add_argument(
        "--trusted-designs",
        type=int,
        default=None,
        help="bat-lab --simulator: [simulator] trusted_designs (e.g. 48: more simulated designs "
        "once the first prototypes agree with their simulated flights)",
    )
    args = ap.parse_args(argv)
    if args.plant == "bat-lab":
        return bat_lab(args)
    if args.simulator:
        ap.error("--simulator needs --plant bat-lab (the rig beside the model)")
    if args.space is None:
        args.space = str(Path(__file__).with_name("bat-space.toml"))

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
