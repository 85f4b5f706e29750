"""``ehsa montecarlo``: tolerance analysis -- the yield of built units against the requirements.

Samples N units from a tolerance file (default: the thesis design's, ``analysis/data/tolerances_default.toml``)
by scrambled Sobol points or a Latin hypercube from ``--seed``, evaluates each unit's bandwidth, phase and
gain margins (in the small-signal regimes of ``--regimes``: at rest and sliding by default, the requirement
checked at the worst), inlet flow, null bias and stall force (``--nonlinear``: also the
step / trapezoid / sine figures), and reports the yield with a 95 % interval, the pass fraction of each
requirement, percentiles, histograms and which tolerances drive the failures (sample ranking and exact
first-order propagation side by side).

Runs in this process by default; ``--workers K`` starts a local Dask cluster of K processes (0: one per
core), ``--scheduler tcp://HOST:PORT`` uses an existing Dask cluster.  The same seed gives the same numbers
on any of them.  Chunks of results are written to ``--out`` as they arrive; ``--resume`` continues an
interrupted campaign.  Exit 0 when the campaign ran (whatever the yield), 2 on bad input.
"""
from __future__ import annotations

import json
import sys

from .sweep import float_list
from .common import int_range

EXAMPLES = ["ehsa montecarlo --samples 64 --seed 1",
            "ehsa montecarlo --samples 1024 --workers 0 --out out/mc --json > mc.json",
            "ehsa montecarlo --samples 4096 --scheduler tcp://10.0.0.5:8786 --out out/mc --resume"]


def add_parser(sub):
    p = sub.add_parser("montecarlo", help="Monte Carlo tolerance analysis: yield against the requirements")
    p.add_argument("--samples", type=int_range(1, 10_000_000), required=True, metavar="N", help="number of units")
    p.add_argument("--tolerances", default=None, metavar="FILE",
                   help="tolerance TOML (default: the thesis design's, analysis/data/tolerances_default.toml)")
    p.add_argument("--requirements", default=None, metavar="FILE",
                   help="sizing requirements TOML (default: design/requirements_default.toml)")
    p.add_argument("--seed", type=int_range(0, 2**32 - 1), default=0, metavar="S", help="sampling seed (default 0)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int_range(0, 1024), default=None, metavar="K",
                   help="local Dask cluster of K worker processes (0: one per core; needs the 'cluster' extra)")
    g.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help="an existing Dask scheduler")
    p.add_argument("--chunk-size", type=int_range(1, 10_000), default=4, metavar="M",
                   help="units per task (default 4; the numbers do not depend on it, --resume needs the same)")
    p.add_argument("--regimes", default="rest,sliding", metavar="LIST",
                   help="small-signal regimes of the margins and bandwidth, comma-separated (rest, sliding; default "
                        "both); the requirement is checked at the worst regime")
    p.add_argument("--describing", type=float_list("V"), default=[], metavar="V,V,…",
                   help="also the describing-function regime at these set amplitudes [V] (≈ 2 s per unit and "
                        "amplitude); included in the worst regime")
    p.add_argument("--nonlinear", action="store_true", help="also the step / trapezoid / sine figures (IDAS, slow)")
    p.add_argument("--out", default="out/montecarlo", metavar="DIR", help="output directory (default out/montecarlo)")
    p.add_argument("--resume", action="store_true", help="keep the chunks already in --out (same campaign)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def run(args) -> int:
    from analysis.executor import make_executor
    from analysis.tolerances import load_tolerances
    from design.montecarlo import json_summary, run_montecarlo, write_outputs

    from analysis.montecarlo import check_regimes
    for a in args.describing:
        if not 0 < a <= 10:
            raise ValueError(f"describing amplitude {a:g} V is outside the valid range (0, 10] V")
    regimes = check_regimes([r.strip() for r in args.regimes.split(",") if r.strip()])   # ValueError → exit 2
    tol = load_tolerances(args.tolerances)               # bad file: ValueError → one line, exit 2
    units, _, _ = tol.sample(args.samples, args.seed)      # every unit valid before any work starts
    del units
    if args.requirements is not None:
        from design.requirements import load_requirements
        load_requirements(args.requirements)
    with make_executor(workers=args.workers, scheduler=args.scheduler) as ex:
        stream = None if args.quiet else sys.stderr      # the bar goes to stderr (stdout stays the JSON)
        rep = run_montecarlo(args.samples, tol, seed=args.seed, executor=ex, nonlinear=args.nonlinear, out=args.out,
                             resume=args.resume, chunk_size=args.chunk_size, progress=stream,
                             requirements_file=args.requirements, regimes=regimes,
                             describing_amplitudes=args.describing)
    files = write_outputs(rep, args.out)
    if args.json:
        print(json.dumps(json_summary(rep)))
    else:
        lo, hi = rep["yield_ci"]
        print(f"yield {rep['yield'] * 100:.1f} % ({rep['passed']}/{rep['samples']} units; 95 % interval "
              f"{lo * 100:.1f}–{hi * 100:.1f} %)")
        for k, v in rep["pass_fraction"].items():
            print(f"  {k:<22} limit {rep['limits'][k]:<8g} pass {v * 100:5.1f} %")
        worst = rep["drivers"].get("all") or []
        if worst:
            print("drivers of failing: " + ", ".join(f"{a} ({b:+.2f})" for a, b in worst[:3]))
        ex = rep["executor"]
        n_w = ex["workers"]
        print(f"{ex['executor']} ({n_w} worker{'' if n_w == 1 else 's'}): {rep['wall_s']:.1f} s")
    print(f"wrote {files[0]}, {files[1]} and {len(files) - 2} histograms", file=sys.stderr)
    return 0
