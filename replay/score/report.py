"""``report.html``: one self-contained page (inline SVG plots, no scripts, no network).

Sections: run facts, totals, per class, error vs. prediction horizon,
distribution of per-log minFDE, worst logs (linked to their augmented logs
when ``--write-logs`` kept them), failed logs, logs read from several files
(split parts merged into one job); with ``--compare OTHER`` every
table gains the other run's value and the delta, and the plots both runs.
"""

from __future__ import annotations

import html
import io
import json
import math
import os
from pathlib import Path
from typing import Any

from replay.score.results import CLASS_ORDER, ResultsError, read_table

METRIC_LABELS = {"min_ade_m": "minADE (m)", "min_fde_m": "minFDE (m)", "miss_rate": "MR"}
WORST = 10
_CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}th,td{border:1px solid #ccc;
padding:3px 8px;text-align:right}th{background:#f0f0f0}td.l,th.l{text-align:left}
.better{color:#070}.worse{color:#b00}.plots{display:flex;flex-wrap:wrap;gap:1em}
.fail{color:#b00}code{background:#f5f5f5;padding:0 3px}"""


def _load(out_dir: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    path = out_dir / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ResultsError(f"Could not read {path}: {err}") from None
    return summary, read_table(out_dir)


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, int) and not isinstance(v, bool):
        return str(v)
    return f"{float(v):.{digits}f}"


def _delta_cell(mine: Any, other: Any) -> str:
    """Other run's value and mine − other (lower is better for every metric here)."""
    if mine is None or other is None or not all(math.isfinite(float(x)) for x in (mine, other)):
        return "<td>–</td><td>–</td>"
    d = float(mine) - float(other)
    cls = "better" if d < 0 else "worse" if d > 0 else ""
    return f"<td>{_fmt(other)}</td><td class='{cls}'>{d:+.3f}</td>"


def _class_table(totals: dict[str, Any], other: dict[str, Any] | None) -> str:
    head = "<tr><th class='l'>class</th><th>scored</th>"
    for label in METRIC_LABELS.values():
        head += f"<th>{label}</th>" + ("<th>other</th><th>Δ</th>" if other is not None else "")
    body = []
    for name in sorted(totals, key=lambda n: CLASS_ORDER.index(n) if n in CLASS_ORDER else 99):
        t = totals[name]
        o = (other or {}).get(name, {})
        cells = f"<td class='l'>{html.escape(name)}</td><td>{_fmt(t.get('scored'))}</td>"
        for key in METRIC_LABELS:
            cells += f"<td>{_fmt(t.get(key))}</td>"
            if other is not None:
                cells += _delta_cell(t.get(key), o.get(key))
        body.append(f"<tr>{cells}</tr>")
    return f"<table>{head}</tr>{''.join(body)}</table>"


def _svg(fig: Any) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight")
    text = buf.getvalue()
    return text[text.index("<svg") :]  # drop the XML prolog and doctype


def _log_rows(table: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per-log rows of scored (ok) logs."""
    return [r for r in table if r["kind"] == "log" and r["status"] == "ok"]


def _plots(
    summary: dict[str, Any],
    table: list[dict[str, Any]],
    other: tuple[dict[str, Any], list[dict[str, Any]]] | None,
    names: tuple[str, str],
) -> str:
    try:
        import matplotlib
    except ImportError:
        return "<p>Plots need matplotlib: <code>pip install 'silm-replay[report]'</code>.</p>"
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = []
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    for (s, _), label in zip([(summary, table), *([other] if other else [])], names, strict=False):
        hz = s.get("horizons") or []
        if hz:
            ax.plot(
                [h["horizon_s"] for h in hz], [h["mean_de_m"] for h in hz], marker="o", label=label
            )
    ax.set_xlabel("prediction horizon (s)")
    ax.set_ylabel("displacement of best mode (m)")
    ax.set_title("Error vs. prediction horizon")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    figs.append(_svg(fig))
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    runs = [(summary, table), *([other] if other else [])]
    values = [
        [r["min_fde_m"] for r in _log_rows(t) if math.isfinite(r["min_fde_m"])] for _, t in runs
    ]
    flat = [v for vs in values for v in vs]
    if flat:
        import numpy as np

        bins = np.histogram_bin_edges(flat, bins=min(20, max(5, len(flat) // 2)))
        for vs, label in zip(values, names, strict=False):
            if vs:
                ax.hist(vs, bins=[float(b) for b in bins], alpha=0.6, label=label)
    ax.set_xlabel("per-log minFDE (m)")
    ax.set_ylabel("logs")
    ax.set_title("Distribution of per-log minFDE")
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    figs.append(_svg(fig))
    plt.close(fig)
    return "<div class='plots'>" + "".join(f"<div>{f}</div>" for f in figs) + "</div>"


def _link(out_dir: Path, augmented: Any) -> str:
    if not isinstance(augmented, str) or not augmented:
        return "–"
    rel = os.path.relpath(augmented, out_dir)
    return f"<a href='{html.escape(Path(rel).as_posix())}'>{html.escape(Path(augmented).name)}</a>"


def _worst(
    out_dir: Path, table: list[dict[str, Any]], other_table: list[dict[str, Any]] | None
) -> str:
    logs = sorted(
        _log_rows(table),
        key=lambda r: -r["min_fde_m"] if math.isfinite(r["min_fde_m"]) else math.inf,
    )[:WORST]
    other_fde = {r["log"]: r["min_fde_m"] for r in _log_rows(other_table or [])}
    head = (
        "<tr><th class='l'>log</th><th>scored</th><th>minADE (m)</th><th>minFDE (m)</th>"
        "<th>MR</th>"
        + ("<th>other minFDE</th><th>Δ</th>" if other_table is not None else "")
        + "<th>scoring (s)</th><th class='l'>augmented log</th></tr>"
    )
    body = []
    for r in logs:
        cells = (
            f"<td class='l'>{html.escape(str(r['log']))}</td><td>{int(r['scored'])}</td>"
            f"<td>{_fmt(r['min_ade_m'])}</td><td>{_fmt(r['min_fde_m'])}</td>"
            f"<td>{_fmt(r['miss_rate'])}</td>"
        )
        if other_table is not None:
            cells += _delta_cell(r["min_fde_m"], other_fde.get(r["log"]))
        cells += (
            f"<td>{_fmt(r['duration_s'], 1)}</td>"
            f"<td class='l'>{_link(out_dir, r['augmented_path'])}</td>"
        )
        body.append(f"<tr>{cells}</tr>")
    return f"<table>{head}{''.join(body)}</table>"


def _failed(summary: dict[str, Any]) -> str:
    failed = summary.get("failed_logs") or []
    if not failed:
        return "<p>No log failed.</p>"
    rows = "".join(
        f"<tr><td class='l'>{html.escape(f['log'])}</td>"
        f"<td class='l fail'><code>{html.escape(f['error'])}</code></td></tr>"
        for f in failed
    )
    return f"<table><tr><th class='l'>log</th><th class='l'>error</th></tr>{rows}</table>"


def _merged(summary: dict[str, Any]) -> str:
    merged = summary.get("merged_logs") or []
    if not merged:
        return "<p>Every log was read from one file or rosbag2 directory.</p>"
    rows = "".join(
        f"<tr><td class='l'>{html.escape(str(m['log']))}</td><td class='l'>"
        + "<br>".join(html.escape(Path(p).name) for p in m["parts"])
        + "</td></tr>"
        for m in merged
    )
    return (
        "<p>Split parts of one recording (consecutive names, same channels, contiguous "
        "in time), scored as one log:</p>"
        f"<table><tr><th class='l'>log</th><th class='l'>parts</th></tr>{rows}</table>"
    )


def render_report(out_dir: Path, compare: Path | None = None) -> str:
    """The report page of ``out_dir`` (and deltas against ``compare``) as HTML text.

    Raises:
        ResultsError: a directory lacks ``summary.json`` or the results table.
    """
    summary, table = _load(out_dir)
    other = _load(compare) if compare is not None else None
    mine_name = f"this run ({summary.get('model', '?')})"
    other_name = f"other ({other[0].get('model', '?')})" if other else ""
    totals = summary.get("totals", {})
    facts = (
        f"{summary.get('logs', 0)} logs: {summary.get('ok', 0)} ok, "
        f"{summary.get('failed', 0)} failed, {summary.get('skipped', 0)} reused from an "
        f"earlier run; model <code>{html.escape(str(summary.get('model')))}</code>, config "
        f"<code>{html.escape(str(summary.get('config_hash')))}</code>, executor "
        f"{html.escape(str(summary.get('executor')))} × {summary.get('workers')}, wall "
        f"{_fmt(summary.get('wall_s'), 1)} s"
        + (" — <b>interrupted</b>" if summary.get("interrupted") else "")
    )
    compare_note = (
        f"<p>Compared with <code>{html.escape(str(compare))}</code> "
        f"({html.escape(other_name)}); Δ = this − other, lower is better.</p>"
        if other
        else ""
    )
    overall = {"all": totals.get("all", {})}
    per_class = {k: v for k, v in totals.items() if k != "all"}
    other_totals = other[0].get("totals", {}) if other else None
    parts = [
        f"<h1>replay score report</h1><p>{facts}</p>{compare_note}",
        "<h2>Totals (weighted by scored agents)</h2>",
        _class_table(overall, other_totals),
        "<h2>Per class</h2>",
        _class_table(per_class, other_totals),
        "<h2>Plots</h2>",
        _plots(summary, table, other, (mine_name, other_name)),
        f"<h2>Worst {WORST} logs by minFDE</h2>",
        _worst(out_dir, table, other[1] if other else None),
        "<h2>Failed logs</h2>",
        _failed(summary),
        "<h2>Logs read from several files</h2>",
        _merged(summary),
    ]
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>replay score report</title><style>{_CSS}</style></head><body>"
        + "\n".join(parts)
        + "</body></html>\n"
    )


def write_report(out_dir: Path, compare: Path | None = None) -> Path:
    """Write ``out_dir/report.html``.

    Raises:
        ResultsError: missing inputs, or the file could not be written.
    """
    path = out_dir / "report.html"
    text = render_report(out_dir, compare)
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as err:
        raise ResultsError(f"Could not write {path}: {err}") from None
    return path
