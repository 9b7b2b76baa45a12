"""``labsuite models`` and ``labsuite model NAME``."""

from __future__ import annotations

import argparse
import json

from labsuite.models.registry import get_plant, list_plants


def add_plant_arguments(p: argparse.ArgumentParser, *, positional: bool = True) -> None:
    """Add the common plant options (NAME, --variant, --set, --parameters) to a subparser."""
    if positional:
        p.add_argument("plant", metavar="PLANT", help="plant name (see `labsuite models`)")
    p.add_argument("--variant", default=None, metavar="PRESET|DECISION=CHOICE,...",
                   help="preset (twin-rotor: physical|guide; helicopter-3dof: paper|physical) or "
                        "comma-separated decision=choice pairs (default: the plant's default preset, see "
                        "`labsuite model PLANT`)")
    p.add_argument("--parameters", default=None, metavar="FILE", help="complete parameter TOML file")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE[,NAME=VALUE...]",
                   help="override parameters (SI units); repeatable")


def parse_variant(text: str | None):
    """``"guide"`` -> ``"guide"``; ``"a=b,c=d"`` -> ``{"a": "b", "c": "d"}``."""
    if text is None or "=" not in text:
        return text
    out = {}
    for item in text.split(","):
        key, _, value = item.partition("=")
        out[key.strip()] = value.strip()
    return out


def parse_assignments(items, *, what: str = "--set", names=None, finite: bool = True,
                      value_name: str = "VALUE") -> dict[str, float]:
    """Parse ``NAME=VALUE[,NAME=VALUE...]`` items (repeatable option) into floats.

    The one syntax of every named-value option of the CLI (docs/cli.md): ``--set``, ``--at``,
    ``--initial``, ``--xhat0``, ``--q-diag``, ...

    Parameters
    ----------
    items : sequence of str
        The option's values (each may hold several comma-separated pairs).
    what : str
        The option, for the messages.
    names : sequence of str, optional
        The valid names (unknown ones are refused with the nearest one); any name when None.
    finite : bool
        Refuse NaN and infinities.
    value_name : str
        What a value is, for the messages (``WEIGHT``, ``VALUE``).

    Raises
    ------
    InputError
        Every bad item listed: not ``NAME=NUMBER``, a positional list (``1,2,3``), an unknown or
        repeated name, a non-finite number.
    """
    import math

    from labsuite.errors import InputError, suggest

    out: dict[str, float] = {}
    problems: list[str] = []
    example = f"{what} {names[0] if names else 'NAME'}=1{',' + names[1] + '=2' if names and len(names) > 1 else ''}"
    for item in items:
        pairs = [x for x in str(item).split(",") if x.strip()] or [str(item)]
        if all("=" not in x for x in pairs):
            problems.append(f"{what} '{item}': expected NAME={value_name} pairs by name, e.g. {example}"
                            + (f" (names: {', '.join(names)})" if names else ""))
            continue
        for pair in pairs:
            key, sep, value = pair.partition("=")
            key = key.strip()
            try:
                if not sep or not key:
                    raise ValueError
                v = float(value)
            except ValueError:
                problems.append(f"{what} '{pair}': expected NAME={value_name} with a number, e.g. {example}")
                continue
            if names is not None and key not in names:
                problems.append(f"{what} '{key}': unknown name{suggest(key, names)}; expected one of "
                                f"{', '.join(names)}")
            elif key in out:
                problems.append(f"{what} '{key}': given twice ({out[key]:g} and {v:g})")
            elif finite and not math.isfinite(v):
                problems.append(f"{what} {key}={value.strip()}: expected a finite number")
            else:
                out[key] = v
    if problems:
        raise InputError(problems)
    return out


def plant_from_args(args):
    """Build the plant selected by :func:`add_plant_arguments` options."""
    return get_plant(args.plant, variant=parse_variant(args.variant), parameter_file=args.parameters,
                     parameters=parse_assignments(args.set, finite=False) or None)


def _cmd_models(args) -> int:
    rows = list_plants()
    if args.json:
        print(json.dumps([{"name": n, "title": t} for n, t in rows], indent=2))
    else:
        for n, t in rows:
            print(f"{n:18s} {t}")
    return 0


def _cmd_model(args) -> int:
    model = plant_from_args(args)
    s = model.summary()
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    print(f"{s['title']}  [{s['name']}]")
    for group in ("states", "inputs", "outputs"):
        print(f"\n{group}:")
        for v in s[group]:
            kind = f" ({v['kind']})" if v["kind"] else ""
            print(f"  {v['name']:12s} [{v['unit']}]{kind}  {v['description']}")
    print("\nparameters:")
    for q in s["parameters"]:
        print(f"  {q['name']:11s} = {q['value']:<12.6g} {q['unit']:10s} {q['description']}  <{q['source']}>")
    op = s["default_operating_point"]
    print(f"\ndefault operating point: {op['label']} (residual {op['residual']:.2e})")
    for k, v in op["x0"].items():
        print(f"  x0.{k:10s} = {v: .6g}")
    for k, v in op["u0"].items():
        print(f"  u0.{k:10s} = {v: .6g}")
    if s["operating_ranges"]:
        print("\noperating-point range (points outside are refused):")
        for k, r in s["operating_ranges"].items():
            print(f"  {k:12s} in [{r['low']:g}, {r['high']:g}] {r['unit']}  <{r['source']}>")
    print("\ndecisions on the documents' typos and ambiguities:")
    for d in s["decisions"]:
        print(f"  [{d['key']}] {d['title']} ({d['equations']})")
        print(f"      selected: {d['selected']}  (choices: {', '.join(d['choices'])}; default {d['default']})")
        print(f"      document: {d['document_says']}")
        print(f"      physics:  {d['physics_says']}")
    return 0


def _cmd_decisions(args) -> int:
    from labsuite.models.docs import decisions_markdown

    print(decisions_markdown())
    return 0


def register(sub) -> None:
    """Register ``models``, ``model`` and ``decisions``."""
    p = sub.add_parser("models", help="list the plants")
    p.add_argument("--json", action="store_true", help="machine-readable output (JSON on stdout)")
    p.set_defaults(func=_cmd_models)
    p = sub.add_parser("model", help="print a plant's states, inputs, outputs, parameters and decisions")
    add_plant_arguments(p)
    p.add_argument("--json", action="store_true", help="machine-readable output (JSON on stdout)")
    p.set_defaults(func=_cmd_model)
    p = sub.add_parser("decisions", help="print the decisions table (markdown) of every plant")
    p.set_defaults(func=_cmd_decisions)


def _number(text: str, *, what: str):
    import math

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return v


def finite_float(text: str) -> float:
    """argparse ``type``: a finite number (NaN and infinities refused with the usage)."""
    return _number(text, what="a finite number")


def positive_float(text: str) -> float:
    """argparse ``type``: a finite number > 0."""
    v = _number(text, what="a finite number > 0")
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def nonnegative_float(text: str) -> float:
    """argparse ``type``: a finite number >= 0."""
    v = _number(text, what="a finite number >= 0")
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return v


def _integer(text: str, lowest: int) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= {lowest}, got {text!r}") from None
    if v < lowest:
        raise argparse.ArgumentTypeError(f"expected an integer >= {lowest}, got {text!r}")
    return v


def positive_int(text: str) -> int:
    """argparse ``type``: an integer >= 1 (``--jobs``, ``--max-steps``)."""
    return _integer(text, 1)


def nonnegative_int(text: str) -> int:
    """argparse ``type``: an integer >= 0 (``--seed``)."""
    return _integer(text, 0)
