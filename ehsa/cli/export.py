"""``ehsa export``: the closed-loop model for other tools -- an FMI 2.0 FMU, or plain C (issue 13)."""
from __future__ import annotations

from .common import finite, fluid_name

EXAMPLES = ["ehsa export fmu --out out/ehsa.fmu",
            "ehsa export fmu --kind cs --supply-pressure 14 --outputs x,p1,p2,q_supply --out out/ehsa_cs.fmu",
            "ehsa export c --out out/ehsa_c"]


def add_parser(sub):
    p = sub.add_parser("export", help="export the model as an FMI 2.0 FMU or as plain C (CasADi code generation)")
    what = p.add_subparsers(dest="what", metavar="{fmu,c}")
    for name, helptext in (("fmu", "an FMI 2.0 FMU (Model Exchange and/or Co-Simulation)"),
                           ("c", "C sources, header and a main.c of a fixed-step implicit loop")):
        q = what.add_parser(name, help=helptext)
        q.add_argument("--params", default=None, metavar="FILE",
                       help="JSON file of parameter overrides {name: value} (SI): the exported start values")
        q.add_argument("--fluid", type=fluid_name, default=None, metavar="NAME",
                       help="hydraulic fluid, fixed at export (default MIL-PRF-83282)")
        q.add_argument("--temperature", type=finite, default=None, metavar="C",
                       help="fluid temperature [°C] (default: the registry's 20 °C)")
        from .common import quantity
        q.add_argument("--supply-pressure", type=quantity("pressure"), default=None, metavar="P",
                       help="supply pressure, absolute; bare number in MPa (default: the registry's 17)")
        q.add_argument("--return-pressure", type=quantity("pressure"), default=None, metavar="P",
                       help="return pressure, absolute; bare number in MPa (default: the registry's 0.3)")
        q.add_argument("--outputs", default=None, metavar="LIST",
                       help="comma-separated model signals to export as outputs (default: "
                            "x,v,i_sv,x_jp,p1,p2,q_supply,p_n,v_fb,v_com)")
        if name == "fmu":
            q.add_argument("--kind", choices=["me", "cs", "both"], default="both",
                           help="Model Exchange, Co-Simulation (embedded Radau IIA integrator) or both (default)")
            q.add_argument("--out", default="out/ehsa.fmu", metavar="FILE.fmu")
            q.set_defaults(_out_kind="file")
        else:
            q.add_argument("--out", default="out/ehsa_c", metavar="DIR")
    return p


def _params(args):
    from ehsa_sym.parameters import ParameterSet
    params = ParameterSet.from_file(args.params) if args.params else ParameterSet()
    over = {}
    if args.temperature is not None:
        from ehsa_sym import fluid as fluid_mod
        # the fluid's range in °C, as `simulate` says it (before the registry's bounds of T in kelvin)
        fluid_mod.check_temperature(fluid_mod.get_fluid(args.fluid or fluid_mod.DEFAULT_FLUID),
                                    args.temperature + 273.15)
        over["T"] = args.temperature + 273.15
    if args.supply_pressure is not None:
        over["p_s"] = args.supply_pressure
    if args.return_pressure is not None:
        over["p_r"] = args.return_pressure
    return params.with_values(**over) if over else params


def run(args) -> int:
    from . import CLIError
    if args.what is None:
        raise CLIError("export: say what to export: `ehsa export fmu` or `ehsa export c`")
    from analysis.export import export_c, export_fmu, find_compiler
    find_compiler()                       # fail fast, before the model is built
    params = _params(args)
    if args.fluid is not None or args.temperature is not None:
        from ehsa_sym import fluid as fluid_mod
        fl = fluid_mod.get_fluid(args.fluid or fluid_mod.DEFAULT_FLUID)
        fluid_mod.check_temperature(fl, params["T"])
    outputs = None
    if args.outputs is not None:
        outputs = [o.strip() for o in args.outputs.split(",") if o.strip()]
    if args.what == "fmu":
        path = export_fmu(args.out, params=params, fluid=args.fluid, kind=args.kind, outputs=outputs)
        print(f"wrote {_shown(path, args.out)} "
              f"(FMI 2.0, {'Model Exchange + Co-Simulation' if args.kind == 'both' else args.kind.upper()})")
    else:
        path = export_c(args.out, params=params, fluid=args.fluid, outputs=outputs)
        print(f"wrote {_shown(path, args.out)}/ (build: cc -O2 -std=c99 -o ehsa_step main.c ehsa_core.c ehsa_model.c -lm)")
    return 0


def _shown(path, given):
    """The written path as the user gave it: relative to the working directory when ``--out`` was relative."""
    import os
    from pathlib import Path
    if Path(given).is_absolute():
        return str(path)
    try:
        return os.path.relpath(path)
    except ValueError:          # another drive (Windows)
        return str(path)
