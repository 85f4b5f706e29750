"""``ehsa validate``: every published test of the thesis, a report and a pass/fail exit code.

Exit 0 when every consistent check passes, 1 when any fails; a check whose thesis figure contradicts
another published figure has status ``contradiction`` and counts only with ``--strict``.
"""
from __future__ import annotations

import sys
from pathlib import Path

from analysis.report import headline, reason, rows, write_validation_report
from analysis.validation import SCENARIOS, run_all
from .common import params_from
from .progress import Progress


EXAMPLES = ['ehsa validate --out out/validation', 'ehsa validate --only step,sine --json']   # shown by --help


def add_parser(sub):
    p = sub.add_parser("validate", help="reproduce the thesis's tests; write DIR/report.md and report.html")
    p.add_argument("--out", default="out/validation", metavar="DIR")
    p.add_argument("--json", action="store_true", help="print the checks as a JSON list")
    p.add_argument("--only", default=None, metavar="NAMES",
                   help=f"comma-separated subset of: {', '.join(SCENARIOS)}")
    p.add_argument("--params", default=None, metavar="FILE", help="JSON parameter overrides (SI)")
    p.add_argument("--torque-law", choices=["simplified", "full"], default="simplified",
                   help="torque-motor law of §2.1 (default simplified, as the thesis)")
    p.add_argument("--receiver-model", choices=["momentum", "bridge"], default="momentum",
                   help="jet-pipe receivers: momentum recovery (default) or the thesis's orifice bridge of §2.3")
    p.add_argument("--friction-law", choices=["lugre", "tanh"], default="lugre",
                   help="seal friction: LuGre with pre-sliding (default) or the static tanh law")
    p.add_argument("--springs", choices=["caged", "opposed"], default="caged", help="centring springs (default caged)")
    p.add_argument("--strict", action="store_true",
                   help="count the thesis's contradictions (status 'contradiction') as failures in the exit code")
    return p


def _model_text(c) -> str:
    """The model's figure and unit for the console table; ``—`` for a figure that is not defined (not settled)."""
    if c.model is None:
        return "—"
    return f"{c.model if not isinstance(c.model, float) else f'{c.model:.4g}'} {c.unit}"


def run(args) -> int:
    only = None
    if args.only:
        only = [s.strip() for s in args.only.split(",") if s.strip()]
        bad = [s for s in only if s not in SCENARIOS]
        if bad:
            raise ValueError(f"--only: unknown scenario(s) {', '.join(bad)}; valid: {', '.join(SCENARIOS)}")
    params = params_from(args)
    out = Path(args.out)
    bar = Progress(len(only or SCENARIOS), args)

    def progress(k, n, name, result):
        if result is None:
            bar.step(name, k)
        else:
            t = {s: sum(c.status == s for c in result.checks) for s in ("pass", "fail")}
            bar.note(f"[{k}/{n}] {name}: {t['pass']}/{t['pass'] + t['fail']} pass ({result.seconds:.1f} s)")

    opts = {"torque_law": args.torque_law, "receiver_model": args.receiver_model,
            "friction_law": args.friction_law, "springs": args.springs}
    results = run_all(out=out, params=params, only=only, model_options=opts, progress=progress)
    bar.done()
    report = write_validation_report(results, out, {"torque law": args.torque_law, "receivers": args.receiver_model,
                                                     "friction": args.friction_law, "springs": args.springs,
                                                     "parameter overrides": args.params or "none"},
                                     strict=args.strict)
    checks = rows(results)
    if args.json:
        keys = ("id", "description", "thesis", "model", "unit", "tolerance", "status", "passed", "contradiction")
        from .jsonout import dumps
        print(dumps([{k: c.to_dict()[k] for k in keys} for c in checks], indent=1))
    else:
        for c in checks:
            print(f"{c.status.upper() if c.status != 'contradiction' else 'CONTRA':<7}{c.id:<22} thesis "
                  f"{'—' if c.thesis is None else str(c.thesis):<16} model {_model_text(c)}"
                  + (f"  [{c.contradiction}]" if c.contradiction is not None else ""))
            if c.status == "fail":
                print(f"{'':<7}reason: {reason(c)}")
    n_fail = sum(c.status == "fail" for c in checks)
    if args.strict:
        n_fail += sum(c.status == "contradiction" for c in checks)
    print(f"{headline(checks, args.strict)}; report: {report}", file=sys.stderr)
    return 1 if n_fail else 0
