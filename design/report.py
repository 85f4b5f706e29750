"""Design report: thesis design and optimum side by side, at every envelope corner (Markdown + PNG)."""
from __future__ import annotations

from pathlib import Path

from analysis.io import atomic_savefig, atomic_write_text


def _fmt(v, unit=""):
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}{(' ' + unit) if unit else ''}"
    return str(v)


def step_overlay(params_a, params_b, path, labels=("thesis", "optimum"), model_options=None, conditions=None):
    from analysis import Step, simulate
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4))
    for ps, lab in zip((params_a, params_b), labels):
        r = simulate(Step(1.5e-3), t_end=0.06, params=ps, dt_out=2e-5, model_options=model_options,
                     conditions=conditions)
        ax.plot(r.t * 1e3, r["x"] * 1e3, label=lab)
    ax.axhline(1.5, color="k", ls="--", lw=0.8)
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("rod position [mm]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("1.5 mm step: thesis design vs optimum" + ("" if conditions is None else
                                                             f" ({conditions.temperature - 273.15:+.0f} °C)"))
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=90)
    plt.close(fig)


def _nl(corner, cid):
    for c in corner.get("nonlinear", []):
        if c["id"] == cid:
            return c
    return {}


def corner_row(ver_corner, regime_bw, regime_m):
    """The per-corner figures of one verification record (worst over the regimes for the margins)."""
    rg = ver_corner["regimes"]
    # with the sliding margins checked, the moving-point sliding rows (design.verify) count among them
    regs = list(regime_m) + (["sliding_moving"] if "sliding" in regime_m else [])
    pm = [rg[r]["phase_margin_deg"] for r in regs if r in rg and rg[r]["phase_margin_deg"] is not None]
    gm = [rg[r]["gain_margin_db"] for r in regs if r in rg and rg[r]["gain_margin_db"] is not None]
    bw = [rg[r]["bandwidth_hz"] for r in regime_bw if r in rg]
    bw = None if not bw or any(b is None for b in bw) else min(bw)
    big = _nl(ver_corner, "large_step_overshoot").get("value")
    ts = _nl(ver_corner, "large_step_settling").get("value")
    return {"bandwidth_hz": bw, "phase_margin_deg": min(pm) if pm else None, "gain_margin_db": min(gm) if gm else None,
            "inlet_flow_lpm": ver_corner["inlet_flow_lpm"], "stall_force_n": ver_corner["stall_force_n"],
            "overshoot_pct": big, "settling_ms": None if ts is None else ts * 1e3,
            "limit_cycle": ver_corner.get("limit_cycle"), "verified": ver_corner.get("verified"),
            "sliding_point": rg.get("sliding_moving", {}).get("point")}


CORNER_COLS = (("bandwidth_hz", "BW Hz"), ("phase_margin_deg", "PM °"), ("gain_margin_db", "GM dB"),
               ("inlet_flow_lpm", "Q l/min"), ("stall_force_n", "F_stall N"), ("overshoot_pct", "OS %"),
               ("settling_ms", "t_s ms"), ("limit_cycle", "LC"), ("sliding_point", "sliding pt"))


def corner_table_lines(summary, thesis_summary):
    """Markdown rows: for each corner the thesis design's and the optimum's figures (thesis / optimum)."""
    head = "| corner | " + " | ".join(h for _, h in CORNER_COLS) + " | verified |"
    lines = [head, "|" + "---|" * (len(CORNER_COLS) + 2)]
    for k, row in enumerate(summary["corner_table"]):
        th = thesis_summary["corner_table"][k] if thesis_summary and thesis_summary.get("corner_table") else {}
        cells = [f"{_fmt(th.get(key))} / {_fmt(row.get(key))}" for key, _ in CORNER_COLS]
        lines.append(f"| {k + 1}: {row['label']} | " + " | ".join(cells) + f" | {_fmt(row.get('verified'))} |")
    return lines


def write_design_report(out, summary: dict, thesis_summary: dict, figures=()):
    out = Path(out)
    lines = ["# ehsa sizing report", "",
             f"Objective: **{summary['objective']}**, over {summary['n_corners']} envelope corner(s), regimes: "
             f"bandwidth {', '.join(summary['regimes_bandwidth'])}, margins {', '.join(summary['regimes_margins'])}. "
             f"Ipopt status: **{summary['status']}** after {summary['iterations']} iterations. Verified by the "
             f"analysis code and the nonlinear model at every corner: **{'yes' if summary['verified'] else 'NO'}**.", "",
             "| quantity | thesis design | optimum |", "|---|---|---|"]
    for k in summary["design"]:
        lines.append(f"| `{k}` | {_fmt(thesis_summary['design'].get(k))} | {_fmt(summary['design'][k])} |")
    for k, unit in (("bandwidth_hz", "Hz"), ("phase_margin_deg", "°"), ("gain_margin_db", "dB"),
                    ("inlet_flow_lpm", "l/min"), ("stall_force_n", "N"), ("moving_mass_kg", "kg"),
                    ("envelope_volume_cm3", "cm³")):
        lines.append(f"| {k} (worst corner) | {_fmt(thesis_summary.get(k), unit)} | {_fmt(summary.get(k), unit)} |")
    lines += ["", "## Per corner (thesis design / optimum)", "",
              "BW: first −3 dB crossing in the bandwidth regime(s); PM, GM: worst over the margin regimes (the sliding "
              "regime at the centred point, as in the NLP, and at the moving point of the margin report; sliding pt: "
              "the point of those rows, centred where the rod cannot follow the 50 mm/s ramp); Q: inlet "
              "flow per jet pipe at the null; OS, t_s: 1.5 mm step (2 % band); LC: sustained oscillation after a "
              "small or large step.", ""]
    lines += corner_table_lines(summary, thesis_summary)
    lines += ["", "## Worst corner of each requirement (optimum)", "", "| requirement | worst value | corner | passed |",
              "|---|---|---|---|"]
    for name, w in summary["verification"]["worst"].items():
        lines.append(f"| {name} | {_fmt(w['value'])} | {w['corner'] + 1}: {w['label']} | {_fmt(w['passed'])} |")
    lines += ["", "## Active constraints (multipliers)", "", "| constraint | corner | value | multiplier |", "|---|---|---|---|"]
    for c in summary["active_constraints"]:
        lines.append(f"| {c['name']} | {c.get('corner_label') or '—'} | {_fmt(c['value'])} | {_fmt(c['multiplier'])} |")
    lines += ["", "## Verification: failed checks", ""]
    fails = summary["verification"]["failing"]
    lines += [f"- {f['name']}" for f in fails] if fails else ["none"]
    if summary.get("infeasible"):
        lines += ["", "## Infeasible requirement", "", summary["infeasible"]]
    if summary.get("refine"):
        lines += ["", "## Refinement rounds", ""]
        lines += [f"- round {r['round']}: {r['action']}" for r in summary["refine"]]
    for f in figures:
        lines += ["", f"![{f}]({f})"]
    atomic_write_text(out / "design_report.md", "\n".join(lines) + "\n")
    return out / "design_report.md"
