"""The ``labsuite`` command line: thin argparse front over the public API.

Each layer contributes its subcommands through a ``commands`` module with a
``register(subparsers)`` function; this file only assembles them, applies the conventions of
``docs/cli.md`` to every subcommand (one help formatter showing ``(default: X)``, no abbreviated
long options, an unknown option reported with *that* subcommand's usage) and turns labsuite errors
into a clear message and exit status (never a traceback for a user mistake).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Iterator, Sequence

from labsuite import __version__
from labsuite.errors import InputError, LabsuiteError

#: Modules that register subcommands, in help order.
COMMAND_MODULES = (
    "labsuite.models.commands",
    "labsuite.fmu.commands",
    "labsuite.control.design.commands",
    "labsuite.control.blocks.commands",
    "labsuite.control.export_commands",
    "labsuite.experiments.commands",
    "labsuite.report.commands",
    "labsuite.grading.commands",
)

#: Options renamed by the command-line conventions of docs/cli.md: old spelling -> new one. An old spelling is
#: not accepted (one spelling per concept); the error message names the new one.
RENAMED_OPTIONS: dict[str, str] = {
    "--fmi": "--fmi-version", "--workers": "--jobs", "--h": "--delay-s", "--sigma": "--sigma-per-s",
    "--G": "--sweep-amplitude-rad-s2", "--map-sigmas": "--map-sigmas-per-s", "--map-hs": "--map-delays-s",
    "--q": "--q-diag", "--r": "--r-diag", "--w": "--w-diag", "--v": "--v-diag", "--dt": "--dt-s",
    "--t-final": "--t-final-s", "--sample-time": "--sample-time-s", "--sweep": "--sweep-window-s",
    "--dx0": "--dx0-rad", "--sweep-positions": "--sweep-positions-rad", "--sweep-rates": "--sweep-rates-rad-s",
}

#: Namespace attribute holding the innermost subparser that parsed the command line.
PARSER_ATTR = "_labsuite_parser"


class HelpFormatter(argparse.HelpFormatter):
    """The one help format: every option with a default shows ``(default: X)`` at the end of its help.

    Defaults that are None, False or an empty list (nothing given) are not shown; an option whose
    default needs words (``(default: all cores)``) writes it in its help text in the same form.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "(default: " in text or "%(default)" in text or not action.option_strings:
            return text
        if action.default in (None, False, [], argparse.SUPPRESS):
            return text
        return f"{text} (default: %(default)s)"


def iter_parsers(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
                 ) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    """Every parser of the tree with its command path (``()`` for the top level, ``("assignment", "make")``)."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from iter_parsers(sub, (*path, name))


def build_parser() -> argparse.ArgumentParser:
    """Assemble the argument parser from every command module (conventions of docs/cli.md applied)."""
    parser = argparse.ArgumentParser(prog="labsuite", description=(
        "Twin Rotor MIMO and 3-DOF helicopter lab: FMUs, co-simulation, LQR/Kalman/LQG and delay-LMI "
        "design, experiments, HTML/PDF report, grading."), formatter_class=HelpFormatter, allow_abbrev=False)
    parser.add_argument("--version", action="version", version=f"labsuite {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    for _, p in iter_parsers(parser):
        p.formatter_class = HelpFormatter
        p.allow_abbrev = False
        p.set_defaults(**{PARSER_ATTR: p})
    return parser


def _unrecognized(extras: Sequence[str]) -> str:
    msg = f"unrecognized arguments: {' '.join(extras)}"
    hints = [f"{old} is now {RENAMED_OPTIONS[old]}" for old in dict.fromkeys(e.split("=", 1)[0] for e in extras)
             if old in RENAMED_OPTIONS]
    if hints:
        msg += f" ({'; '.join(hints)}; see docs/cli.md)"
    return msg


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 1 failure reported by the command, 2 user error or usage error;
    ``--help`` and ``--version`` return 0)."""
    parser = build_parser()
    try:
        args, extras = parser.parse_known_args(argv)
        if extras:  # reported by the subcommand that was parsing, with its usage (argparse would print the top's)
            getattr(args, PARSER_ATTR, parser).error(_unrecognized(extras))
    except SystemExit as exc:  # argparse printed the usage error (2) or --help / --version (0)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"labsuite {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except LabsuiteError as exc:
        print(f"labsuite {args.command}: failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
