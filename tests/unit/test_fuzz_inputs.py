"""Property-based tests of the user inputs (issue 16): parameter files, experiment specs, CLI options.

Whatever a user gives, labsuite either works or raises its :class:`~labsuite.errors.InputError` naming the
field (the CLI: exit status 2 with the message, 1 for a failure it reports, never a traceback); no other
exception escapes, and nothing outside the output directory changes. Hypothesis runs derandomized (the same
cases on every run, CI is deterministic) with no example database (nothing written to the tree), and with
``max_examples`` chosen so this file runs in well under a minute on a loaded 2-core machine. The number of
cases of each test is printed (``pytest -s``) and recorded in docs/cli.md.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
import tomllib
from collections.abc import Iterator
from pathlib import Path

# hypothesis is a declared test dependency (pyproject's test extra): imported, never skipped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.configuration import set_hypothesis_home_dir

# Hypothesis's own caches go to the temporary directory, not to the working tree
set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "labsuite-hypothesis")

from labsuite.cli import main  # noqa: E402
from labsuite.errors import InputError  # noqa: E402
from labsuite.experiments.registry import shipped_specs  # noqa: E402
from labsuite.experiments.spec import load_spec  # noqa: E402
from labsuite.models import get_plant, parameter_file_path  # noqa: E402

#: Examples per test (the number of cases run, recorded in docs/cli.md).
N_PARAMETER_FILES = 60
N_SPECS = 120
N_CLI = 120
N_SIMULATE = 25

FUZZ = settings(derandomize=True, database=None, deadline=None, print_blob=False,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

PLANTS = ("twin-rotor", "helicopter-3dof")
COUNTS: dict[str, int] = {}


# -- TOML text from Python data (tomllib reads, there is no writer in the standard library) ------------------
def _string(text: str) -> str:
    """A TOML basic string: quote, backslash and control characters escaped, everything else as is."""
    out = []
    for c in text:
        if c in '"\\':
            out.append("\\" + c)
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_string(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_text(data: dict) -> str:
    """TOML for a spec or parameter file: scalars first, then one ``[table]`` per dict value."""
    lines = [f"{_string(k)} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{_string(k)}]")
            lines += [f"{_string(kk)} = {_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def test_toml_writer_round_trips():
    data = {"a": 1, "b": [1.5, "x\u007f\"\\\U00010000"], "t": {"c": math.inf, "d": {"e": False}}}
    assert tomllib.loads(toml_text(data)) == data


# -- strategies ---------------------------------------------------------------------------------------------
TEXT = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12)
NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**30, 10**30),
                    st.sampled_from([0, -1, 0.0, -0.0, 1e-300, 1e300, 3, 20, 10**400]))
SCALARS = st.one_of(NUMBERS, st.booleans(), TEXT)
VALUES = st.one_of(SCALARS, st.lists(SCALARS, max_size=4), st.dictionaries(TEXT, SCALARS, max_size=2))


@contextlib.contextmanager
def scratch_cwd() -> Iterator[Path]:
    """A fresh temporary working directory (restored afterwards)."""
    old = Path.cwd()
    with tempfile.TemporaryDirectory(prefix="labsuite-fuzz-") as d:
        os.chdir(d)
        try:
            yield Path(d)
        finally:
            os.chdir(old)


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    """Relative path -> (size, mtime_ns) of every file under ``root``."""
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in root.rglob("*") if p.is_file()}


REPO = Path(__file__).resolve().parents[2]
WATCHED = [REPO / "fmus", REPO / "src" / "labsuite" / "experiments" / "specs", REPO / "src" / "labsuite" / "models"
           / "data"]


def watched_state() -> dict[str, dict[str, tuple[int, int]]]:
    return {str(d): snapshot(d) for d in WATCHED if d.is_dir()}


# -- parameter files ----------------------------------------------------------------------------------------
def _shipped_parameters(plant: str) -> dict:
    return tomllib.loads(parameter_file_path(plant).read_text(encoding="utf-8"))


@st.composite
def parameter_files(draw):
    """(plant, TOML text, mutated key or None): a shipped parameter file with a few entries changed."""
    plant = draw(st.sampled_from(PLANTS))
    data = _shipped_parameters(plant)
    table = data.get("parameters", data)
    keys = sorted(table)
    for _ in range(draw(st.integers(0, 3))):
        op = draw(st.sampled_from(["set", "delete", "unknown", "unit"]))
        key = draw(st.sampled_from(keys))
        if op == "set":
            table[key] = draw(VALUES)
        elif op == "delete":
            table.pop(key, None)
        elif op == "unknown":
            table[draw(TEXT.filter(lambda s: s not in table)) or "zz"] = draw(SCALARS)
        else:
            table[key] = {"value": draw(NUMBERS), "unit": draw(st.one_of(TEXT, st.just("kg")))}
    if draw(st.booleans()) and "parameters" in data:
        data["parameters"] = draw(st.one_of(st.just(table), SCALARS))
    text = toml_text(data)
    if draw(st.integers(0, 9)) == 0:  # now and then not TOML at all
        text = draw(st.text(max_size=40))
    return plant, text


@settings(FUZZ, max_examples=N_PARAMETER_FILES)
@given(parameter_files())
def test_fuzz_parameter_files(case):
    plant, text = case
    COUNTS["parameter files"] = COUNTS.get("parameter files", 0) + 1
    with scratch_cwd() as cwd:
        path = cwd / "params.toml"
        path.write_text(text, encoding="utf-8")
        before = snapshot(cwd)
        try:
            model = get_plant(plant, parameter_file=path)
        except InputError as exc:
            assert "params.toml" in str(exc), exc  # names the file (and, inside it, the parameter)
        else:
            assert all(math.isfinite(v) for v in model.parameter_values.values())
        assert snapshot(cwd) == before


# -- experiment specs ---------------------------------------------------------------------------------------
SPEC_NAMES = sorted(shipped_specs())


@st.composite
def spec_mutations(draw):
    """(TOML text, mutated key): a shipped spec with one key changed, removed, added or resized."""
    name = draw(st.sampled_from(SPEC_NAMES))
    data = tomllib.loads(shipped_specs()[name].read_text(encoding="utf-8"))
    where = draw(st.sampled_from(["top", "params", "parameters"]))
    table = data if where == "top" else data.setdefault(where, {})
    keys = sorted(table) or ["g"]
    op = draw(st.sampled_from(["set", "delete", "unknown", "resize"]))
    key = draw(st.sampled_from(keys))
    if op == "set":
        table[key] = draw(VALUES)
    elif op == "delete":
        table.pop(key, None)
    elif op == "unknown":
        key = draw(TEXT.filter(lambda s: s and s not in table)) if draw(st.booleans()) else key + "_typo"
        table[key] = draw(SCALARS)
    else:
        lists = [k for k, v in table.items() if isinstance(v, list)] or [key]
        key = draw(st.sampled_from(lists))
        old = table.get(key) if isinstance(table.get(key), list) else []
        table[key] = old[: draw(st.integers(0, len(old)))] + draw(st.lists(NUMBERS, max_size=3))
    return toml_text(data), key


@settings(FUZZ, max_examples=N_SPECS)
@given(spec_mutations())
def test_fuzz_specs(case):
    text, key = case
    COUNTS["specs"] = COUNTS.get("specs", 0) + 1
    with scratch_cwd() as cwd:
        path = cwd / "spec.toml"
        path.write_text(text, encoding="utf-8")
        before = snapshot(cwd)
        try:
            spec = load_spec(path)
        except InputError as exc:
            msg = str(exc)
            assert "spec.toml" in msg, msg
            # one mutation: the message names the field, or the key the field belongs to
            assert (key in msg or repr(key) in msg or "missing key" in msg
                    or "unknown kind" in msg or "needs plant" in msg or "variant" in msg), (key, msg)
        else:  # accepted: no silent NaN, infinity or inverted operating point
            for k, v in spec.params.items():
                for x in (v if isinstance(v, list) else [v]):
                    if isinstance(x, float):
                        assert math.isfinite(x), (k, v)
                if k.endswith(("phi0_rad", "eps0_rad")):
                    assert abs(v) <= 1.0, (k, v)
            assert all(math.isfinite(v) for v in spec.parameters.values())
        assert snapshot(cwd) == before


# -- CLI options --------------------------------------------------------------------------------------------
OPTION_VALUES = st.one_of(
    st.sampled_from(["0", "-1", "1", "0.1", "nan", "inf", "-inf", "1e400", "1e7", "1e300", "1e-300", "abc", "", "3",
                     "phi=0.1", "phi=nan", "phi0_rad=3", "phi0_rad=0.2", "eps0_rad=0.1", "phi=1,theta=2",
                     "200,1,100", "v_phi=0", "tau_d_phi=1e-6", "dphi=inf", "guide", "paper", "x=y",
                     "a:b", "0:1", "m_e=-1", "g=nan", "K_phi=1e300", "phi=1e300", "v_phi=1e-300",
                     "phi0_rad=0.9,dtheta0_rad_s=1e6"]),
    TEXT)
FAST_COMMANDS = {
    "model": ["--variant", "--set", "--json", "--parameters"],
    "lqr": ["--at", "--q-diag", "--r-diag", "--dx0-rad", "--json", "--set", "--variant"],
    "kalman": ["--at", "--w-diag", "--v-diag", "--dt-s", "--json", "--set"],
    "analyze": ["--at", "--json", "--sweep-positions-rad", "--sweep-rates-rad-s", "--set"],
}
FLAGS = {"--json"}


@st.composite
def cli_argvs(draw, commands: dict[str, list[str]]):
    cmd = draw(st.sampled_from(sorted(commands)))
    argv = [cmd, draw(st.one_of(st.sampled_from(PLANTS), st.sampled_from(["twin-rotr", "", "-x"])))]
    for _ in range(draw(st.integers(0, 4))):
        opt = draw(st.one_of(st.sampled_from(commands[cmd]), st.sampled_from(["--bogus", "--dt", "--q", "-z"])))
        argv.append(opt)
        if opt == "--out":  # inside the scratch directory (an absolute path would write elsewhere, as asked)
            argv.append(draw(st.sampled_from(["r.csv", "r.npz", "sub/r.csv", "r.txt", "", "."])))
        elif opt not in FLAGS:
            argv.append(draw(OPTION_VALUES))
    return argv


def run_cli(argv: list[str]) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, err.getvalue()


@settings(FUZZ, max_examples=N_CLI)
@given(cli_argvs(FAST_COMMANDS))
def test_fuzz_cli_fast_commands(argv):
    COUNTS["cli"] = COUNTS.get("cli", 0) + 1
    watched = watched_state()
    with scratch_cwd() as cwd:
        before = snapshot(cwd)
        rc, err = run_cli(argv)
        assert rc in (0, 1, 2), (argv, rc)
        assert "Traceback" not in err, (argv, err)
        if rc:
            assert err.strip(), (argv, "a failure says why")
        assert snapshot(cwd) == before, argv  # these commands write nothing
    assert watched_state() == watched


SIMULATE_OPTIONS = {"simulate": ["--controller", "--dt-s", "--t-final-s", "--initial", "--seed", "--sample-time-s",
                                 "--sweep-window-s", "--max-steps", "--out", "--no-noise", "--quantize"]}


@settings(FUZZ, max_examples=N_SIMULATE)
@given(cli_argvs(SIMULATE_OPTIONS), st.sampled_from(["lqr", "lqg", "open-loop"]))
def test_fuzz_cli_simulate(argv, controller):
    COUNTS["simulate"] = COUNTS.get("simulate", 0) + 1
    # tiny runs: at most 50 master steps unless the case changes --t-final-s / --dt-s (then bounded by
    # --max-steps 200, given last so it wins unless the case gives it too)
    argv = [*argv[:2], "--controller", controller, "--t-final-s", "0.05", "--dt-s", "0.001", *argv[2:],
            "--max-steps", "200"] if "--max-steps" not in argv else [*argv[:2], "--t-final-s", "0.05", *argv[2:]]
    watched = watched_state()
    with scratch_cwd() as cwd:
        before = snapshot(cwd)
        rc, err = run_cli(argv)
        assert rc in (0, 1, 2), (argv, rc)
        assert "Traceback" not in err, (argv, err)
        after = snapshot(cwd)
        new = set(after) - set(before)
        outs = {argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--out"}
        assert all(any(Path(n) == Path(o) or Path(o) in Path(n).parents for o in outs) for n in new), (argv, new)
        assert {k: v for k, v in after.items() if k in before} == before
    assert watched_state() == watched


def test_fuzz_case_counts_are_recorded():
    """Runs last in this file: prints the number of cases each fuzz test ran (docs/cli.md records them)."""
    print("fuzz cases run:", json.dumps(COUNTS))
    for name, n in (("parameter files", N_PARAMETER_FILES), ("specs", N_SPECS), ("cli", N_CLI),
                    ("simulate", N_SIMULATE)):
        if name in COUNTS:  # (absent when only some tests were selected)
            assert COUNTS[name] >= n // 2, (name, COUNTS[name])
