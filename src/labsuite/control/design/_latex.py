"""CasADi SX scalar expression -> LaTeX (for the report's symbolic linearization)."""

from __future__ import annotations

from collections.abc import Mapping

import casadi as ca

# Precedence: higher binds tighter.
_ADD, _MUL, _POW, _ATOM = 1, 2, 3, 4

_FUNCS = {ca.OP_SIN: r"\sin", ca.OP_COS: r"\cos", ca.OP_TAN: r"\tan", ca.OP_EXP: r"\exp", ca.OP_LOG: r"\ln",
          ca.OP_ASIN: r"\arcsin", ca.OP_ACOS: r"\arccos", ca.OP_ATAN: r"\arctan", ca.OP_SINH: r"\sinh",
          ca.OP_COSH: r"\cosh", ca.OP_TANH: r"\tanh", ca.OP_SIGN: r"\operatorname{sign}",
          ca.OP_FLOOR: r"\operatorname{floor}", ca.OP_CEIL: r"\operatorname{ceil}"}


def _num(v: float) -> str:
    if float(v).is_integer() and abs(v) < 1e6:
        return str(int(v))
    text = f"{v:.6g}"
    if "e" in text:
        mant, exp = text.split("e")
        return rf"{mant} \cdot 10^{{{int(exp)}}}"
    return text


def _paren(text: str, prec: int, need: int) -> str:
    return rf"\left({text}\right)" if prec < need else text


def _to_latex(e: ca.SX, symbols: Mapping[str, str], depth: int) -> tuple[str, int]:
    if depth > 400:
        return r"\ldots", _ATOM
    if e.is_constant():
        v = float(e)
        return _num(v), (_ATOM if v >= 0 else _ADD)
    if e.is_symbolic():
        name = e.name()
        return symbols.get(name, name), _ATOM
    op = e.op()
    args = [_to_latex(e.dep(i), symbols, depth + 1) for i in range(e.n_dep())]
    if op == ca.OP_ADD:
        a, b = args
        if b[0].startswith("-"):
            return f"{a[0]} {b[0]}", _ADD
        return f"{a[0]} + {b[0]}", _ADD
    if op == ca.OP_SUB:
        a, b = args
        return f"{a[0]} - {_paren(b[0], b[1], _MUL)}", _ADD
    if op == ca.OP_MUL:
        a, b = args
        return rf"{_paren(a[0], a[1], _MUL)} \, {_paren(b[0], b[1], _MUL)}", _MUL
    if op == ca.OP_DIV:
        a, b = args
        return rf"\frac{{{a[0]}}}{{{b[0]}}}", _ATOM
    if op == ca.OP_NEG:
        a = args[0]
        return f"-{_paren(a[0], a[1], _MUL)}", _ADD
    if op == ca.OP_SQ:
        a = args[0]
        return f"{{{_paren(a[0], a[1], _ATOM)}}}^2", _POW
    if op == ca.OP_TWICE:
        a = args[0]
        return rf"2 \, {_paren(a[0], a[1], _MUL)}", _MUL
    if op in (ca.OP_POW, ca.OP_CONSTPOW):
        a, b = args
        return f"{{{_paren(a[0], a[1], _ATOM)}}}^{{{b[0]}}}", _POW
    if op == ca.OP_SQRT:
        return rf"\sqrt{{{args[0][0]}}}", _ATOM
    if op == ca.OP_FABS:
        return rf"\left|{args[0][0]}\right|", _ATOM
    if op == ca.OP_INV:
        return rf"\frac{{1}}{{{args[0][0]}}}", _ATOM
    if op in _FUNCS:
        return rf"{_FUNCS[op]}\left({args[0][0]}\right)", _ATOM
    if op == ca.OP_ATAN2:
        return rf"\operatorname{{atan2}}\left({args[0][0]}, {args[1][0]}\right)", _ATOM
    # Anything else: CasADi's own text.
    return rf"\operatorname{{{str(e)}}}", _ATOM


def casadi_to_latex(expr: ca.SX, symbols: Mapping[str, str] | None = None) -> str:
    """Convert a scalar SX expression to LaTeX.

    Parameters
    ----------
    expr : casadi.SX
        A 1x1 expression.
    symbols : mapping, optional
        Variable name -> LaTeX symbol (e.g. ``{"K_phi": r"K_\\phi"}``).

    Returns
    -------
    str
    """
    return _to_latex(expr, symbols or {}, 0)[0]
