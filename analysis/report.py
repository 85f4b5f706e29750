"""Markdown / HTML validation report (``ehsa validate``)."""
from __future__ import annotations

import base64
import datetime as _dt
import html
import math
from pathlib import Path

from .io import atomic_write_text


def _fmt(v):
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "n/a"
        return f"{v:.4g}"
    return str(v)


def _md_cell(v) -> str:
    """A value as one Markdown table cell: ``|`` escaped (a bare pipe splits the cell on GitHub and other GFM
    renderers, and the row's result column is lost) and line breaks folded."""
    return str(v).replace("|", "\\|").replace("\r", " ").replace("\n", " ")


def reason(check) -> str:
    """The reason line of a check: its note, or for a failing check without one, what missed which tolerance."""
    if check.note:
        return check.note
    if check.status == "fail":
        return f"model {_fmt(check.model)} {check.unit} against the thesis's {_fmt(check.thesis)}: outside {check.tolerance}"
    return ""


def rows(results):
    return [c for r in results for c in r.checks]


_RESULT_MD = {"pass": "pass", "fail": "**FAIL**", "contradiction": "*contradiction*"}
_RESULT_HTML = {"pass": "pass", "fail": "<span class='fail'>FAIL</span>",
                "contradiction": "<span class='contra'>contradiction</span>"}


def headline(checks, strict=False) -> str:
    """``"N of M consistent checks pass; K contradictions in the thesis"`` (M excludes the contradictions).

    With ``strict`` (``ehsa validate --strict``) and K > 0 the line adds that the contradictions count as
    failures (they set the exit code).
    """
    n_pass = sum(c.status == "pass" for c in checks)
    n_contra = sum(c.status == "contradiction" for c in checks)
    n_fail = sum(c.status == "fail" for c in checks)
    line = (f"{n_pass} of {n_pass + n_fail} consistent checks pass; {n_contra} "
            f"contradiction{'' if n_contra == 1 else 's'} in the thesis")
    if strict and n_contra:
        line += f" ({'it counts' if n_contra == 1 else 'they count'} as {'a failure' if n_contra == 1 else 'failures'}: --strict)"
    return line


def _contradictions_md(checks):
    found = [c for c in checks if c.contradiction is not None]
    if not found:
        return []
    md = ["## Contradictions in the thesis", "",
          "Published figures that no model can meet together; reported, not counted as model failures "
          "(`ehsa validate --strict` counts them).", "",
          "| test | this figure | where | contradicts | where | model |", "|---|---|---|---|---|---|"]
    for c in found:
        k = c.contradiction
        md.append("| " + " | ".join(_md_cell(x) for x in (f"`{c.id}`", k.figure, k.section, k.other_figure,
                                                             k.other_section, f"{_fmt(c.model)} {c.unit}")) + " |")
    return md + [""]


def write_validation_report(results, out: Path, meta: dict | None = None, strict=False):
    """Write ``out/report.md`` and ``out/report.html`` (figures embedded as PNG).

    Every table cell is escaped for Markdown, and every failing check has a reason line under its
    scenario (its note, or what missed which tolerance).  ``strict``: as in :func:`headline`.
    """
    out = Path(out)
    checks = rows(results)
    meta = meta or {}
    md = ["# ehsa validation report", "",
          f"Generated {_dt.datetime.now().isoformat(timespec='seconds')} by `ehsa validate`. "
          f"{headline(checks, strict)}.", "",
          "The reading of the thesis inputs, the tolerances and every calibrated parameter are in "
          "docs/validation.md and docs/parameters.md of the source repository (`ehsa params` prints the "
          "parameters here).", ""]
    for k, v in meta.items():
        md.append(f"- {k}: {v}")
    md += ["", "| test | description | thesis | model | unit | tolerance | result |",
           "|---|---|---|---|---|---|---|"]
    for c in checks:
        md.append("| " + " | ".join(_md_cell(x) for x in (f"`{c.id}`", c.description, _fmt(c.thesis), _fmt(c.model),
                                                             c.unit, c.tolerance, _RESULT_MD[c.status])) + " |")
    md.append("")
    md += _contradictions_md(checks)
    for r in results:
        md += [f"## {r.title}", "", f"Run time {r.seconds:.1f} s.", ""]
        for c in r.checks:
            if reason(c):
                md.append(f"- `{c.id}` ({c.status if c.status != 'fail' else 'FAIL'}): {reason(c)}")
        md.append("")
        for f in r.figures:
            md += [f"![{f}]({f})", ""]
    text = "\n".join(md)
    atomic_write_text(out / "report.md", text)
    # HTML with the PNGs inlined
    h = ["<!doctype html><html><head><meta charset='utf-8'><title>ehsa validation</title>",
         "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}"
         "td,th{border:1px solid #ccc;padding:3px 6px;font-size:13px}.fail{color:#b00;font-weight:bold}"
         ".contra{color:#a60;font-style:italic}</style>",
         "</head><body><h1>ehsa validation report</h1>",
         f"<p>{html.escape(headline(checks, strict))}.</p>",
         "<table><tr><th>test</th><th>description</th><th>thesis</th><th>model</th><th>unit</th><th>tolerance</th>"
         "<th>result</th></tr>"]
    for c in checks:
        res = _RESULT_HTML[c.status]
        h.append("<tr>" + "".join(f"<td>{html.escape(_fmt(x))}</td>" for x in
                                  (c.id, c.description, c.thesis, c.model, c.unit, c.tolerance)) + f"<td>{res}</td></tr>")
    h.append("</table>")
    found = [c for c in checks if c.contradiction is not None]
    if found:
        h.append("<h2>Contradictions in the thesis</h2><p>Published figures that no model can meet together; "
                 "reported, not counted as model failures (<code>--strict</code> counts them).</p>")
        h.append("<table><tr><th>test</th><th>this figure</th><th>where</th><th>contradicts</th><th>where</th>"
                 "<th>model</th></tr>")
        for c in found:
            k = c.contradiction
            h.append("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in
                                      (c.id, k.figure, k.section, k.other_figure, k.other_section,
                                       f"{_fmt(c.model)} {c.unit}")) + "</tr>")
        h.append("</table>")
    for r in results:
        h.append(f"<h2>{html.escape(r.title)}</h2><ul>")
        for c in r.checks:
            if reason(c):
                h.append(f"<li><code>{html.escape(c.id)}</code>{' (FAIL)' if c.status == 'fail' else ''}: "
                         f"{html.escape(reason(c))}</li>")
        h.append("</ul>")
        for f in r.figures:
            p = out / f
            if p.exists():
                b64 = base64.b64encode(p.read_bytes()).decode()
                h.append(f"<p><img style='max-width:100%' src='data:image/png;base64,{b64}'></p>")
    h.append("</body></html>")
    atomic_write_text(out / "report.html", "\n".join(h))
    return out / "report.md"
