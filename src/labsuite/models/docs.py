"""The decisions table (docs/decisions.md) rendered from the models' recorded decisions."""

from __future__ import annotations

from labsuite.models.registry import PLANTS


def decisions_markdown() -> str:
    """Markdown of every plant's decisions on the documents' typos and ambiguities (one source: the models)."""
    out = ["# Decisions on the source documents' typos and ambiguities", "",
           "Generated from the models (`labsuite decisions > docs/decisions.md`; a test keeps it in sync).",
           "Each decision is a selectable model variant: `get_plant(name, variant={key: choice})`, "
           "`--variant key=choice` on the CLI, `variant = {...}` in an experiment spec. The first choice is the "
           "default.", ""]
    for name, mod in PLANTS.items():
        out += [f"## {mod.TITLE} (`{name}`)", "",
                "Presets: " + "; ".join(f"`{k}` = " + ", ".join(f"{a}={b}" for a, b in v.items())
                                         for k, v in mod.PRESETS.items()), "",
                "| key | decision | equations | the document says | physics says | choices (default first) "
                "| why |", "|---|---|---|---|---|---|---|"]
        for d in mod.DECISIONS:
            cells = [f"`{d.key}`", d.title, d.equations, d.document_says, d.physics_says,
                     ", ".join(f"`{c}`" for c in d.choices), d.justification]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        out += ["", "Further typos that need no variant:", "", "| where | printed | used |", "|---|---|---|"]
        out += [f"| {a} | {b} | {c} |" for a, b, c in getattr(mod, "TEXT_NOTES", ())]
        ranges = getattr(mod, "OPERATING_RANGES", ())
        if ranges:
            out += ["", "Operating-point ranges (a point outside is refused by `operating_point`, `trim_point`, the "
                    "CLI's `--at` and the spec loader):", "", "| keyword | range | source |", "|---|---|---|"]
            out += [f"| `{r.keyword}` | [{r.low:g}, {r.high:g}] {r.unit} | {r.source} |" for r in ranges]
        out.append("")
    return "\n".join(out)
