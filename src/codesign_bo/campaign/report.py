"""``campaign report`` and ``campaign export``: a page a lab manager reads at a glance (where
the campaign stands, what it cost, what to fly next, every design in a table, Figs. 6 and 7,
the space file as its author wrote it), and every design, result and window as CSV or JSON.

The page is drawn from anything that shows a campaign as :class:`~codesign_bo.campaign.Campaign`
does (:class:`CampaignView`); this module does not import the campaign's core, which calls it.
"""

from __future__ import annotations

import csv
import html
import io
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

from ..economics import CostParameters
from ..errors import InvalidInputError
from ..figures import fig6_convergence, fig7_windows
from ..formatting import number, param_label, param_value, usd
from ..space import Space

__all__ = [
    "CampaignView",
    "STATE_WORDS",
    "design_text",
    "export_text",
    "space_file_text",
    "to_toml",
    "write_report",
]

#: an evaluation state as the report says it
STATE_WORDS = {
    "pending": "waiting to be flown",
    "running": "being flown",
    "complete": "complete",
    "failed": "failed",
    "abandoned": "abandoned (not built or not flown; teaches nothing)",
}


class CampaignView(Protocol):
    """What the report reads of a campaign (:class:`~codesign_bo.campaign.Campaign` has it)."""

    name: str
    spec: Any
    store: Any

    def status(self) -> Mapping[str, Any]: ...
    def design(self, evaluation_id: int) -> Any: ...
    def history_rows(self) -> list[dict[str, Any]]: ...
    def space_file(self) -> dict[str, Any] | None: ...
    def export(self) -> dict[str, Any]: ...


def design_text(space: Space, design: Mapping[str, float] | None) -> str:
    """``k = 88.7 N/m, c = 4.10 N s/m``: each parameter at its precision, with its unit."""
    if not design:
        return "-"
    return ", ".join(
        f"{p.name} = {param_value(p, design.get(p.name))}{' ' + p.unit if p.unit else ''}"
        for p in space.parameters
    )


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    return json.dumps(str(v), ensure_ascii=False)  # a TOML basic string


def to_toml(data: Mapping[str, Any]) -> str:
    """A space file's mapping (:meth:`CampaignSpec.to_mapping`) written as TOML again: top
    keys, then ``[table]`` and ``[table.name]`` sections (empty strings and None left out).

    >>> print(to_toml({"batch_size": 2, "plant": {"k": {"lower": 1.0, "upper": 2.0,
    ...     "unit": "N/m", "description": ""}}, "outer": {"relative": True}}))
    batch_size = 2
    <BLANKLINE>
    [plant.k]
    lower = 1.0
    upper = 2.0
    unit = "N/m"
    <BLANKLINE>
    [outer]
    relative = true
    <BLANKLINE>
    """
    lines: list[str] = []

    def keys(section: Mapping[str, Any]) -> list[str]:
        return [
            f"{k} = {_toml_value(v)}"
            for k, v in section.items()
            if v is not None and v != "" and not isinstance(v, Mapping)
        ]

    lines += keys(data)
    for name, section in data.items():
        if not isinstance(section, Mapping):
            continue
        own = keys(section)
        subs = {k: v for k, v in section.items() if isinstance(v, Mapping)}
        if own or not subs:
            lines += ["", f"[{name}]", *own]
        for sub, table in subs.items():
            lines += ["", f"[{name}.{sub}]", *keys(table)]
    return "\n".join(lines).lstrip("\n") + "\n"


def space_file_text(campaign: CampaignView) -> tuple[str, str]:
    """The space file to show and a sentence saying what it is: the text kept at ``campaign
    init``, or, for a campaign that has none kept, its stored settings written as TOML."""
    source = campaign.space_file()
    if source and isinstance(source.get("text"), str):
        note = f"As written in <code>{html.escape(str(source.get('path', '')))}</code> at init"
        if source.get("batch_size_option") is not None:
            note += f"; <code>--batch-size {int(source['batch_size_option'])}</code> overrode its batch size"
        return source["text"], note + "."
    return to_toml(campaign.spec.to_mapping()), (
        "This campaign does not hold the text of its space file (it was made from Python, or "
        "before campaigns kept it); these are the settings it was made with, as a space file."
    )


def _spend_note(spec: Any) -> str:
    # the prices apart from the experiment length (which the windows give)
    mine = {k: v for k, v in spec.cost_parameters.to_dict().items() if k != "t_exp_s"}
    table4 = {k: v for k, v in CostParameters().to_dict().items() if k != "t_exp_s"}
    default = mine == table4
    return "Eq. 50, " + ("Table 4 prices" if default else "the space file's prices")


def _facts(campaign: CampaignView, status: Mapping[str, Any]) -> str:
    spec = campaign.spec
    d = {k: int(v) for k, v in status["designs"].items()}
    flown = d.get("complete", 0) + d.get("failed", 0)
    parts = [f"{flown} flown ({d.get('complete', 0)} complete, {d.get('failed', 0)} failed)"]
    if d.get("running"):
        parts.append(f"{d['running']} being flown")
    if d.get("pending"):
        parts.append(f"{d['pending']} waiting to be flown")
    waiting = [p["id"] for p in status["pending"]]
    if status["converged"]:
        state = f"Converged: {status['stop_reason']}."
    elif status["stopped"]:
        state = f"Stopped: {status['stop_reason']}."
    else:
        state = "Running: Eq. 24 has not declared convergence yet."
    if waiting:
        nxt = (
            f"Fly design{'s' if len(waiting) > 1 else ''} {', '.join(map(str, waiting))} "
            "(<code>campaign tune</code>, or <code>campaign record</code> with measured results)."
        )
    elif status["stopped"]:
        nxt = "Nothing: the campaign has stopped; build the best design."
    else:
        nxt = "Ask for the next batch (<code>campaign suggest</code>)."
    best = status["best"]
    best_html = (
        "no result yet"
        if best is None
        else f"design {best['id']}: {html.escape(design_text(spec.plant_space, best['design']))}; "
        f"best setting {html.escape(design_text(spec.control_space, best['control']))}; "
        f"J = {number(best['cost'])}"
    )
    rows = (
        ("State", state),
        ("Designs", html.escape(", ".join(parts))),
        ("Batches", f"{status['batches']} (batch size {status['batch_size']})"),
        ("Spend so far", f"{usd(status['spend_usd'])} ({_spend_note(spec)})"),
        ("Best so far", best_html),
    )
    sim = status.get("simulated")
    if sim:
        rows += (
            (
                "Simulated",
                f"{sim['designs']} designs"
                + (f" ({sim['failed']} more did not fly)" if sim["failed"] else "")
                + (f", {sim['imported']} imported" if sim["imported"] else "")
                + f", {sim['flights']} prototype flights: {sim['wall_time_s']:.0f} s of "
                "simulation, not prototypes and not priced",
            ),
        )
    optimum = status.get("simulator_optimum")
    if optimum:  # [simulator] trusted_optimum, searched once the first prototypes agreed
        said = (
            "not built yet: the next batch starts at it"
            if optimum["prototype"] is None
            else f"built as design {optimum['prototype']}, not flown yet"
            if optimum["gap"] is None
            else f"design {optimum['prototype']} flew as the simulator says "
            f"({100 * optimum['gap']:.1f} %): the best, at the simulator's setting"
            if optimum["recommended"]
            else f"design {optimum['prototype']} did not fly as the simulator says "
            f"({100 * optimum['gap']:.1f} %)"
        )
        rows += (
            (
                "Simulator's optimum",
                html.escape(
                    f"{design_text(spec.plant_space, optimum['design'])}; setting "
                    f"{design_text(spec.control_space, optimum['control'])}; J_sim = "
                    f"{optimum['cost']:.6g} ({optimum['evaluations']} simulated windows); " + said
                ),
            ),
        )
    rows += (("Next", nxt),)
    return (
        '<table class="facts">'
        + "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in rows)
        + "</table>"
    )


def _designs_table(spec: Any, rows: Sequence[Mapping[str, Any]]) -> str:
    plant, control = spec.plant_space.parameters, spec.control_space.parameters
    head = ["design", "batch", "element", "state"]
    head += [param_label(p) for p in plant]
    built_any = any(r.get("as_built") for r in rows)
    if built_any:
        head += [f"as built {param_label(p)}" for p in plant]
    head += [f"best {param_label(p)}" for p in control]
    head += ["J", "flights", "why it failed", "notes"]
    body = []
    for r in rows:
        best = r.get("control_best") or {}
        state = "abandoned" if r.get("abandoned") is not None else str(r["state"])
        reason = r.get("failure_reason") or ("no reason given" if state == "failed" else "")
        built = r.get("as_built") or {}
        notes = "; ".join(
            (f"flight {f['flight'] + 1}: " if len(r.get("flights") or []) > 1 else "") + f["note"]
            for f in r.get("flights") or []
            if f["note"]
        )
        se = r.get("cost_se") if state == "complete" else None
        cost = number(r.get("cost")) + ("" if se is None else f" &plusmn; {number(se)}")
        cells = [
            f'<td class="n">{r["id"]}</td>',
            f'<td class="n">{r["iteration"] + 1}</td>',
            f'<td class="n">{r["index"] + 1}</td>',
            f"<td>{STATE_WORDS.get(state, html.escape(state))}</td>",
            *(f'<td class="n">{param_value(p, r["design"].get(p.name))}</td>' for p in plant),
            *(
                f'<td class="n">{param_value(p, built.get(p.name)) if p.name in built else ""}</td>'
                for p in (plant if built_any else [])
            ),
            *(f'<td class="n">{param_value(p, best.get(p.name))}</td>' for p in control),
            f'<td class="n">{cost}</td>',
            f'<td class="n">{r.get("n_flights", "")}</td>',
            f"<td>{html.escape(str(reason))}</td>",
            f"<td>{html.escape(notes)}</td>",
        ]
        body.append(f'<tr class="{html.escape(state)}">{"".join(cells)}</tr>')
    return (
        "<table><tr>"
        + "".join(f"<th>{html.escape(h)}</th>" for h in head)
        + "</tr>"
        + "".join(body)
        + "</table>"
    )


_STYLE = """body{font-family:sans-serif;max-width:1100px;margin:auto;padding:0 1em}
td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}
table{border-collapse:collapse;margin:0.6em 0} td.n{text-align:right;font-variant-numeric:tabular-nums}
table.facts th{background:#f4f4f4;width:9em} tr.failed td{background:#fdecea}
tr.pending td,tr.running td{color:#555;background:#f7f7f7}
pre{background:#f7f7f7;border:1px solid #ddd;padding:0.6em;overflow-x:auto}"""


def write_report(campaign: CampaignView, out: str | Path, design_id: int | None = None) -> Path:
    """Fig. 6 (convergence), Fig. 7 (the inner loop of ``design_id``, default the best
    design) and ``report.html`` in directory ``out``; returns the page's path."""
    out = Path(out)
    spec = campaign.spec
    status = campaign.status()
    if design_id is not None:
        campaign.design(design_id)  # an unknown design is refused before anything is made
    try:
        if out.exists() and not out.is_dir():
            raise InvalidInputError("out", f"{str(out)!r} exists and is not a directory")
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a name too long, a read-only folder...
        shown = str(out) if len(str(out)) <= 80 else str(out)[:77] + "..."
        raise InvalidInputError("out", f"cannot create {shown!r}: {exc.strerror}") from None
    rows = campaign.history_rows()
    lab = {d["id"]: d for d in campaign.export()["designs"]}
    counts = status.get("flights", {})
    table_rows = [
        dict(r)
        | {k: lab.get(r["id"], {}).get(k) for k in ("as_built", "abandoned", "flights", "cost_se")}
        | {"n_flights": counts.get(str(r["id"]), 0)}
        for r in rows
    ]
    control = spec.control_space.parameters[0]
    made: list[tuple[str, str]] = []
    if rows:
        fig6_convergence(
            {spec.batch_size: rows},
            out / "fig6_convergence.png",
            plant=[(p.name, param_label(p), 1.0) for p in spec.plant_space.parameters],
            control=(control.name, f"best {param_label(control)}"),
        )
        made.append(
            (
                "fig6_convergence.png",
                "Fig. 6: each design per batch; filled: complete, cross: failed, hollow: "
                "waiting to be flown. The setting and cost rows show complete designs only.",
            )
        )
    if design_id is None and status["best"] is not None:
        design_id = status["best"]["id"]
    if design_id is not None:
        e = campaign.design(design_id)
        windows = [
            {"k": w.k, "control": w.control, "cost": w.cost, "success": w.success}
            for w in campaign.store.windows(e.id)
        ]
        if windows:
            fig7_windows(
                windows,
                spec.schedule.window_s,
                (control.name, param_label(control)),
                f"design {e.id} ({design_text(spec.plant_space, e.design)})",
                out / "fig7_inner_loop.png",
            )
            failed = sum(not w["success"] for w in windows)
            made.append(
                (
                    "fig7_inner_loop.png",
                    f"Fig. 7: the inner loop of design {e.id}, {len(windows)} windows"
                    + (f", {failed} failed (shaded, no cost)" if failed else "")
                    + ".",
                )
            )
    text, note = space_file_text(campaign)
    esc = html.escape
    figs = "".join(
        f'<figure><img src="{f}" style="max-width:100%"><figcaption>{esc(c)}</figcaption></figure>'
        for f, c in made
    )
    page = out / "report.html"
    page.write_text(
        f"""<!doctype html>
<html><head><meta charset="utf-8"><title>campaign {esc(campaign.name)}</title>
<style>{_STYLE}</style></head>
<body><h1>Campaign {esc(campaign.name)}</h1>
{_facts(campaign, status)}
{figs}
<h2>Designs</h2>{_designs_table(spec, table_rows)}
<h2>Space file</h2><p>{note}</p><pre>{esc(text)}</pre>
</body></html>
""",
        encoding="utf-8",
    )
    return page


def export_text(campaign: CampaignView, fmt: str = "csv") -> str:
    """Every design, result and window: JSON (nested), or CSV (one row per window, a design
    without windows on a row of its own; each plant parameter's designed value beside its
    ``<name>_as_built`` value, empty where not measured; ``state`` says ``abandoned``,
    ``window_success`` ``ok``, ``failed`` or ``skipped``; ``flight`` numbers the design's
    flights from 0 and ``note`` is that flight's note)."""
    data = campaign.export()
    if fmt == "json":
        return json.dumps(data, indent=1) + "\n"
    if fmt != "csv":
        raise InvalidInputError("format", f"must be csv or json, got {fmt!r}")
    spec = campaign.spec
    plant, control = spec.plant_space.names, spec.control_space.names
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(
        ["id", "iteration", "index", "state", "cost", "cost_se"]
        + [c for n in plant for c in (n, f"{n}_as_built")]
        + [f"best_{n}" for n in control]
        + ["failure_reason", "flights", "flight", "note", "window", *control]
        + ["window_cost", "window_success", "message"]
    )
    for d in data["designs"]:
        state = "abandoned" if d.get("abandoned") is not None else d["state"]
        se = d.get("cost_se") if state == "complete" else None
        built = d.get("as_built") or {}
        flights = d.get("flights") or []
        notes = {f["flight"]: f["note"] for f in flights}
        n_flights = 0 if state in ("pending", "running", "abandoned") else 1
        n_flights += sum(f["flight"] > 0 and f["state"] != "running" for f in flights)
        head = [d["id"], d["iteration"], d["index"], state, _cell(d["cost"]), _cell(se)]
        head += [c for n in plant for c in (repr(d["design"][n]), _cell(built.get(n)))]
        head += [_cell((d["control_best"] or {}).get(n)) for n in control]
        head += [d["failure_reason"] or "", n_flights]
        if not d["windows"]:
            w.writerow(head + ["", notes.get(0, "")] + [""] * (len(control) + 4))
        for win in d["windows"]:
            f = win.get("flight", 0)
            ok = "ok" if win["success"] else "skipped" if win.get("skipped") else "failed"
            w.writerow(
                head
                + [f, notes.get(f, ""), win["k"], *(repr(win["control"][n]) for n in control)]
                + [_cell(win["cost"]), ok, win["message"]]
            )
    return out.getvalue()


def _cell(v: Any) -> str:
    return "" if v is None else repr(v)
