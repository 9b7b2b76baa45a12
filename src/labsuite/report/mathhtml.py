"""LaTeX (the subset labsuite writes) -> typeset HTML+CSS mathematics, for the HTML and the PDF alike.

The report's mathematics comes from two places: the LaTeX that :func:`labsuite.control.design._latex.casadi_to_latex`
prints for the symbolic linearization (one converter for every CasADi expression), and the equations the
report writes itself (model, operating point, LQR/Kalman/LQG costs and Riccati equations, the paper's LMI).
:func:`math_html` turns both into HTML: italic variables, upright functions and digits, real sub- and
superscripts, stacked fractions (``inline-block`` with a rule), bracketed matrices (``inline-table``),
typographic operators. No TeX installation, no network, no script, no image: Chromium and WeasyPrint lay it
out like text, so long expressions wrap at their operators, the PDF text is searchable, and the cost is a
fraction of a millisecond per expression (docs/report.md compares it with ziamath's SVGs, matplotlib's
mathtext and MathML).

Supported: ``\\frac{a}{b}``, ``\\dfrac``, ``\\sqrt{x}``, ``^`` / ``_`` (braced or single token), ``\\left( \\right)``
(and ``[ ] | \\{ \\}``, ``.``), ``\\dot``, ``\\ddot``, ``\\hat``, ``\\bar``, ``\\tilde``, ``\\mathbf``, ``\\mathrm``,
``\\operatorname``, ``\\text``, Greek letters, the usual functions (``\\sin`` ...), operators and relations
(``\\cdot \\times \\le \\ge \\succ \\prec \\succeq \\preceq \\ne \\approx \\to \\infty \\int \\sum \\partial
\\nabla``), spaces (``\\, \\; \\quad \\qquad``), ``\\top``, ``\\begin{bmatrix|pmatrix|matrix|cases} ... \\end{...}``
with ``&`` and ``\\\\``. Anything else raises :class:`MathSyntaxError` naming the construct (tests render every
expression of the report, so an unsupported construct fails a test, never the reader).
"""

from __future__ import annotations

import html
import re
from functools import lru_cache

from markupsafe import Markup

__all__ = ["math_html", "MathSyntaxError", "RAW_SOURCE_PATTERNS", "SOLIDUS_CHARS"]

#: Strings that betray unrendered source (raw CasADi text, raw LaTeX, placeholders); the report tests grep
#: the HTML and the PDF text for them.
RAW_SOURCE_PATTERNS = (r"@\d+=", r"\bsq\(", r"\\frac", r"\\left", r"\\right", r"\\varphi", r"\\cdot",
                       r"expresión demasiado larga", r"expression too long", r"@long_expression")


class MathSyntaxError(ValueError):
    """A LaTeX construct :func:`math_html` does not support."""


_GREEK = {
    "alpha": "α", "beta": "β", "gamma": "γ", "delta": "δ", "epsilon": "ϵ", "varepsilon": "ε", "zeta": "ζ",
    "eta": "η", "theta": "θ", "vartheta": "ϑ", "iota": "ι", "kappa": "κ", "lambda": "λ", "mu": "μ", "nu": "ν",
    "xi": "ξ", "pi": "π", "rho": "ρ", "sigma": "σ", "varsigma": "ς", "tau": "τ", "upsilon": "υ", "phi": "φ",
    "varphi": "φ", "chi": "χ", "psi": "ψ", "omega": "ω", "Gamma": "Γ", "Delta": "Δ", "Theta": "Θ",
    "Lambda": "Λ", "Xi": "Ξ", "Pi": "Π", "Sigma": "Σ", "Phi": "Φ", "Psi": "Ψ", "Omega": "Ω", "ell": "ℓ",
}
_FUNCS = {"sin", "cos", "tan", "exp", "ln", "log", "arcsin", "arccos", "arctan", "sinh", "cosh", "tanh", "det",
          "min", "max", "sup", "inf", "lim", "tr", "rank", "diag", "Re", "Im", "sign", "arg"}
_OPS = {"cdot": "·", "times": "×", "le": "≤", "leq": "≤", "ge": "≥", "geq": "≥", "ne": "≠", "neq": "≠",
        "approx": "≈", "succ": "≻", "prec": "≺", "succeq": "⪰", "preceq": "⪯", "to": "→", "rightarrow": "→",
        "mapsto": "↦", "in": "∈", "pm": "±", "mp": "∓", "equiv": "≡", "sim": "∼", "otimes": "⊗", "Rightarrow": "⇒"}
_SYMBOLS = {"infty": "∞", "partial": "∂", "nabla": "∇", "int": "∫", "sum": "∑", "prod": "∏", "top": "⊤",
            "ldots": "…", "cdots": "⋯", "dots": "…", "forall": "∀", "exists": "∃", "emptyset": "∅",
            "mathbb{R}": "ℝ", "star": "⋆", "circ": "∘", "prime": "′"}
_SPACES = {",": "\u2009", ";": "\u2005", ":": "\u2005", "!": "", "quad": "\u2003", "qquad": "\u2003\u2003",
           " ": " "}
_ACCENTS = {"dot": "˙", "ddot": "¨", "hat": "ˆ", "bar": "¯", "tilde": "˜", "vec": "→"}
_DELIMS = {"(": "(", ")": ")", "[": "[", "]": "]", "|": "|", "\\{": "{", "\\}": "}", ".": "", "\\|": "‖",
           "\\langle": "⟨", "\\rangle": "⟩"}
_BINARY = {"+": "+", "-": "−", "=": "=", "<": "<", ">": ">"}

#: Space around binary operators and relations: a four-per-em space, which is a line-break opportunity.
_OP_SPACE = "\u2005"

_TOKEN = re.compile(r"\\[A-Za-z]+|\\.|[{}^_&]|\s+|[0-9]+(?:\.[0-9]+)?|.", re.S)


def _tokens(tex: str) -> list[str]:
    return _TOKEN.findall(tex)


class _Parser:
    def __init__(self, tex: str, *, solidus: bool = False):
        self.tex = tex
        self.toks = _tokens(tex)
        self.i = 0
        self.solidus = solidus

    def error(self, what: str) -> MathSyntaxError:
        return MathSyntaxError(f"math: {what} in {self.tex[:120]!r}")

    def peek(self) -> str | None:
        return self.toks[self.i] if self.i < len(self.toks) else None

    def take(self) -> str:
        if self.i >= len(self.toks):
            raise self.error("unexpected end")
        t = self.toks[self.i]
        self.i += 1
        return t

    def skip_space(self) -> None:
        while self.peek() is not None and self.peek().isspace():
            self.i += 1

    def group(self) -> str:
        """A braced group or a single token, rendered."""
        self.skip_space()
        t = self.peek()
        if t == "{":
            self.take()
            out = self.seq(until="}")
            self.take()
            return out
        return self.atom()

    def raw_group(self) -> str:
        """The text of a braced group (for ``\\text``, ``\\operatorname``, environment names)."""
        self.skip_space()
        if self.take() != "{":
            raise self.error("expected {")
        depth, out = 1, []
        while True:
            t = self.take()
            if t == "{":
                depth += 1
            elif t == "}":
                depth -= 1
                if depth == 0:
                    return "".join(out)
            out.append(t)

    def seq(self, until: str | None = None, stop: tuple[str, ...] = ()) -> str:
        out: list[str] = []
        while True:
            t = self.peek()
            if t is None:
                if until is not None:
                    raise self.error(f"missing {until}")
                break
            if t == until or t in stop:
                break
            if t == "}":
                raise self.error("unbalanced }")
            out.append(self.scripted())
        return "".join(out)

    def scripted(self) -> str:
        base = self.atom()
        sub = sup = None
        while True:
            if self._next_is_script():
                self.skip_space()
            t = self.peek()
            if t == "_" and sub is None:
                self.take()
                sub = self.group()
            elif t == "^" and sup is None:
                self.take()
                sup = self.group()
            else:
                break
        if sub is None and sup is None:
            return base
        if sub is not None and sup is not None:
            return (f'{base}<span class="m-subsup">{_script("span", sup, "m-sup")}'
                    f'{_script("span", sub, "m-sub")}</span>')
        if sub is not None:
            return f"{base}{_script('sub', sub)}"
        return f"{base}{_script('sup', sup)}"

    def _next_is_script(self) -> bool:
        j = self.i
        while j < len(self.toks) and self.toks[j].isspace():
            j += 1
        return j < len(self.toks) and self.toks[j] in ("_", "^")

    def atom(self) -> str:  # noqa: C901 - one branch per construct
        t = self.take()
        if t.isspace():
            return ""
        if t == "{":
            out = self.seq(until="}")
            self.take()
            return out
        if t in ("^", "_"):
            raise self.error(f"script {t!r} without a base")
        if t == "&" or t == "\\\\":
            raise self.error(f"{t!r} outside a matrix")
        if t[0].isdigit():
            return t  # upright by default (only <var> is italic)
        if t in _BINARY:
            # plain text between breakable spaces (U+2005): few boxes for the layout engine, and long
            # expressions wrap at their operators
            return f"{_OP_SPACE}{_BINARY[t]}{_OP_SPACE}"
        if t in "()[]|,;:!/'.*":
            return {"'": "′", "*": "∗"}.get(t, html.escape(t))
        if t.isalpha() and len(t) == 1:
            return f"<var>{t}</var>"
        if not t.startswith("\\"):
            return html.escape(t)
        name = t[1:]
        if name in _SPACES:
            return _SPACES[name]
        if name in ("{", "}"):
            return name
        if name in _GREEK:
            g = _GREEK[name]
            return f"<var>{g}</var>" if name[0].islower() else g
        if name in _FUNCS:
            return f"{name}\u202f"  # narrow no-break space: "sin (φ)" never splits
        if name in _OPS:
            return f"{_OP_SPACE}{_OPS[name]}{_OP_SPACE}"
        if name in _SYMBOLS:
            return _SYMBOLS[name]
        if name == "mathcal":
            return f'<span class="m-cal">{html.escape(self.raw_group())}</span>'
        if name == "mathbb":
            arg = self.raw_group()
            return {"R": "ℝ", "C": "ℂ", "N": "ℕ", "Z": "ℤ"}.get(arg, html.escape(arg))
        if name in ("frac", "dfrac", "tfrac"):
            num, den = self.group(), self.group()
            if self.solidus and "m-frac" not in num + den:
                # in-line fraction a/b (long expressions): text, no stacked box; a sum is bracketed, and so is a
                # product below the bar (a/(b c)); a product above it reads as usual (m r²/2 = (m r²)/2)
                if _OP_SPACE in num:
                    num = f"({num})"
                if _OP_SPACE in den or "\u2009" in den:
                    den = f"({den})"
                return f"{num}/{den}"
            return (f'<span class="m-frac"><span class="m-num">{num}</span>'
                    f'<span class="m-den">{den}</span></span>')
        if name == "sqrt":
            arg = self.group()
            return f'<span class="m-sqrt">√<span class="m-rad">{arg}</span></span>'
        if name in _ACCENTS:
            arg = self.group()
            # a positioned accent (combining characters are missing from the fonts for some letters, e.g. θ̇)
            return (f'<span class="m-acc"><span class="m-accent">{_ACCENTS[name]}</span>'
                    f'<span class="m-base">{arg}</span></span>')
        if name in ("mathbf", "boldsymbol", "bm"):
            return f'<b class="m-bf">{self.group()}</b>'
        if name in ("mathrm", "operatorname"):
            return f"{html.escape(self.raw_group())}\u202f"
        if name == "text":
            return f'<span class="m-text">{html.escape(self.raw_group())}</span>'
        if name == "left":
            d = self.delim()
            inner = self.seq(stop=("\\right",))
            if self.take() != "\\right":
                raise self.error("missing \\right")
            close = self.delim()
            if "m-frac" in inner or "m-mat" in inner:
                return f'<span class="m-fence m-tall">{d}</span>{inner}<span class="m-fence m-tall">{close}</span>'
            # a fence of text height is text: it joins its neighbours' text box (WeasyPrint's cost is per box)
            return f"{d}{inner}{close}"
        if name == "begin":
            return self.environment(self.raw_group())
        raise self.error(f"unsupported command \\{name}")

    def delim(self) -> str:
        self.skip_space()
        t = self.take()
        if t not in _DELIMS:
            raise self.error(f"unsupported delimiter {t!r}")
        return _DELIMS[t]

    def environment(self, env: str) -> str:
        fences = {"bmatrix": ("[", "]"), "pmatrix": ("(", ")"), "matrix": ("", ""), "vmatrix": ("|", "|"),
                  "cases": ("{", ""), "aligned": ("", "")}
        if env not in fences:
            raise self.error(f"unsupported environment {env!r}")
        rows: list[list[str]] = [[]]
        while True:
            cell = self.seq(stop=("&", "\\\\", "\\end"))
            rows[-1].append(cell)
            t = self.take()
            if t == "&":
                continue
            if t == "\\\\":
                rows.append([])
                continue
            if self.raw_group() != env:
                raise self.error(f"\\end does not match \\begin{{{env}}}")
            break
        if rows and rows[-1] == [""]:
            rows.pop()
        cls = "m-cases" if env == "cases" else ("m-aligned" if env == "aligned" else "m-mat")
        body = "".join("<span class=\"m-row\">" + "".join(f'<span class="m-cell">{c}</span>' for c in r)
                       + "</span>" for r in rows)
        left, right = fences[env]
        lf = f'<span class="m-fence m-tall m-big">{left}</span>' if left else ""
        rf = f'<span class="m-fence m-tall m-big">{right}</span>' if right else ""
        return f'{lf}<span class="{cls}">{body}</span>{rf}'


_ONE_VAR = re.compile(r"<var>([^<]*)</var>")
_SPACE_VAR = re.compile("(?<=>)([\u2009\u2005\u2003 ]+)<var>")


def _script(tag: str, body: str, cls: str = "") -> str:
    """A sub- or superscript; one italic identifier (``I_{yz}``) is the script itself, in italics (``m-i``): one
    box fewer for the layout engine than ``<sub><var>yz</var></sub>``."""
    m = _ONE_VAR.fullmatch(body.replace("</var><var>", ""))
    if m:
        return f'<{tag} class="{(cls + " m-i").strip()}">{m.group(1)}</{tag}>'
    return f'<{tag} class="{cls}">{body}</{tag}>' if cls else f"<{tag}>{body}</{tag}>"


#: LaTeX longer than this (characters) is typeset with in-line fractions ``a/b``: the symbolic entries of guide
#: 3.2.4 run to 2500 characters and wrap over many lines, where stacked fractions break the line spacing and
#: cost the PDF engine most of its layout time (one shrink-to-fit box each); displayed equations are shorter.
SOLIDUS_CHARS = 300


@lru_cache(maxsize=4096)
def _render(tex: str, solidus: bool = False) -> str:
    # adjacent italic letters share one <var> (I_{yz}: <sub><var>yz</var></sub>): fewer boxes to lay out
    # a space between two elements before a variable goes inside the variable: one text box fewer; then
    # adjacent italics share one <var> (d F_φ: <var>d F</var>)
    return _SPACE_VAR.sub(r"<var>\1", _Parser(tex, solidus=solidus).seq()).replace("</var><var>", "")


def math_html(tex: str, *, display: bool = False, label: str | None = None) -> Markup:
    """Typeset the LaTeX ``tex`` as HTML.

    Parameters
    ----------
    tex : str
        A LaTeX math expression (no ``$``), in the subset listed in the module docstring.
    display : bool
        A displayed (centred, block) equation instead of inline math.
    label : str, optional
        An equation label printed at the right of a displayed equation (e.g. ``"(20)"``).

    Returns
    -------
    Markup
        ``<span class="math">`` (inline) or ``<div class="math-display">`` HTML.

    Raises
    ------
    MathSyntaxError
        An unsupported construct (named in the message).
    """
    tex = tex.strip()
    body = _render(tex, len(tex) > SOLIDUS_CHARS and not display)
    if display:
        lab = f'<span class="math-label">{html.escape(label)}</span>' if label else ""
        return Markup(f'<div class="math-display"><span class="math">{body}</span>{lab}</div>')
    return Markup(f'<span class="math">{body}</span>')
