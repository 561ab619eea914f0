"""report.html: one self-contained page per results folder, for people.

It holds the study (name, kind, description, verdict), what it found (meta.json's
summary), the key tables (per kind: the verification margins, the Monte Carlo
probabilities, the sweep's rows...; otherwise the head of summary.csv), every PNG and
the deployment GIF inlined as base64 ``data:`` URIs, and the provenance (versions, git
revision, times, execution) from meta.json. The CSS is inline; there is no script, no
font, no link to anything outside the file, so it opens from disk with no server and no
network.

The page reads top down: the verdict, then the kind's own sections (the design and its
margins, the probabilities, the findings...), then the figures, then the run's summary
and provenance. A kind may register a ``reporter(folder, study, meta) -> [(title,
html)]`` with its runner (:mod:`ccl_opt.study.registry`); without one the generic
sections (summary.csv head, every PNG, meta) are all there is. A Markdown file of the
folder (a study's ``findings.md``) is rendered to HTML by markdown-it-py (CommonMark
plus tables; raw HTML in the file is shown as text), its tables as HTML tables.
``ccl-opt report RESULT_DIR`` rebuilds the page of a finished folder; ``ccl-opt run``
writes it into the temporary folder after meta.json, before the atomic rename.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterable

import pandas as pd
from markdown_it import MarkdownIt

from ccl_opt.study import registry

REPORT_FILE = "report.html"
#: rows of a table shown before "... N more rows"
MAX_ROWS = 25
#: columns of a wide table shown (the rest are named)
MAX_COLS = 24
#: inline images larger than this are linked by name instead (bytes)
MAX_IMAGE_BYTES = 4_000_000

_CSS = """
body{font-family:-apple-system,'Segoe UI',Helvetica,Arial,sans-serif;margin:2em auto;max-width:1200px;
color:#222;line-height:1.45;padding:0 1em}
h1{font-size:1.6em;margin-bottom:.2em}h2{font-size:1.25em;border-bottom:1px solid #ccc;padding-bottom:.2em;
margin-top:1.8em}h3{font-size:1.05em}
table{border-collapse:collapse;margin:.6em 0;font-size:.85em}
th,td{border:1px solid #ccc;padding:.2em .5em;text-align:right;vertical-align:top}
th{background:#f2f2f2}td.t,th.t{text-align:left}
.pass{color:#176917;font-weight:bold}.fail{color:#a31515;font-weight:bold}
.note{color:#666;font-size:.85em}pre{background:#f7f7f7;padding:.6em;overflow-x:auto;font-size:.8em}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}figcaption{font-size:.85em;color:#555}
.scroll{overflow-x:auto}
table.md td,table.md th{text-align:left}code{background:#f2f2f2;padding:0 .2em;font-size:.9em}
"""


# -- small HTML helpers -----------------------------------------------------------------------
def esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def fmt(v: Any) -> str:
    """A cell: floats to 6 significant digits, NaN as blank."""
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return ""
        return f"{v:.6g}"
    return str(v)


def table(df: pd.DataFrame, max_rows: int = MAX_ROWS, max_cols: int = MAX_COLS, caption: str = "") -> str:
    """An HTML table of the first rows and columns of ``df``."""
    if df is None or df.empty:
        return "<p class='note'>(empty)</p>"
    cols = list(df.columns)
    shown = cols[:max_cols]
    out = ["<div class='scroll'><table>"]
    if caption:
        out.append(f"<caption class='note'>{esc(caption)}</caption>")
    out.append("<tr>" + "".join(f"<th>{esc(c)}</th>" for c in shown) + "</tr>")
    for _, r in df.head(max_rows).iterrows():
        cells = []
        for c in shown:
            v = r[c]
            cls = " class='t'" if isinstance(v, str) else ""
            cells.append(f"<td{cls}>{esc(fmt(v))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table></div>")
    notes = []
    if len(df) > max_rows:
        notes.append(f"first {max_rows} of {len(df)} rows")
    if len(cols) > max_cols:
        notes.append(f"{len(cols) - max_cols} more columns: " + ", ".join(cols[max_cols:]))
    if notes:
        out.append(f"<p class='note'>{esc('; '.join(notes))}</p>")
    return "".join(out)


def kv_table(d: dict, max_rows: int = 200) -> str:
    """A two-column table (name, value) of a flat dict."""
    if not d:
        return "<p class='note'>(none)</p>"
    rows = "".join(f"<tr><th class='t'>{esc(k)}</th><td class='t'>{esc(fmt(v))}</td></tr>"
                   for k, v in list(d.items())[:max_rows])
    return f"<table>{rows}</table>"


def csv_table(folder: Path, name: str, caption: str = "", **kw) -> str:
    """The table of a CSV in ``folder`` ('' when it does not exist)."""
    f = Path(folder) / name
    if not f.is_file():
        return ""
    try:
        df = pd.read_csv(f)
    except (OSError, ValueError, pd.errors.EmptyDataError):
        return f"<p class='note'>{esc(name)}: unreadable</p>"
    return f"<h3>{esc(name)}</h3>" + table(df, caption=caption, **kw)


def image(path: Path, caption: str = "") -> str:
    """An <img> with the file inlined as a data: URI."""
    path = Path(path)
    data = path.read_bytes()
    if len(data) > MAX_IMAGE_BYTES:
        return f"<p class='note'>{esc(path.name)}: {len(data) / 1e6:.1f} MB, not inlined (see the file)</p>"
    mime = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
            ".svg": "image/svg+xml"}.get(path.suffix.lower(), "application/octet-stream")
    b64 = base64.b64encode(data).decode("ascii")
    return (f"<figure><img alt='{esc(path.name)}' src='data:{mime};base64,{b64}'>"
            f"<figcaption>{esc(caption or path.name)}</figcaption></figure>")


def markdown_html(text: str, shift: int = 1) -> str:
    """Markdown (CommonMark and pipe tables) as HTML; raw HTML in ``text`` is escaped.
    Headings move down ``shift`` levels (the page's own h1/h2 stay above them); wide
    tables scroll inside the page."""
    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    tokens = md.parse(text)
    for t in tokens:
        if t.type in ("heading_open", "heading_close"):
            t.tag = f"h{min(6, int(t.tag[1]) + shift)}"
    out = md.renderer.render(tokens, md.options, {})
    return out.replace("<table>", "<div class='scroll'><table class='md'>").replace("</table>", "</table></div>")


def _section(title: str, body: str) -> str:
    return f"<h2>{esc(title)}</h2>{body}" if body else ""


# -- generic sections ------------------------------------------------------------------------
def _flat(d: Any, prefix: str = "") -> dict:
    out: dict = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
    elif isinstance(d, list) and d and all(not isinstance(x, (dict, list)) for x in d):
        out[prefix.rstrip(".")] = ", ".join(map(str, d))
    elif isinstance(d, list):
        out[prefix.rstrip(".")] = json.dumps(d, default=str)[:300]
    else:
        out[prefix.rstrip(".")] = d
    return out


def _verdict(meta: dict) -> str:
    crit = meta.get("criteria") or {}
    if not crit:
        return "<p class='note'>No criteria recorded.</p>"
    if crit.get("passed"):
        return "<p class='pass'>PASSED: the study met every criterion.</p>"
    items = "".join(f"<li>{esc(f)}</li>" for f in crit.get("failures", []))
    return f"<p class='fail'>FAILED: {len(crit.get('failures', []))} criterion/criteria not met.</p><ul>{items}</ul>"


def _summary_head(folder: Path) -> str:
    f = folder / "summary.csv"
    if not f.is_file():
        return ""
    try:
        df = pd.read_csv(f)
    except (OSError, ValueError, pd.errors.EmptyDataError):
        return ""
    if len(df) == 1:  # one case: a name/value list reads better than one very wide row
        return "<h3>summary.csv</h3>" + kv_table(df.iloc[0].to_dict())
    return "<h3>summary.csv</h3>" + table(df)


def _figures(folder: Path) -> str:
    pics = sorted(folder.glob("*.png")) + sorted(folder.glob("*.gif"))
    return "".join(image(p) for p in pics)


def _provenance(meta: dict) -> str:
    keep = {k: meta.get(k) for k in ("git_revision", "git_dirty", "started_utc", "finished_utc", "wall_time_s",
                                     "cpu_time_s", "cpu_count", "platform") if k in meta}
    cmd = meta.get("command")
    if cmd:
        keep["command"] = " ".join(map(str, cmd))
    body = "<h3>Run</h3>" + kv_table(keep)
    body += "<h3>Versions</h3>" + kv_table(_flat(meta.get("versions") or {}))
    ex = meta.get("execution")
    if isinstance(ex, dict):
        ex = {k: v for k, v in ex.items() if k != "processes"}
        body += "<h3>Execution</h3>" + kv_table(_flat(ex))
    if meta.get("resumed"):
        body += "<h3>Resumed</h3>" + kv_table(_flat(meta["resumed"]))
    if meta.get("timing"):
        body += "<h3>Timing</h3>" + kv_table(_flat(meta["timing"]))
    return body


def build_report(folder: Path, study, meta: dict) -> str:
    """The HTML text of report.html for a results folder."""
    folder = Path(folder)
    st = meta.get("study") or {}
    name, kind = st.get("name", getattr(study, "name", "?")), st.get("kind", getattr(study, "kind", "?"))
    desc = getattr(study, "description", None) or ""
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{esc(name)}: ccl_opt report</title>"
             f"<style>{_CSS}</style></head><body>",
             f"<h1>{esc(name)}</h1><p>Study kind <b>{esc(kind)}</b>, run {esc(meta.get('finished_utc', ''))}, "
             f"ccl_opt {esc((meta.get('versions') or {}).get('ccl_opt', '?'))}, revision "
             f"{esc(meta.get('git_revision') or 'unknown')}{' (dirty)' if meta.get('git_dirty') else ''}.</p>"]
    if desc:
        parts.append(f"<p>{esc(desc)}</p>")
    parts.append(_section("Verdict", _verdict(meta)))
    k = registry.lookup(kind)
    custom = k.reporter(folder, study, meta) if k is not None and k.reporter is not None else []
    for title, body in custom:
        parts.append(_section(title, body))
    if not custom:
        parts.append(_section("Key tables", _summary_head(folder)))
    parts.append(_section("Figures", _figures(folder)))
    parts.append(_section("What it found", kv_table(_flat(meta.get("summary") or {}))))
    parts.append(_section("Provenance", _provenance(meta)))
    files = meta.get("files") or sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())
    resolved = (folder / "study.resolved.yaml")
    parts.append(_section("Files", "<p class='note'>" + esc(", ".join(files)) + "</p>"
                          + (f"<details><summary>study.resolved.yaml</summary><pre>{esc(resolved.read_text(encoding='utf-8'))}"
                             "</pre></details>" if resolved.is_file() else "")))
    parts.append("<p class='note'>Written by ccl_opt (ccl-opt report rebuilds this page). Self-contained: "
                 "no external resources.</p></body></html>\n")
    return "".join(parts)


def write_report(folder: Path, study, meta: dict | None = None) -> Path:
    """Write ``folder/report.html`` atomically; returns its path."""
    folder = Path(folder)
    if meta is None:
        meta = json.loads((folder / "meta.json").read_text(encoding="utf-8"))
    text = build_report(folder, study, meta)
    path = folder / REPORT_FILE
    fd, tmp = tempfile.mkstemp(prefix=f".{REPORT_FILE}.", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


# -- per-kind reporters (registered with the kinds' runners) ----------------------------------
def _tables(folder: Path, names: Iterable[tuple[str, str]]) -> str:
    return "".join(csv_table(folder, n, cap) for n, cap in names)


def report_simulate(folder: Path, study, meta: dict) -> list[tuple[str, str]]:
    return [("Key tables", _summary_head(folder)),
            ("Slack intervals", csv_table(folder, "slack_intervals.csv", "intervals where a strand is slack"))]


def report_ideal(folder: Path, study, meta: dict) -> list[tuple[str, str]]:
    return [("Key tables", _tables(folder, [("maxima.csv", "per CCL: exact (Eq. 45) and cubic (Eqs. 46-49) maxima")])
             + _summary_head(folder))]


def report_size(folder: Path, study, meta: dict) -> list[tuple[str, str]]:
    return [("Design", csv_table(folder, "design.csv", "the NLP's design per CCL")),
            ("Verification and margins", csv_table(folder, "verification.csv", "re-simulation of the design: margin = "
                                                   "limit - value; ok when >= 0")),
            ("Active constraints", csv_table(folder, "active.csv", "binding constraints with their multipliers")),
            *([("Which tolerance to tighten",
                csv_table(folder, "attribution_items.csv", "per tolerance item: lift of the 1 % of verification samples "
                          "nearest a limit when its worst factor is in that factor's worst decile (1: does not matter, "
                          "10: decides alone); per factor in attribution.csv")
                + csv_table(folder, "tolerance_prices.csv", "re-sized with one tolerance halved, or the pulley-scale "
                            "bound 25 % larger: sum T0 saved"))]
              if (Path(folder) / "attribution_items.csv").is_file() else []),
            *([("Worst case", csv_table(folder, "worst_case_history.csv", "per round: the adversarial search's "
                                        "largest constraint ratio over the tolerance box at the round's design (<= 1: "
                                        "holds); the independent check is in summary.csv (worst_case_check_*)")
               + csv_table(folder, "worst_case_box.csv", "the tolerance box: every factor's range"))]
              if (Path(folder) / "worst_case_history.csv").is_file() else []),
            ("Key tables", _summary_head(folder))]


def report_montecarlo(folder: Path, study, meta: dict) -> list[tuple[str, str]]:
    return [("Probabilities", csv_table(folder, "probabilities.csv", "events with exact (Clopper-Pearson) intervals")),
            ("Statistics", csv_table(folder, "statistics.csv", "per metric over the samples that ran")),
            ("Nominal and worst samples", _tables(folder, [("nominal.csv", "the nominal design"),
                                                            ("worst.csv", "the sample nearest a limit")])),
            ("Samples", csv_table(folder, "summary.csv", "one row per sample"))]


def report_sweep(folder: Path, study, meta: dict) -> list[tuple[str, str]]:
    return [("Sweep", csv_table(folder, "summary.csv", "one row per point", max_rows=100))]


def report_markdown(name: str, title: str = "Findings"):
    """A reporter showing a Markdown file of the folder rendered (:func:`markdown_html`),
    then the head of summary.csv (used by the paper's kinds). A level-1 heading that
    opens the file becomes the section's title."""

    def rep(folder: Path, study, meta: dict) -> list[tuple[str, str]]:
        f = Path(folder) / name
        if not f.is_file():
            return [(title, ""), ("Key tables", _summary_head(Path(folder)))]
        text = f.read_text(encoding="utf-8")
        head, sep, rest = text.lstrip().partition("\n")
        if head.startswith("# "):
            return [(head[2:].strip(), markdown_html(rest)), ("Key tables", _summary_head(Path(folder)))]
        return [(title, markdown_html(text)), ("Key tables", _summary_head(Path(folder)))]

    return rep
