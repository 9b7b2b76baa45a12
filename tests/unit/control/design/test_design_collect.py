"""Collected LaTeX of the Twin Rotor's inertia entries (guide 3.2.4): expanded and factored the way a student
writes them, equal to CasADi's expression, and much shorter than the direct rendering."""

from __future__ import annotations

from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

from labsuite.control.design._collect import _canonical, collected_latex, collected_sx
from labsuite.control.design._latex import casadi_to_latex
from labsuite.control.design.structured import structured_linearization
from labsuite.models import get_plant
from labsuite.models import twin_rotor as tr
from labsuite.report.mathhtml import math_html


def _inertia(variant):
    model = get_plant("twin-rotor", variant=variant)
    ps = {q.name: ca.SX.sym(q.name) for q in model.parameters}
    phi = ca.SX.sym("phi")
    exprs = dict(tr.inertia_terms(phi, ps, model.variant)) | {"T_g": tr.gravity_torque(phi, ps, model.variant)}
    exprs |= {f"d{k}": ca.jacobian(v, phi) for k, v in list(exprs.items())}
    symbols = {q.name: (q.symbol or q.name) for q in model.parameters} | {"phi": r"\varphi"}
    return exprs, dict(ps) | {"phi": phi}, symbols


@pytest.mark.parametrize("variant", ["physical", "guide", {"local_inertia": "fixed"}])
def test_collected_equals_casadi_and_is_shorter(variant):
    exprs, variables, symbols = _inertia(variant)
    rng = np.random.default_rng(7)
    for name, e in exprs.items():
        rebuilt = collected_sx(e, variables)
        assert rebuilt is not None, name
        syms = ca.symvar(e) or [variables["phi"]]
        fn = ca.Function("f", [ca.vertcat(*syms)], [e, rebuilt])
        for _ in range(10):
            a, b = (float(v) for v in fn(rng.uniform(-2.0, 2.0, len(syms))))
            # an algebraic identity, evaluated in double precision: sums of ~30 terms of size <= ~100
            assert abs(a - b) <= 1e-12 * max(1.0, abs(a)), (name, a, b)
        text = collected_latex(e, symbols)
        direct = casadi_to_latex(e, symbols)
        assert len(text) <= len(direct), name
        math_html(text)  # renders (raises MathSyntaxError otherwise)
    if variant != "physical":
        return
    # the long ones (rotating local inertia) shrink the most: I_zz and dI_zx/dphi several times
    assert len(collected_latex(exprs["I_zz"], symbols)) < 0.4 * len(casadi_to_latex(exprs["I_zz"], symbols))
    assert len(collected_latex(exprs["dI_zx"], symbols)) < 0.25 * len(casadi_to_latex(exprs["dI_zx"], symbols))


def test_textbook_coefficients():
    """A uniform rod about its end contributes m L^2 / 3; the spherical shield's disk m r^2 / 2 (guide (34))."""
    exprs, _, symbols = _inertia("physical")
    p = _canonical(exprs["I_yy"])
    assert p[(("L_t", 2), ("m_t", 1))] == Fraction(1, 3)
    assert p[(("L_e", 2), ("m_e", 1))] == Fraction(1, 3)
    assert p[(("L_t", 2), ("m_tr", 1))] == 1  # the tail rotor: a point mass at L_t
    text = collected_latex(exprs["I_yy"], symbols)
    assert "m_t/3" in text and r"\cos" not in text  # I_yy does not depend on phi
    # sin^2 + cos^2 = 1: the rotating disk's m r^2/2 appears once, not in a cos^2 and a sin^2 term
    zz = _canonical(exprs["I_zz"])
    assert not any(dict(m).get(("cos", "phi")) and dict(m).get("r_ts") for m in zz)


def test_common_factors_pulled_out():
    x, y, z = (ca.SX.sym(n) for n in "xyz")
    e = 2 * x * y * ca.cos(z) + 2 * x * ca.sin(z) * (y + 1) / 4
    text = collected_latex(e, {})
    assert text.startswith("x")  # x is common to every term
    assert collected_latex(x * ca.cos(z) ** 2 + x * ca.sin(z) ** 2, {}) == "x"
    assert collected_latex(x - x, {}) == "0"
    # a division by a monomial is a negative exponent, written as a fraction
    assert collected_latex(x * y / z, {}) == r"\frac{x \, y}{z}"


@pytest.mark.parametrize("expr", ["div_sum", "irrational", "sin_of_sum", "exp"])
def test_outside_the_class_returns_none(expr):
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    e = {"div_sum": x / (x + y), "irrational": 0.1234567891 * x, "sin_of_sum": ca.sin(x + y),
         "exp": ca.exp(x)}[expr]
    assert collected_latex(e, {}) is None
    assert collected_sx(e, {"x": x, "y": y}) is None


def test_structured_uses_the_collected_form():
    sl = structured_linearization(get_plant("twin-rotor"), {"phi0_rad": 0.2})
    by = {q.name: q for q in sl.intermediates}
    # I_zz is written collected (shorter than CasADi's product form by a factor > 3) and still typesets
    assert "m_t/3" in by["I_zz"].expr_latex and len(by["I_zz"].expr_latex) < 400
    assert r"\cos^{2}" in by["I_zz"].expr_latex
    for q in sl.intermediates:
        math_html(q.expr_latex)
    # the raw CasADi text (results.json) is unchanged: the collected form is only how it is printed
    assert "@1=" in by["I_zz"].expr
