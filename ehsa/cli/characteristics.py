"""``ehsa characteristics``: the valve-datasheet static characteristics of the jet-pipe stage."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from analysis.characteristics import RECEIVER_MODELS, characteristics
from analysis.io import atomic_savefig, atomic_write_text
from .common import add_condition_args, conditions_from, params_from


EXAMPLES = ['ehsa characteristics', 'ehsa characteristics --temperature -10 --json']   # shown by --help

ROWS = (  # key, label, scale, unit
    ("null_flow_lpm", "null flow per jet pipe", 1.0, "l/min"),
    ("null_flow_total_lpm", "null flow, both jet pipes", 1.0, "l/min"),
    ("blocked_load_pressure_pa", "blocked-load pressure at x_jp,max", 1e-6, "MPa"),
    ("blocked_load_fraction", "  as a fraction of p_s − p_r", 1.0, "-"),
    ("stall_force_n", "stall force at x_jp,max", 1.0, "N"),
    ("no_load_flow_lpm", "no-load flow at x_jp,max", 1.0, "l/min"),
    ("pressure_gain_pa_per_m", "pressure gain at null", 1e-9, "MPa/mm"),
    ("flow_gain_m3s_per_m", "flow gain at null", 6e4 * 1e-3, "l/min per mm"),
    ("flow_pressure_coefficient_m3s_per_pa", "flow–pressure coefficient at null", 6e4 * 1e6, "l/min per MPa"),
)


def add_parser(sub):
    p = sub.add_parser("characteristics", help="datasheet static characteristics (flows, blocked load, gains) "
                                               "for the momentum and the bridge receiver models")
    p.add_argument("--points", type=int, default=25, metavar="N", help="points of the flow–pressure curve (default 25)")
    add_condition_args(p)
    p.add_argument("--out", default="out/characteristics", metavar="DIR",
                   help="where flow_pressure.csv, flow_pressure.png and characteristics.json go")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    return p


def _csv(res) -> str:
    lines = ["receiver_model,p_load_pa,q_load_m3s,converged"]
    for rm in RECEIVER_MODELS:
        c = res[rm]["curve"]
        lines += [f"{rm},{p!r},{q!r},{int(ok)}" for p, q, ok in zip(c["p_load_pa"], c["q_load_m3s"], c["converged"])]
    return "\n".join(lines) + "\n"


def _plot(res, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for rm, style in zip(RECEIVER_MODELS, ("o-", "s--")):
        c = res[rm]["curve"]
        ax.plot([p / 1e6 for p in c["p_load_pa"]], [q * 6e4 for q in c["q_load_m3s"]], style, ms=3,
                label=f"{rm} (blocked {res[rm]['blocked_load_pressure_pa'] / 1e6:.2f} MPa)")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("load pressure P1 − P2 [MPa]")
    ax.set_ylabel("load flow, both jet pipes [l/min]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    atomic_savefig(fig, path)
    plt.close(fig)


def run(args) -> int:
    if not 3 <= args.points <= 1000:
        raise ValueError(f"points = {args.points} is outside the valid range 3..1000")
    cond = conditions_from(args)
    params = params_from(args)
    res = {rm: characteristics(cond, params, receiver_model=rm, n_points=args.points) for rm in RECEIVER_MODELS}
    out = {k: v for k, v in res["momentum"].items() if k != "curve"}     # the default model, top level
    out["conditions"] = {"fluid": cond.fluid, "temperature_c": args.temperature,
                         "supply_pressure_pa": cond.supply_pressure, "return_pressure_pa": cond.return_pressure}
    out["bridge"] = {k: v for k, v in res["bridge"].items() if k != "curve"}
    d = Path(args.out)
    atomic_write_text(d / "flow_pressure.csv", _csv(res))
    _plot(res, d / "flow_pressure.png", f"Flow–pressure at x_jp,max, {cond.fluid}, {args.temperature:g} °C, "
                                        f"Ps {cond.supply_pressure / 1e6:g} MPa")
    atomic_write_text(d / "characteristics.json", json.dumps({**out, "curves": {rm: res[rm]["curve"] for rm in res}},
                                                              indent=1) + "\n")
    out["files"] = [str(d / "flow_pressure.csv"), str(d / "flow_pressure.png"), str(d / "characteristics.json")]
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{'':<40}{'momentum':>14}{'bridge':>14}")
    for key, label, scale, unit in ROWS:
        print(f"{label:<40}{res['momentum'][key] * scale:>14.4g}{res['bridge'][key] * scale:>14.4g}  {unit}")
    print(f"wrote {', '.join(out['files'])}", file=sys.stderr)
    return 0
