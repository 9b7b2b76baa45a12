"""The command-line conventions of docs/cli.md, checked on every subcommand's parser (issue 16).

Walks the whole parser tree of ``labsuite``: kebab-case long options, help text on every option with the
default shown as ``(default: X)``, units in the names of physical quantities, one spelling per concept, and an
unknown option reported with *that* subcommand's usage and exit status 2.
"""

from __future__ import annotations

import argparse
import re

import pytest

from labsuite.cli import RENAMED_OPTIONS, HelpFormatter, build_parser, iter_parsers, main
from labsuite.models.commands import finite_float, nonnegative_float, positive_float

PARSERS = [(path, p) for path, p in iter_parsers(build_parser()) if path]
LEAVES = [(path, p) for path, p in PARSERS
          if not any(isinstance(a, argparse._SubParsersAction) for a in p._actions)]

#: Unit suffixes of option names (docs/cli.md): seconds, radians, rad/s, rad/s^2, 1/s.
UNIT_SUFFIXES = ("-s", "-rad", "-rad-s", "-rad-s2", "-per-s")
#: Float options that are not one physical quantity, with the reason.
DIMENSIONLESS = {
    "--gamma": "a norm bound of the mixed-unit augmented state (paper eq. 13)",
    "--phi-norm": "||phi||_h of the mixed-unit initial function (paper eq. 17)",
    "--mu-factor": "a ratio to the certified bound",
}
FLOAT_TYPES = (float, finite_float, positive_float, nonnegative_float)


def _options(p: argparse.ArgumentParser):
    return [a for a in p._actions if a.option_strings and not isinstance(a, argparse._HelpAction)
            and not isinstance(a, argparse._VersionAction)]


def test_the_tree_has_every_subcommand():
    names = {" ".join(path) for path, _ in LEAVES}
    assert {"models", "model", "decisions", "build-fmus", "analyze", "lqr", "kalman", "lmi", "simulate",
            "export-controller", "experiments", "run", "report", "assignment make", "assignment gradescope",
            "grade", "grade-all"} <= names


@pytest.mark.parametrize(("path", "parser"), LEAVES, ids=[" ".join(p) for p, _ in LEAVES])
def test_options_follow_the_conventions(path, parser):
    fmt = HelpFormatter(prog="labsuite")
    for a in _options(parser):
        for s in a.option_strings:
            assert re.fullmatch(r"--[a-z0-9]+(-[a-z0-9]+)*|-[a-zA-Z]", s), (path, s)  # kebab-case
            assert s not in RENAMED_OPTIONS, (path, s, "old spelling")
        long = [s for s in a.option_strings if s.startswith("--")]
        assert long, (path, a.option_strings, "every option has a long name")
        assert a.help and a.help.strip(), (path, long, "help text")
        shown = fmt._get_help_string(a) % {"default": a.default}
        if a.default not in (None, False, [], argparse.SUPPRESS):
            assert f"(default: {a.default})" in shown, (path, long, shown)
        # a default given in words uses the same form: nothing like "(default 2)" or "default: x" is left once
        # the "(default: ...)" groups are removed
        rest = re.sub(r"\(default: [^()]*(\([^()]*\)[^()]*)*\)", "", a.help)
        assert "(default" not in rest and "default:" not in rest, (path, long, a.help)
        if a.type in FLOAT_TYPES:
            assert long[0].endswith(UNIT_SUFFIXES) or long[0] in DIMENSIONLESS, (path, long[0], "unit in name")
    for a in parser._actions:
        if not a.option_strings and not isinstance(a, argparse._SubParsersAction):
            assert a.help, (path, a.dest, "positional help text")


def test_one_spelling_per_concept_across_subcommands():
    spellings: dict[str, set[tuple[str, ...]]] = {}
    for _, parser in LEAVES:
        for a in _options(parser):
            spellings.setdefault(a.dest, set()).add(tuple(a.option_strings))
    for dest, forms in spellings.items():
        assert len(forms) == 1, (dest, forms)
    for old, new in RENAMED_OPTIONS.items():
        assert new.lstrip("-").replace("-", "_") in spellings, (old, new)


@pytest.mark.parametrize(("path", "parser"), LEAVES, ids=[" ".join(p) for p, _ in LEAVES])
def test_unknown_option_prints_the_subcommands_usage(path, parser, capsys):
    argv = list(path)
    for a in parser._actions:
        if not a.option_strings and not isinstance(a, argparse._SubParsersAction) and a.nargs != "?":
            argv.append("x")
        elif a.option_strings and a.required:
            argv += [a.option_strings[-1], "x"]
    assert main([*argv, "--no-such-option"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"usage: labsuite {' '.join(path)} "), err
    assert "unrecognized arguments: --no-such-option" in err and "Traceback" not in err


def test_old_spellings_name_the_new_one(capsys):
    assert main(["report", "--workers", "2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: labsuite report ") and "--workers is now --jobs" in err
    assert main(["lmi", "helicopter-3dof", "--h=0.02"]) == 2
    assert "--h is now --delay-s" in capsys.readouterr().err


def test_no_abbreviated_options(capsys):
    # `--t-final` would silently mean `--t-final-s` with argparse's prefix matching
    assert main(["simulate", "twin-rotor", "--t-final", "1"]) == 2
    assert "--t-final is now --t-final-s" in capsys.readouterr().err
    assert main(["report", "--no-ca"]) == 2


def test_help_exits_0(capsys):
    assert main(["lqr", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--q-diag STATE=WEIGHT[,STATE=WEIGHT...]" in out and "(default: 0.1)" in out
