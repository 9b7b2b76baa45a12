"""Typeset mathematics (report/mathhtml.py): constructs, errors, and every equation the report shows."""

from __future__ import annotations

import re

import pytest

from labsuite.report.mathhtml import MathSyntaxError, math_html

TAGS = re.compile(r"<[^>]+>")


def text_of(markup) -> str:
    return TAGS.sub("", str(markup))


@pytest.mark.parametrize(("tex", "has"), [
    (r"\frac{a}{b}", ['class="m-frac"', '<span class="m-num"><var>a</var></span>']),
    (r"x_{1}^{2}", ['class="m-subsup"']),
    (r"I_{yz}", ['<sub class="m-i">yz</sub>']),
    (r"\sin\left(\varphi\right)", ["sin\u202f", "φ"]),
    (r"\dot\theta", ['class="m-accent">˙</span><span class="m-base"><var>θ</var>']),
    (r"\begin{bmatrix} 1 & 0 \\ 0 & 1 \end{bmatrix}", ['class="m-mat"', 'class="m-row"']),
    (r"a - b \le c", ["−", "≤"]),
    (r"\mathcal{M} \prec 0", ['class="m-cal">M<', "≺"]),
])
def test_constructs_render_as_html(tex, has):
    out = str(math_html(tex))
    for h in has:
        assert h in out, (tex, out)
    assert "\\" not in out  # never LaTeX source


@pytest.mark.parametrize("tex", [r"\unknowncommand{x}", r"\frac{a}{b", r"\begin{foo} x \end{foo}", "a}"])
def test_unsupported_constructs_are_named(tex):
    with pytest.raises(MathSyntaxError, match="math:"):
        math_html(tex)


def test_display_equations_carry_their_label():
    out = str(math_html("J = 1", display=True, label="(20)"))
    assert out.startswith('<div class="math-display">') and '<span class="math-label">(20)</span>' in out


def test_every_report_equation_renders():
    from labsuite.report.equations import EQUATIONS

    for block, eqs in EQUATIONS.items():
        for name, tex, _ in eqs:
            out = str(math_html(tex, display=True))
            assert "\\" not in text_of(out), (block, name)


def test_every_symbolic_entry_of_the_structured_linearization_renders():
    """The LaTeX of the one CasADi converter (control/design/_latex.py) is inside the supported subset."""
    from labsuite.control.design.structured import structured_linearization
    from labsuite.models.registry import get_plant

    sl = structured_linearization(get_plant("twin-rotor"), {"phi0_rad": 0.0, "theta0_rad": 0.0})
    texts = [q.latex for q in sl.intermediates] + [q.expr_latex for q in sl.intermediates]
    texts += [t for k in ("A", "B") for t in sl.latex[k].values()]
    texts += [t for k in ("A", "B") for t in sl.latex_op[k].values()]
    assert len(texts) > 40
    for tex in texts:
        out = text_of(math_html(tex))
        assert "\\" not in out and "{" not in out, tex[:80]
