"""``codesign-bo campaign ...``: a lab campaign, one command per step (see docs/campaigns.md).

``init`` (space file), ``suggest`` (a batch as CSV), ``tune`` (one flight's inner loop as a
JSON line protocol over stdin/stdout), ``refly`` (a complete design flown again),
``record`` (results measured by hand), ``retry``, ``abandon``, ``simulate`` (simulated
evaluations from the campaign's simulator, or imported from another store),
``status``, ``report``, ``export`` and ``backup`` (a consistent copy while others write).  Every command is one or more SQLite transactions on
the campaign file; a bad input is one ``error:`` line, exit 2, and changes nothing.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import typer

from ..errors import InvalidInputError
from . import app
from ._common import (
    check_output_file,
    interruptible,
    strict_int,
    user_errors,
    write_atomically,
)

campaign_app = typer.Typer(
    name="campaign",
    help="Lab campaigns: ask/tell co-design for real experiments (batches as CSV, the inner "
    "loop over a pipe).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.add_typer(campaign_app, name="campaign")

#: The API's field names as the options the user typed (``error: --db: ...``).
FLAGS = {
    "db": "--db",
    "out": "--out",
    "batch_size": "--batch-size",
    "design": "--design",
    "more": "--more",
    "format": "--format",
    "space": "--space",
    "to": "--to",
    "as_built": "--as-built",
    "note": "--note",
    "reason": "--reason",
    "designs": "--designs",
    "workers": "--workers",
    "from": "--from",
    "runs": "--run",
}

#: What an interrupted command that only reads says.
_READ_ONLY = "nothing was changed (this command only reads the campaign file)"

_DB = typer.Option(
    Path("campaigns.sqlite"), "--db", help="The campaign file (several campaigns may share it)."
)


def _load(name: str, db: Path, read_only: bool = False):  # noqa: ANN202 - imported lazily
    from ..campaign import Campaign

    return Campaign.load(name, db=db, read_only=read_only)


@campaign_app.command("init")
def init(
    name: str = typer.Argument(..., help="The campaign's name."),
    space: Path = typer.Option(..., "--space", help="The space file (TOML)."),
    batch_size: int = typer.Option(
        None,
        "--batch-size",
        parser=strict_int,
        help="Plant designs per batch (overrides the space file).",
    ),
    db: Path = _DB,
) -> None:
    """Create a campaign from a space file (an existing one with the same settings is kept)."""
    from ..campaign import Campaign

    line = "a campaign is created whole or not at all; run the same command again"
    with interruptible(line), user_errors(FLAGS):
        with Campaign.init(name, space, db=db, batch_size=batch_size) as c:
            s = c.spec
            typer.echo(
                f"campaign {name!r} in {db}: {s.plant_space.dim} plant and "
                f"{s.control_space.dim} control parameters, batch size {s.batch_size}, "
                f"{s.n_windows} windows per flight; next: codesign-bo campaign suggest {name}"
            )


@campaign_app.command("suggest")
def suggest(
    name: str = typer.Argument(..., help="The campaign's name."),
    out: Path = typer.Option(None, "--out", help="Write the batch CSV here (default: stdout)."),
    more: int = typer.Option(
        None, "--more", parser=strict_int, help="Ask for K extra designs beside the pending ones."
    ),
    db: Path = _DB,
) -> None:
    """The designs to build and fly: the pending batch, or a new one (CSV: id, parameters)."""
    again = f"codesign-bo campaign suggest {name} --db {db}" + (f" --out {out}" if out else "")
    with interruptible(f"a batch is recorded whole or not at all; ask again with: {again}"):
        _suggest(name, out, more, db)


def _suggest(name: str, out: Path | None, more: int | None, db: Path) -> None:
    with user_errors(FLAGS):
        if out is not None:
            check_output_file(out, "--out")
        with _load(name, db) as c:
            _trust(c)
            designs = c.suggest(more=more)
            if not designs:
                st = c.status()
                typer.echo(
                    f"campaign {name!r} has stopped ({st['stop_reason']}); nothing to build. "
                    f"See: codesign-bo campaign status {name}",
                    err=True,
                )
                return
            text = c.batch_csv(designs)
        if out is None:
            sys.stdout.write(text)
            sys.stdout.flush()
        else:
            try:
                write_atomically(out, lambda tmp: tmp.write_text(text))
            except OSError as exc:  # a full disk: the batch is recorded, only the file is not
                raise InvalidInputError(
                    "out",
                    f"cannot write {str(out)!r}: {exc.strerror}; the batch is recorded: free "
                    "space and ask again with the same command (the same designs come back)",
                ) from None
        ids = ", ".join(str(a.id) for a in designs)
        typer.echo(
            f"{len(designs)} pending design(s) (ids {ids})" + (f" written to {out}" if out else ""),
            err=True,
        )


def trust_text(t: dict) -> str:
    """One line on the first prototypes against their simulated flights (status, suggest)."""
    gaps = ", ".join(
        f"{r['id']}: "
        + (
            "did not fly"
            if r["cost"] is None
            else "no simulated flight"
            if r["gap"] is None
            else f"{100 * r['gap']:.1f} %"
        )
        for r in t["prototypes"]
    )
    verdict = {True: "trusted", False: "not trusted", None: "undecided"}[t["trusted"]]
    return (
        f"simulator {verdict}: the first prototypes against their simulated flights "
        f"(tolerance {100 * t['tolerance']:g} %): {gaps}"
    )


def _simulation_bars(label: str, transient: bool = False) -> Any:
    """The progress bar of simulated designs (on stderr)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn(f"[bold]{label}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        transient=transient,
    )


def _trust(c: Any) -> None:
    """The [simulator] table's trust decision before a batch, with a progress bar while the
    added simulated designs run."""
    sim = c.spec.simulator
    if sim is None or not sim.decides_trust:
        return
    with _simulation_bars("simulate (trusted)", transient=True) as bars:
        bar = bars.add_task("simulations", total=None)
        t = c.trust(progress=lambda done, total: bars.update(bar, total=total, completed=done))
    if t is None or t["later_batches"]:  # said before the second batch; status says it after
        return
    line = trust_text(t)
    if t["simulated_now"]:
        line += f"; simulated {t['simulated_now']} more design(s) (trusted_designs)"
    elif sim.untrusted_designs is not None and t["trusted"] is not True:
        line += f"; the batch is chosen on the first {sim.untrusted_designs} simulated designs"
    typer.echo(line, err=True)
    if t.get("optimum") is not None and t["optimum"]["prototype"] is None:
        typer.echo(optimum_text(c.spec, t["optimum"]) + "; the batch starts at it", err=True)


def optimum_text(spec: Any, o: dict) -> str:
    """One line on the simulator's optimum of ``[simulator] trusted_optimum`` (suggest,
    status)."""
    from ..campaign.report import design_text

    line = (
        f"simulator's optimum ({o['evaluations']} simulated windows): "
        f"{design_text(spec.plant_space, o['design'])}; setting "
        f"{design_text(spec.control_space, o['control'])}; J_sim = {o['cost']:.6g}"
    )
    if o["prototype"] is None:
        return line
    if o["gap"] is None:
        return line + f"; built as design {o['prototype']}, not flown as the simulator says yet"
    if o["recommended"]:
        return (
            line + f"; design {o['prototype']} flew as the simulator says "
            f"({100 * o['gap']:.1f} %): the recommendation, at the simulator's setting"
        )
    return (
        line + f"; design {o['prototype']} did not fly as the simulator says "
        f"({100 * o['gap']:.1f} %): not the recommendation"
    )


_AS_BUILT = typer.Option(
    None,
    "--as-built",
    help="A measured plant value of the prototype, NAME=VALUE (repeat for each parameter); "
    "the outer GP learns at the as-built values.",
)
_NOTE = typer.Option(None, "--note", help="A free-text note kept with this flight.")


def _as_built(items: list[str] | None) -> dict[str, float] | None:
    """``--as-built NAME=VALUE ...`` as a mapping (each NAME once)."""
    from ..numbers import parse_float

    if not items:
        return None
    out: dict[str, float] = {}
    for item in items:
        name, eq, text = item.partition("=")
        name = name.strip()
        if not eq or not name:
            raise InvalidInputError("as_built", f"expected NAME=VALUE, got {item[:80]!r}")
        if name in out:
            raise InvalidInputError("as_built", f"{name!r} given twice")
        try:
            out[name] = parse_float(text.strip())
        except ValueError:
            raise InvalidInputError(
                "as_built", f"{name}: must be a number, got {text.strip()[:80]!r}"
            ) from None
    return out


@campaign_app.command("tune")
def tune(
    name: str = typer.Argument(..., help="The campaign's name."),
    design: int = typer.Option(
        ..., "--design", parser=strict_int, help="The id of the design being flown."
    ),
    as_built: list[str] = _AS_BUILT,
    note: str = _NOTE,
    db: Path = _DB,
) -> None:
    """The inner loop of one flight as JSON lines: a setting per window on stdout, the
    measured cost (or failure, or a veto: skipped) per window on stdin, then a done line."""
    _flight(name, design, db, as_built, note, again=False)


@campaign_app.command("refly")
def refly(
    name: str = typer.Argument(..., help="The campaign's name."),
    design: int = typer.Option(
        ..., "--design", parser=strict_int, help="The id of the complete design to fly again."
    ),
    as_built: list[str] = _AS_BUILT,
    note: str = _NOTE,
    db: Path = _DB,
) -> None:
    """Fly a complete design again (the same protocol as tune); its cost becomes the mean
    of its flights, with that mean's standard error."""
    _flight(name, design, db, as_built, note, again=True)


def _flight(
    name: str, design: int, db: Path, as_built: list[str] | None, note: str | None, again: bool
) -> None:
    from ..campaign.protocol import LabHungUp, PipeSession
    from ..errors import StateError

    command = "refly" if again else "tune"

    def write(line: str) -> None:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()

    def complain(line: str) -> None:
        typer.echo(line, err=True)

    flight: list[PipeSession] = []

    def saved() -> str:
        k = flight[0].k if flight else 0
        return (
            f"the {k} answered windows of design {design} are saved; continue the flight "
            f"with: codesign-bo campaign {command} {name} --design {design} --db {db}"
        )

    with interruptible(saved), user_errors(FLAGS):
        built = _as_built(as_built)
        with _load(name, db) as c:
            e = c.design(design)
            pipe = PipeSession(sys.stdin.readline, write, complain)
            # continue numbering after the windows an interrupted tuner committed
            if not again and not e.state.final:
                pipe.k = len(c.store.windows(design))
            elif again:  # a repeat flight under way: its own windows, numbered from 0
                running = [f for f in c.store.flights(design) if f["state"] == "running"]
                if running:
                    k0 = running[0]["first_window"]
                    pipe.k = sum(w.k >= k0 for w in c.store.windows(design))
            flight.append(pipe)
            if again or not e.state.final:
                # load the GP modules before the first window rather than at the first fitted
                # one, so that no window's answer waits for them while the rig hovers
                import codesign_bo.bo.acquisition  # noqa: F401
                import codesign_bo.bo.batch  # noqa: F401
                import codesign_bo.bo.surrogate  # noqa: F401
            try:
                fly = c.refly if again else c.tune
                done = fly(design, pipe, as_built=built, note=note)
            except LabHungUp as exc:
                typer.echo(
                    f"error: {command}: {exc}; the {pipe.k} answered windows are kept, run "
                    f"codesign-bo campaign {command} {name} --design {design} to continue",
                    err=True,
                )
                raise typer.Exit(code=1) from None
            except StateError as exc:
                typer.echo(f"error: {command}: {exc}", err=True)
                raise typer.Exit(code=2) from None
        write(json.dumps(done))
    extra = 0
    for line in sys.stdin:
        if line.strip():
            extra += 1
            complain(f"error: line: arrived after done and is ignored: {line.strip()[:80]!r}")
    if extra:
        raise typer.Exit(code=2)


@campaign_app.command("record")
def record(
    name: str = typer.Argument(..., help="The campaign's name."),
    results: Path = typer.Argument(..., help="CSV: id, cost [, control columns, status, reason]."),
    db: Path = _DB,
) -> None:
    """Record results measured outside the tuner (all rows, or none on any mistake)."""
    line = (
        f"a results file is recorded whole or not at all; see: codesign-bo campaign status {name}"
    )
    with interruptible(line), user_errors(FLAGS):
        with _load(name, db) as c:
            ids = c.record_csv(results)
            st = c.status()
    typer.echo(
        f"recorded {len(ids)} result(s); {st['designs']['pending'] + st['designs']['running']} "
        f"design(s) pending; converged: {st['converged']}"
    )


@campaign_app.command("retry")
def retry(
    name: str = typer.Argument(..., help="The campaign's name."),
    design: int = typer.Option(
        ..., "--design", parser=strict_int, help="The id of the failed design."
    ),
    db: Path = _DB,
) -> None:
    """Put a failed design back as pending (its failed attempt is kept in the archive)."""
    line = f"a retry is recorded whole or not at all; see: codesign-bo campaign status {name}"
    with interruptible(line), user_errors(FLAGS):
        with _load(name, db) as c:
            attempt = c.retry(design)
    typer.echo(f"design {design} is pending again (failed attempt {attempt + 1} archived)")


@campaign_app.command("abandon")
def abandon(
    name: str = typer.Argument(..., help="The campaign's name."),
    design: int = typer.Option(
        ..., "--design", parser=strict_int, help="The id of the design that cannot be flown."
    ),
    reason: str = typer.Option(
        ..., "--reason", help="Why (a broken print, a channel fault): kept with the design."
    ),
    db: Path = _DB,
) -> None:
    """A prototype that could not be built or flown for reasons outside its design: it
    teaches the optimizer nothing (unlike a failure); suggest --more replaces it."""
    line = f"an abandon is recorded whole or not at all; see: codesign-bo campaign status {name}"
    with interruptible(line), user_errors(FLAGS):
        with _load(name, db) as c:
            c.abandon(design, reason)
            slots = len(c.replacement_slots())
    typer.echo(
        f"design {design} abandoned ({reason.strip()}); it teaches the optimizer nothing. "
        f"Replace it in its batch with: codesign-bo campaign suggest {name} --more {slots}"
    )


@campaign_app.command("simulate")
def simulate(
    name: str = typer.Argument(..., help="The campaign's name."),
    designs: int = typer.Option(
        None,
        "--designs",
        parser=strict_int,
        help="Simulated designs in all (default: the space file's simulator.designs, 48).",
    ),
    workers: int = typer.Option(
        None, "--workers", parser=strict_int, help="Worker processes (default: this one)."
    ),
    source: Path = typer.Option(
        None, "--from", help="Import instead: a reproduce or benchmark store (.sqlite)."
    ),
    runs: list[str] = typer.Option(
        None, "--run", help="With --from: import only this run or task (repeatable)."
    ),
    db: Path = _DB,
) -> None:
    """Simulated evaluations into the campaign file: space-filling designs tuned in the
    simulator and a simulated flight of each pending prototype (never prototypes, never
    priced); suggest then uses both sources."""

    from ..campaign.names import shown

    again = f"codesign-bo campaign simulate {name} --db {db}" + (
        f" --designs {designs}" if designs is not None else ""
    )
    if source is not None:
        line = "an import is recorded whole or not at all; nothing was imported"
    else:
        line = f"every finished simulation is saved; finish with: {again}"
    with interruptible(line) as stop, user_errors(FLAGS):
        if runs and source is None:
            raise InvalidInputError("runs", "needs --from STORE")
        if source is not None and (designs is not None or workers is not None):
            raise InvalidInputError("from", "imports only; simulate with --designs in another call")
        with _load(name, db) as c:
            if source is not None:
                r = c.import_simulated(source, runs or None)
                typer.echo(
                    f"campaign {shown(name)}: imported {r['imported']} simulated result(s)"
                    + (f" and {r['failed']} failure(s)" if r["failed"] else "")
                    + f" from {r['runs']} run(s) of {source}"
                    + (f"; {r['outside']} outside the space left out" if r["outside"] else "")
                    + (f"; {r['skipped_runs']} run(s) imported before" if r["skipped_runs"] else "")
                )
                return
            c.require_simulator()  # before the progress bar
            with _simulation_bars("simulate") as bars:
                bar = bars.add_task("simulations", total=None)
                stop.on_interrupt(bars.stop)
                r = c.simulate(
                    designs,
                    workers=workers,
                    progress=lambda done, total: bars.update(bar, total=total, completed=done),
                )
    typer.echo(
        f"campaign {shown(name)}: simulated {r['designs']} design(s) and {r['flights']} "
        f"prototype flight(s) now"
        + (f" ({r['failed']} did not fly in the simulator)" if r["failed"] else "")
        + f"; {r['total_designs']} simulated designs and {r['total_flights']} flights in all, "
        f"{r['wall_time_s']:.1f} s of simulation (not prototypes, not priced); next: "
        f"codesign-bo campaign suggest {name}"
    )


@campaign_app.command("status")
def status(
    name: str = typer.Argument(..., help="The campaign's name."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    db: Path = _DB,
) -> None:
    """Batches, pending designs, the best design and setting, Eq. 24, the spend so far."""
    from ..campaign.names import shown

    with interruptible(_READ_ONLY), user_errors(FLAGS):
        with _load(name, db, read_only=True) as c:
            st = c.status()
    if as_json:
        typer.echo(json.dumps(st))
        return
    d = st["designs"]
    typer.echo(
        f"campaign {shown(name)}: {st['batches']} batch(es); {d['complete']} complete, "
        f"{d['failed']} failed, "
        + (f"{d['abandoned']} abandoned, " if d.get("abandoned") else "")
        + f"{d['pending'] + d['running']} pending"
    )
    if any(n > 1 for n in st["flights"].values()):
        typer.echo(
            "flights per design: " + ", ".join(f"{i}: {n}" for i, n in st["flights"].items())
        )
    from ..campaign.report import design_text

    plant, control = c.spec.plant_space, c.spec.control_space
    for p in st["pending"]:
        typer.echo(
            f"  pending {p['id']}: {design_text(plant, p['design'])}"
            + ("  (flying)" if p["state"] == "running" else "")
        )
    b = st["best"]
    if b:
        typer.echo(
            f"best: design {b['id']}: {design_text(plant, b['design'])}; "
            f"setting {design_text(control, b['control'])}; J = {b['cost']:.6g}"
            + ("" if b.get("cost_se") is None else f" +- {b['cost_se']:.3g}")
            + ("" if b.get("flights", 1) == 1 else f" ({b['flights']} flights)")
        )
        if b.get("as_built"):
            typer.echo(f"  as built: {design_text(plant, b['design'] | b['as_built'])}")
    typer.echo(f"stopped: {st['stop_reason']}" if st["stopped"] else "Eq. 24: not converged yet")
    typer.echo(f"spend so far (Eq. 50): ${st['spend_usd']:,.2f}")
    sim = st.get("simulated")
    if sim:
        typer.echo(
            f"simulated (not prototypes, not priced): {sim['designs']} designs"
            + (f", {sim['failed']} that did not fly" if sim["failed"] else "")
            + (f", {sim['imported']} imported" if sim["imported"] else "")
            + f", {sim['flights']} prototype flights"
            + (
                f", {sim['optimum_windows']} windows searching its optimum"
                if sim.get("optimum_windows")
                else ""
            )
            + f"; {sim['wall_time_s']:.1f} s of simulation"
        )
    if st.get("simulator_trust"):
        typer.echo(trust_text(st["simulator_trust"]))
    if st.get("simulator_optimum"):
        typer.echo(optimum_text(c.spec, st["simulator_optimum"]))


@campaign_app.command("report")
def report(
    name: str = typer.Argument(..., help="The campaign's name."),
    out: Path = typer.Option(Path("campaign-report"), "--out", help="Output directory."),
    design: int = typer.Option(
        None, "--design", parser=strict_int, help="Fig. 7 for this design (default: best)."
    ),
    db: Path = _DB,
) -> None:
    """Fig. 6 (convergence), Fig. 7 (one design's inner loop) and an HTML page."""
    with interruptible(_READ_ONLY), user_errors(FLAGS):
        with _load(name, db, read_only=True) as c:
            page = c.report(out, design)
    typer.echo(f"report: {page}")


@campaign_app.command("export")
def export(
    name: str = typer.Argument(..., help="The campaign's name."),
    fmt: str = typer.Option("csv", "--format", help="csv or json."),
    out: Path = typer.Option(None, "--out", help="Write here (default: stdout)."),
    db: Path = _DB,
) -> None:
    """Every design, result and window (CSV: one row per window; JSON: nested)."""
    from ..campaign.report import export_text

    with interruptible(_READ_ONLY), user_errors(FLAGS):
        if out is not None:
            check_output_file(out, "--out")
        with _load(name, db, read_only=True) as c:
            text = export_text(c, fmt)
        if out is None:
            sys.stdout.write(text)
        else:
            try:
                write_atomically(out, lambda tmp: tmp.write_text(text))
            except OSError as exc:  # a full disk
                raise InvalidInputError(
                    "out", f"cannot write {str(out)!r}: {exc.strerror}"
                ) from None
            typer.echo(f"exported to {out}", err=True)


@campaign_app.command("backup")
def backup(
    name: str = typer.Argument(..., help="The campaign's name."),
    to: Path = typer.Option(..., "--to", help="The copy to write (a campaign file of its own)."),
    db: Path = _DB,
) -> None:
    """A consistent copy of the campaign (SQLite's online backup), taken while a tuner or
    another command may be writing; open it with --db FILE."""
    from ..campaign.names import shown
    from ..store import Store

    line = f"the campaign file is unchanged and {to} is as it was (no copy was written)"
    with interruptible(line) as stop, user_errors(FLAGS):
        check_output_file(to, "--to")
        stop.on_interrupt(lambda: Store.backup_partial(to).unlink(missing_ok=True))
        with _load(name, db, read_only=True) as c:
            size = c.backup(to)
    typer.echo(f"campaign {shown(name)} copied to {to} ({size:,} bytes); open it with --db {to}")
