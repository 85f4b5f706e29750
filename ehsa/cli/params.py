"""``ehsa params``: the parameter set with units, sources and bounds."""
from __future__ import annotations

from ehsa_sym.parameters import parameter_table


EXAMPLES = ['ehsa params', 'ehsa params --format markdown > docs/parameters.md']   # shown by --help


def add_parser(sub):
    p = sub.add_parser("params", help="print the parameter set with units and sources")
    p.add_argument("--format", choices=["table", "json", "markdown"], default="table",
                   help="markdown regenerates docs/parameters.md")
    return p


def format_table(rows) -> str:
    lines = [f"{'name':<14} {'value':>12} {'unit':<15} {'bounds':<22} {'source'}"]
    for r in rows:
        mark = " *" if r["printed"] is not None else ""
        bounds = f"[{r['bounds'][0]:g}, {r['bounds'][1]:g}]"
        lines.append(f"{r['name']:<14} {r['value']:>12.6g} {r['unit']:<15} {bounds:<22} {r['source']}{mark}")
    lines.append("* differs from the printed thesis value: `ehsa params --format markdown` gives the printed value "
                 "and the reason (docs/parameters.md in the source repository)")
    return "\n".join(lines)


def format_markdown(rows) -> str:
    lines = ["# Parameter set", "",
             "Generated from `ehsa_sym/parameters.py` by `ehsa params --format markdown`; do not edit by hand.",
             "All values SI. Bounds are the physical ranges used for input validation and as design bounds.",
             "Rows marked **changed** differ from the printed thesis (an OCR copy of the data file of §4.2).", ""]
    group = None
    for r in rows:
        if r["group"] != group:
            group = r["group"]
            lines += ["", f"## {group}", "", "| name | thesis | value | unit | bounds | description | source |",
                      "|---|---|---|---|---|---|---|"]
        lines.append(f"| `{r['name']}` | {r['symbol'] or ''} | {r['value']:.6g} | {r['unit']} | "
                     f"[{r['bounds'][0]:g}, {r['bounds'][1]:g}] | {r['description']} | {r['source']} |")
    changed = [r for r in rows if r["printed"] is not None]
    lines += ["", "## Where we differ from the printed thesis", "", "| name | printed | ours | reason |", "|---|---|---|---|"]
    for r in changed:
        lines.append(f"| `{r['name']}` | {r['printed']:g} | {r['value']:.6g} | {r['reason']} |")
    return "\n".join(lines) + "\n"


def run(args) -> int:
    rows = parameter_table()
    if args.format == "markdown":
        print(format_markdown(rows), end="")
    elif args.format == "json":
        from .jsonout import dumps
        print(dumps(rows, indent=1))
    else:
        print(format_table(rows))
    return 0
