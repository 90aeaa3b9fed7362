"""``campaign report`` and ``campaign export``: the reproduction's figures and an HTML page,
and every design, result and window as CSV or JSON, from a campaign's own data."""

from __future__ import annotations

import csv
import html
import io
import json
from pathlib import Path
from typing import Any

from ..errors import InvalidInputError
from ..reproduce import figures
from .core import Campaign

__all__ = ["export_text", "write_report"]


def _label(p: Any) -> str:
    return f"{p.name} [{p.unit}]" if p.unit else p.name


def write_report(campaign: Campaign, out: str | Path, design_id: int | None = None) -> Path:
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
    control = spec.control_space.parameters[0]
    made: list[str] = []
    if rows:
        figures.fig6_convergence(
            {spec.batch_size: rows},
            out / "fig6_convergence.png",
            plant=[(p.name, _label(p), 1.0) for p in spec.plant_space.parameters],
            control=(control.name, _label(control) + " (best)"),
        )
        made.append("fig6_convergence.png")
    if design_id is None and status["best"] is not None:
        design_id = status["best"]["id"]
    if design_id is not None:
        e = campaign.design(design_id)
        windows = [
            {"k": w.k, "control": w.control, "cost": w.cost, "success": w.success}
            for w in campaign.store.windows(e.id)
        ]
        if windows:
            figures.fig7_windows(
                windows,
                spec.schedule.window_s,
                (control.name, _label(control)),
                f"design {e.id} ({', '.join(f'{k} = {v:.4g}' for k, v in e.design.items())})",
                out / "fig7_inner_loop.png",
            )
            made.append("fig7_inner_loop.png")
    page = out / "report.html"
    esc = html.escape
    best = status["best"]
    rows_html = "".join(
        f"<tr><td>{r['id']}</td><td>{r['iteration'] + 1}</td><td>{esc(r['state'])}</td>"
        f"<td>{esc(json.dumps(r['design']))}</td><td>{esc(json.dumps(r['control_best']))}</td>"
        f"<td>{_num(r['cost'])}</td>"
        f"<td>{esc(r['failure_reason'] or '')}</td></tr>"
        for r in rows
    )
    figs = "".join(f'<figure><img src="{f}" style="max-width:100%"></figure>' for f in made)
    page.write_text(
        f"""<!doctype html>
<html><head><meta charset="utf-8"><title>campaign {esc(campaign.name)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}}
td,th{{border:1px solid #ccc;padding:3px 6px}} table{{border-collapse:collapse}}</style></head>
<body><h1>Campaign {esc(campaign.name)}</h1>
<p>{status["batches"]} batches; designs: {esc(json.dumps(status["designs"]))};
converged (Eq. 24): {status["converged"]} ({esc(status["stop_reason"])});
spend so far (Eq. 50): ${status["spend_usd"]:,.0f}.</p>
<p>Best: {esc(json.dumps(best)) if best else "no result yet"}.</p>
{figs}
<h2>Designs</h2><table><tr><th>id</th><th>iteration</th><th>state</th><th>design</th>
<th>best setting</th><th>J</th><th>failure</th></tr>{rows_html}</table>
<h2>Space file</h2><pre>{esc(json.dumps(spec.to_mapping(), indent=1))}</pre>
</body></html>
""",
        encoding="utf-8",
    )
    return page


def export_text(campaign: Campaign, fmt: str = "csv") -> str:
    """Every design, result and window: JSON (nested), or CSV (one row per window, a design
    without windows on a row of its own)."""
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
        ["id", "iteration", "index", "state", "cost", *plant]
        + [f"best_{n}" for n in control]
        + ["failure_reason", "window", *control, "window_cost", "window_success", "message"]
    )
    for d in data["designs"]:
        head = [d["id"], d["iteration"], d["index"], d["state"], _cell(d["cost"])]
        head += [repr(d["design"][n]) for n in plant]
        head += [_cell((d["control_best"] or {}).get(n)) for n in control]
        head += [d["failure_reason"] or ""]
        if not d["windows"]:
            w.writerow(head + [""] * (len(control) + 4))
        for win in d["windows"]:
            w.writerow(
                head
                + [win["k"], *(repr(win["control"][n]) for n in control)]
                + [_cell(win["cost"]), "ok" if win["success"] else "failed", win["message"]]
            )
    return out.getvalue()


def _num(v: float | None) -> str:
    return "" if v is None else f"{v:.6g}"


def _cell(v: Any) -> str:
    return "" if v is None else repr(v)
