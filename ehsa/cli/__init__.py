"""The ``ehsa`` command line: a thin layer over the Python API.

Every subcommand lives in ``ehsa/cli/<name>.py`` with
``add_parser(subparsers)``, ``run(args) -> int`` and ``EXAMPLES`` (the
example lines of its ``--help``).  Bad input prints one
line on stderr and exits 2 (never a traceback); a failed check exits 1.
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = ["simulate", "params"]   # modules in ehsa.cli, in help order
OPTIONAL_COMMANDS = ["validate", "characteristics", "bode", "sweep", "report", "envelope", "size", "tune_pi", "sensitivity",
                     "montecarlo", "export"]   # (a missing module is skipped)


class CLIError(Exception):
    """Bad input detected by the CLI (exit 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        raise CLIError(message)


def build_parser(only=None) -> argparse.ArgumentParser:
    """The ``ehsa`` parser; ``only`` (a command name) builds just that subcommand (its module alone imported)."""
    parser = _Parser(prog="ehsa", description="Compact jet-pipe EHSA for helicopter SCAS: simulate, validate, analyse, size.",
                     epilog="example:\n  ehsa validate --out out/validation\n"
                            "`ehsa COMMAND --help` shows the options and examples of each command.",
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    from ehsa import __version__
    parser.add_argument("--version", action="version", version=f"ehsa {__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    for name in COMMANDS + OPTIONAL_COMMANDS:
        if only is not None and name != only:
            continue
        try:
            mod = importlib.import_module(f"ehsa.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"ehsa.cli.{name}":
                continue
            raise
        p = mod.add_parser(sub)
        examples = getattr(mod, "EXAMPLES", ())
        if examples:      # every subcommand's --help ends with runnable example lines
            p.formatter_class = argparse.RawDescriptionHelpFormatter
            p.epilog = "example" + ("s" if len(examples) > 1 else "") + ":\n" + "\n".join(f"  {e}" for e in examples)
        p.set_defaults(_run=mod.run)
    return parser


def check_output_path(path, kind="dir"):
    """Refuse an output path that cannot be written, before any computation (exit 2).

    ``kind`` is ``"dir"`` (the command writes files into ``path``) or ``"file"`` (``path`` is the file).
    The nearest existing ancestor must be a directory in which a file can be created: probed by creating
    and removing a temporary file (permission bits alone do not tell, e.g. for root under /proc).
    Nothing is left behind."""
    import os
    import tempfile
    from pathlib import Path
    p = Path(path)
    if p.exists():
        if kind == "dir" and not p.is_dir():
            raise CLIError(f"--out {path}: exists and is not a directory")
        if kind == "file" and p.is_dir():
            raise CLIError(f"--out {path}: is a directory, expected a file name")
    probe_dir = p if kind == "dir" else p.parent
    anc = probe_dir if str(probe_dir) else Path(".")
    while not anc.exists():
        if anc.parent == anc:
            break
        anc = anc.parent
    if not anc.is_dir():
        raise CLIError(f"--out {path}: '{anc}' is not a directory")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".ehsa-probe-", dir=anc)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise CLIError(f"--out {path}: cannot write in '{anc}' ({exc.strerror or exc})") from None


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        for tok in argv:
            # argparse turns "--opt=--" into an empty list instead of an error
            if isinstance(tok, str) and tok.startswith("--") and tok.endswith("=--"):
                raise CLIError(f"argument {tok[:-3]}: '--' is not a valid value")
        if argv[:1] == ["simulate"] and not {"-h", "--help"} & set(argv):
            from ehsa.cli import simulate     # its plotting process starts first, to overlap with the rest
            simulate.start_dashboard_process()
        # a known command's parser alone (the other commands' modules and their imports are not loaded)
        first = argv[0] if argv and isinstance(argv[0], str) and "_" not in argv[0] else ""
        parser = build_parser(first.replace("-", "_") if first.replace("-", "_") in COMMANDS + OPTIONAL_COMMANDS else None)
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            parser.print_help()
            return 2
        if isinstance(getattr(args, "out", None), str):
            check_output_path(args.out, getattr(args, "_out_kind", "dir"))
        return int(args._run(args) or 0)
    except CLIError as exc:
        print(f"ehsa: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"ehsa: error: {str(exc).splitlines()[0] if str(exc) else 'invalid input'}", file=sys.stderr)
        return 2
    except BrokenPipeError:            # the reader of stdout went away (`ehsa ... | head`): nothing to report
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:
        if exc.filename is None:
            print(f"ehsa: internal error (OSError): {str(exc).splitlines()[0] if str(exc) else ''}", file=sys.stderr)
            return 1
        # a path that cannot be written or read after the pre-check (e.g. removed meanwhile): the user's path
        print(f"ehsa: error: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ehsa: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # an honest failure, still one line
        from analysis.simulation import SimulationError
        kind = "simulation failed" if isinstance(exc, SimulationError) else f"internal error ({type(exc).__name__})"
        print(f"ehsa: {kind}: {str(exc).splitlines()[0] if str(exc) else ''}", file=sys.stderr)
        return 1
    finally:
        if "ehsa.cli.simulate" in sys.modules:     # a plotting process no run took (bad arguments)
            sys.modules["ehsa.cli.simulate"].stop_dashboard_process()


if __name__ == "__main__":
    sys.exit(main())
