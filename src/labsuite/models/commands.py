"""``labsuite models`` and ``labsuite model NAME``."""

from __future__ import annotations

import argparse
import json

from labsuite.models.registry import get_plant, list_plants


def add_plant_arguments(p: argparse.ArgumentParser, *, positional: bool = True) -> None:
    """Add the common plant options (NAME, --variant, --set, --parameters) to a subparser."""
    if positional:
        p.add_argument("plant", metavar="PLANT", help="plant name (see `labsuite models`)")
    p.add_argument("--variant", default=None,
                   help="preset (twin-rotor: physical|guide; helicopter-3dof: paper|physical) or "
                        "comma-separated decision=choice pairs")
    p.add_argument("--parameters", default=None, metavar="FILE", help="complete parameter TOML file")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override one parameter (SI units); repeatable")


def parse_variant(text: str | None):
    """``"guide"`` -> ``"guide"``; ``"a=b,c=d"`` -> ``{"a": "b", "c": "d"}``."""
    if text is None or "=" not in text:
        return text
    out = {}
    for item in text.split(","):
        key, _, value = item.partition("=")
        out[key.strip()] = value.strip()
    return out


def parse_assignments(items, *, what: str = "--set") -> dict[str, float]:
    """Parse ``NAME=VALUE`` items into floats (every bad item is listed)."""
    from labsuite.errors import InputError

    out, problems = {}, []
    for item in items:
        key, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[key.strip()] = float(value)
        except ValueError:
            problems.append(f"{what} '{item}': expected NAME=VALUE with a number")
    if problems:
        raise InputError(problems)
    return out


def plant_from_args(args):
    """Build the plant selected by :func:`add_plant_arguments` options."""
    return get_plant(args.plant, variant=parse_variant(args.variant), parameter_file=args.parameters,
                     parameters=parse_assignments(args.set) or None)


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
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=_cmd_models)
    p = sub.add_parser("model", help="print a plant's states, inputs, outputs, parameters and decisions")
    add_plant_arguments(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=_cmd_model)
    p = sub.add_parser("decisions", help="print the decisions table (markdown) of every plant")
    p.set_defaults(func=_cmd_decisions)
