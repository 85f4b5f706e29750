"""Shared CLI options: friendly units at the edge (°C, MPa, mm), SI inside."""
from __future__ import annotations

import argparse
from pathlib import Path
import math
import re

from ehsa_sym.fluid import DEFAULT_FLUID, FLUID_NAMES

from analysis.simulation import Conditions

_UNITS = {
    "pressure": ({"pa": 1.0, "kpa": 1e3, "mpa": 1e6, "bar": 1e5}, "mpa"),
    "length": ({"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6}, "mm"),
    "force": ({"n": 1.0, "kn": 1e3}, "n"),
    "velocity": ({"m/s": 1.0, "mm/s": 1e-3, "um/s": 1e-6, "µm/s": 1e-6}, "mm/s"),
}
_EXAMPLES = {"pressure": "17, 17MPa, 170bar", "length": "1.5, 1.5mm, 1500um", "force": "200, 0.2kN",
             "velocity": "50, 50mm/s, 0.05m/s"}


def quantity(kind):
    """argparse type: a finite number with an optional unit suffix; the bare number is in the default unit."""
    table, default = _UNITS[kind]

    def conv(text):
        m = re.fullmatch(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-zµ/]*)\s*", str(text))
        if not m:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {kind} (e.g. {_EXAMPLES[kind]})")
        unit = (m.group(2) or default).lower()
        if unit not in table:
            raise argparse.ArgumentTypeError(f"unit {m.group(2)!r} unknown for {kind}; valid: {', '.join(table)}")
        v = float(m.group(1)) * table[unit]
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not finite")
        return v
    conv.__name__ = kind
    return conv


def finite(text):
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number")
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def int_range(lo, hi):
    """argparse type: an integer in [lo, hi]."""
    def conv(text):
        try:
            v = int(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer")
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v} is outside the valid range {lo}..{hi}")
        return v
    conv.__name__ = "integer"
    return conv


def add_load_arg(p):
    p.add_argument("--no-load", action="store_true",
                   help="leave the external load of §2.4.1 out of the model (default: as the requirements' include_load)")


def fluid_name(text):
    from ehsa_sym.fluid import get_fluid
    try:
        return get_fluid(text).name
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc))


def add_condition_args(p):
    g = p.add_argument_group("operating condition")
    g.add_argument("--temperature", type=finite, default=20.0, metavar="C", help="fluid temperature [°C] (default 20)")
    g.add_argument("--supply-pressure", type=quantity("pressure"), default=17e6, metavar="P",
                   help="supply pressure, absolute; bare number in MPa, or with unit Pa/kPa/MPa/bar (default 17)")
    g.add_argument("--return-pressure", type=quantity("pressure"), default=0.3e6, metavar="P",
                   help="return pressure, absolute; bare number in MPa (default 0.3)")
    g.add_argument("--fluid", type=fluid_name, default=DEFAULT_FLUID, metavar="NAME",
                   help=f"hydraulic fluid: {', '.join(FLUID_NAMES)} (default {DEFAULT_FLUID})")
    g.add_argument("--params", default=None, metavar="FILE", help="JSON file of parameter overrides {name: value} (SI)")


def conditions_from(args) -> Conditions:
    c = Conditions(fluid=args.fluid, temperature=args.temperature + 273.15, supply_pressure=args.supply_pressure,
                   return_pressure=args.return_pressure)
    c.validate()
    return c


#: registry parameters that are the operating condition: the commands take them from their condition options
CONDITION_PARAMETERS = {"T": "--temperature (°C)", "p_s": "--supply-pressure (MPa)",
                        "p_r": "--return-pressure (MPa)"}


def load_params(path, condition_options=CONDITION_PARAMETERS):
    """The ``--params`` file as a ParameterSet, refusing the operating-condition parameters.

    The analysis commands set temperature and pressures from their condition options, which would silently
    replace a value in the file: a file that sets ``T``, ``p_s`` or ``p_r`` is refused, naming the option."""
    from ehsa_sym.parameters import ParameterSet
    ps = ParameterSet.from_file(path)
    import json
    keys = json.loads(Path(path).read_text(encoding="utf-8"))
    given = [k for k in condition_options if k in keys]
    if given:
        k = given[0]
        raise ValueError(f"parameter file '{path}' sets {k} = {keys[k]!r}, an operating condition of this "
                         f"command: give it with {condition_options[k]} instead")
    return ps


def params_from(args):
    from ehsa_sym.parameters import ParameterSet
    return load_params(args.params) if getattr(args, "params", None) else ParameterSet()
