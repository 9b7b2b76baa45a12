"""The ``labsuite`` command line: thin argparse front over the public API.

Each layer contributes its subcommands through a ``commands`` module with a
``register(subparsers)`` function; this file only assembles them and turns labsuite errors
into a clear message and exit status 2 (never a traceback for a user mistake).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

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


def build_parser() -> argparse.ArgumentParser:
    """Assemble the argument parser from every command module."""
    parser = argparse.ArgumentParser(prog="labsuite", description=(
        "Twin Rotor MIMO and 3-DOF helicopter lab: FMUs, co-simulation, LQR/Kalman/LQG and delay-LMI "
        "design, experiments, HTML/PDF report, grading."))
    parser.add_argument("--version", action="version", version=f"labsuite {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 1 failure reported by the command, 2 user error)."""
    parser = build_parser()
    args = parser.parse_args(argv)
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
