"""``ehsa envelope``: the operating-envelope sweep (every fluid × temperature × Ps × Pr × input).

Writes ``envelope.md`` and ``envelope.json`` into ``--out``; ``--json`` prints
the JSON report on stdout.  Progress goes to stderr, one line per case, on a terminal only
(not when piped, nor with ``--json`` or ``--quiet``).
Exit 0 only when every case passed, 1 otherwise.
"""
from __future__ import annotations

import json
import sys


from .common import int_range  # noqa: E402
from .progress import show_progress

_positive_int = int_range(1, 64)


EXAMPLES = ['ehsa envelope --quick', 'ehsa envelope --processes 2 --json > envelope.json']   # shown by --help


def add_parser(sub):
    p = sub.add_parser("envelope", help="sweep the operating envelope and check physical invariants per case")
    p.add_argument("--out", default="out/envelope", metavar="DIR", help="output directory (default out/envelope)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object on stdout")
    p.add_argument("--quick", action="store_true", help="a representative subset of 8 cases instead of the full grid")
    p.add_argument("--processes", type=_positive_int, default=2, metavar="N", help="worker processes (default 2)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr (they show only on a terminal anyway)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the cases on an existing Dask cluster (needs the 'cluster' extra) instead of --processes")
    return p


def run(args) -> int:
    from analysis.envelope import _json_safe, envelope_cases, quick_cases, run_envelope, write_report
    cases = quick_cases() if args.quick else envelope_cases()
    from analysis.executor import make_executor
    ex = make_executor(scheduler=args.scheduler) if args.scheduler else None      # unreachable: ValueError, exit 2
    try:
        report = run_envelope(cases, processes=args.processes, progress=sys.stderr if show_progress(args) else False,
                              executor=ex)
    finally:
        if ex is not None:
            ex.close()
    files = write_report(report, args.out)
    s = report["summary"]
    if args.json:
        print(json.dumps(_json_safe(report)))
    else:
        print(f"{s['passed']}/{s['n_cases']} cases passed in {s['runtime_s']:.1f} s")
        for key, w in s["worst"].items():
            print(f"worst {key:<22}{w['value']:.4g}  ({w['case']})")
    print(f"wrote {', '.join(str(f) for f in files)}", file=sys.stderr)
    return 0 if s["all_passed"] else 1
