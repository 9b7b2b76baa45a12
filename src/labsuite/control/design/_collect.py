"""Collected (expanded, like terms combined, common factors pulled out) LaTeX of polynomial CasADi expressions.

CasADi keeps an expression as it was built: the Twin Rotor's inertia entries come out of ``R(phi) diag(...) R(phi)^T``
and ``m (|r|^2 I - r r^T)`` as products such as ``cos(phi)*(m_ts*sq(r_ts)/2)*cos(phi) + sin(phi)*(...)*sin(phi)``,
and their derivatives twice as long. The report's symbolic linearization (guide 3.2.4) wants them the way a
student writes them: ``I_zz = (m_tr + m_ts + m_t/3 + ...) L_t^2 cos^2(phi) + ... + m_ts r_ts^2/2 + ...``.

:func:`collected_latex` brings an expression to a canonical polynomial (rational coefficients; monomials in the
symbols and in ``sin``/``cos``/``|.|`` of a symbol, which are treated as atoms; a division by a monomial gives
negative exponents), combines like terms, applies
``sin^2 x + cos^2 x = 1`` where a coefficient multiplies both, and prints it grouped by the trigonometric factor,
each group's coefficient factored greedily by its most frequent variable. It returns ``None`` (the caller keeps
its direct rendering) for anything outside that class (a division by a symbol, a constant that is not a small
rational, an unsupported operation), and the caller checks the result numerically against the original
expression (``structured._checked_collected``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from fractions import Fraction

import casadi as ca

__all__ = ["collected", "collected_latex", "collected_sx"]

#: A monomial: sorted ((atom, exponent), ...); an atom is a symbol name or ("sin"|"cos"|"fabs", symbol name).
Monomial = tuple
Poly = dict  # Monomial -> Fraction

_TRIG = {ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_FABS: "fabs"}
_MAX_TERMS = 400


class _NotPolynomial(Exception):
    pass


def _rational(v: float) -> Fraction:
    f = Fraction(v).limit_denominator(10_000)
    if float(f) != v:
        raise _NotPolynomial(f"constant {v!r} is not a small rational")
    return f


def _mono_mul(a: Monomial, b: Monomial) -> Monomial:
    d = dict(a)
    for k, e in b:
        d[k] = d.get(k, 0) + e
    return tuple(sorted(((k, e) for k, e in d.items() if e), key=_atom_key))


def _atom_key(item) -> tuple:
    k = item[0]
    return (1, k[0], k[1]) if isinstance(k, tuple) else (0, k, "")


def _add(a: Poly, b: Poly, sign: int = 1) -> Poly:
    out = dict(a)
    for m, c in b.items():
        v = out.get(m, Fraction(0)) + sign * c
        if v:
            out[m] = v
        else:
            out.pop(m, None)
    return out


def _mul(a: Poly, b: Poly) -> Poly:
    out: Poly = {}
    for ma, ca_ in a.items():
        for mb, cb in b.items():
            m = _mono_mul(ma, mb)
            v = out.get(m, Fraction(0)) + ca_ * cb
            if v:
                out[m] = v
            else:
                out.pop(m, None)
    if len(out) > _MAX_TERMS:
        raise _NotPolynomial("too many terms")
    return out


def _scale(a: Poly, c: Fraction) -> Poly:
    return {m: v * c for m, v in a.items()} if c else {}


def _poly(e: ca.SX, memo: dict) -> Poly:
    key = e.element_hash()
    if key in memo:
        return memo[key]
    if e.is_constant():
        v = float(e)
        out = {(): _rational(v)} if v else {}
    elif e.is_symbolic():
        out = {((e.name(), 1),): Fraction(1)}
    else:
        op = e.op()
        if op in _TRIG:
            arg = e.dep(0)
            if not arg.is_symbolic():
                raise _NotPolynomial(f"{_TRIG[op]} of an expression")
            out = {(((_TRIG[op], arg.name()), 1),): Fraction(1)}
        else:
            args = [_poly(e.dep(i), memo) for i in range(e.n_dep())]
            if op == ca.OP_ADD:
                out = _add(args[0], args[1])
            elif op == ca.OP_SUB:
                out = _add(args[0], args[1], -1)
            elif op == ca.OP_MUL:
                out = _mul(args[0], args[1])
            elif op == ca.OP_NEG:
                out = _scale(args[0], Fraction(-1))
            elif op == ca.OP_TWICE:
                out = _scale(args[0], Fraction(2))
            elif op == ca.OP_SQ:
                out = _mul(args[0], args[0])
            elif op == ca.OP_DIV:
                den = args[1]
                if len(den) != 1:
                    raise _NotPolynomial("division by a sum")
                (dm, dc), = den.items()
                if any(isinstance(a, tuple) for a, _ in dm):
                    raise _NotPolynomial("division by a function")
                out = _mul(args[0], {tuple((a, -e) for a, e in dm): 1 / dc})  # Laurent monomial
            elif op == ca.OP_CONSTPOW:
                n = float(e.dep(1))
                if not n.is_integer() or not 0 <= n <= 8:
                    raise _NotPolynomial(f"power {n}")
                out = {(): Fraction(1)}
                for _ in range(int(n)):
                    out = _mul(out, args[0])
            else:
                raise _NotPolynomial(f"operation {op}")
    memo[key] = out
    return out


def _pythagoras(p: Poly) -> Poly:
    """``c x (sin^2 + cos^2) -> c x`` wherever a term in ``cos^2`` has its twin in ``sin^2`` (same rest)."""
    p = dict(p)
    changed = True
    while changed:
        changed = False
        for m, c in list(p.items()):
            d = dict(m)
            for k, e in d.items():
                if isinstance(k, tuple) and k[0] == "cos" and e >= 2:
                    s = ("sin", k[1])
                    twin = dict(d)
                    twin[k] = e - 2
                    twin[s] = twin.get(s, 0) + 2
                    tm = tuple(sorted(((a, b) for a, b in twin.items() if b), key=_atom_key))
                    if p.get(tm) == c and m in p:
                        rest = dict(d)
                        rest[k] = e - 2
                        rm = tuple(sorted(((a, b) for a, b in rest.items() if b), key=_atom_key))
                        del p[m]
                        del p[tm]
                        p = _add(p, {rm: c})
                        changed = True
                        break
            if changed:
                break
    return p


def _atom_tex(atom, symbols: Mapping[str, str]) -> str:
    if isinstance(atom, tuple):
        fn, arg = atom
        a = symbols.get(arg, arg)
        return rf"\left|{a}\right|" if fn == "fabs" else rf"\{fn}{a}"
    return symbols.get(atom, atom)


def _power_tex(atom, e: int, symbols: Mapping[str, str]) -> str:
    t = _atom_tex(atom, symbols)
    if e == 1:
        return t
    if isinstance(atom, tuple) and atom[0] != "fabs":  # \cos^2\varphi
        return rf"\{atom[0]}^{{{e}}}{symbols.get(atom[1], atom[1])}"
    return f"{{{t}}}^{{{e}}}"


def _mono_tex(m: Monomial, symbols: Mapping[str, str]) -> str:
    # the way a monomial is written: lower powers and lower-case names first (m_b L_b^2, not L_b^2 m_b)
    plain = sorted(((a, e) for a, e in m if not isinstance(a, tuple)), key=lambda ae: (ae[1], ae[0][:1].isupper(),
                                                                                       ae[0]))
    trig = [(a, e) for a, e in m if isinstance(a, tuple)]
    # a symbol that is itself a fraction (dF/dw) stays outside the bar: a/det J dF/dw, not (a dF/dw)/det J
    outside = [(a, e) for a, e in plain if e > 0 and _atom_tex(a, symbols).startswith("\\frac")]
    num = r" \, ".join(_power_tex(a, e, symbols) for a, e in (*plain, *trig) if e > 0 and (a, e) not in outside)
    den = r" \, ".join(_power_tex(a, -e, symbols) for a, e in plain if e < 0)
    if not den:
        return r" \, ".join(t for t in (num, *(_power_tex(a, e, symbols) for a, e in outside)) if t)
    frac = rf"\frac{{{num or 1}}}{{{den}}}"
    return r" \, ".join((frac, *(_power_tex(a, e, symbols) for a, e in outside)))


def _divide(m: Monomial, by: Monomial) -> Monomial:
    d = dict(m)
    for k, e in by:
        d[k] -= e
    return tuple(sorted(((k, e) for k, e in d.items() if e), key=_atom_key))


def _common(p: Poly) -> Monomial:
    """The largest monomial dividing every term of ``p``."""
    terms = list(p)
    common = dict(terms[0])
    for m in terms[1:]:
        d = dict(m)
        common = {k: min(e, d[k]) for k, e in common.items() if k in d}
    return tuple(sorted(((k, e) for k, e in common.items() if e), key=_atom_key))


def _term_tex(m: Monomial, c: Fraction, symbols: Mapping[str, str]) -> str:
    """One signed term (``"a"``, ``"-b"``; :func:`_join` writes the operators between terms)."""
    body = _mono_tex(m, symbols)
    mag = abs(c)
    num, den = mag.numerator, mag.denominator
    if not body:
        text = str(num) if den == 1 else f"{num}/{den}"
    else:
        text = (body if num == 1 else f"{num} \\, {body}") + ("" if den == 1 else f"/{den}")
    return f"-{text}" if c < 0 else text


def _join(parts: list[str], *, reorder: bool = True) -> str:
    """Signed parts (``"a"``, ``"-b"``) as a sum; ``reorder``: positive ones first (``a - b``, not ``-b + a``)."""
    if reorder:
        parts = sorted(parts, key=lambda t: t.startswith("-"))  # stable
    out = parts[0]
    for t in parts[1:]:
        out += f" - {t[1:]}" if t.startswith("-") else f" + {t}"
    return out


def _sum_parts(p: Poly, symbols: Mapping[str, str], depth: int) -> list[str]:
    items = sorted(p.items(), key=lambda mc: (-len(mc[0]), [str(a) for a, _ in mc[0]]))
    count: dict = {}
    for m, _ in items:
        for a, _e in m:
            if not isinstance(a, tuple):
                count[a] = count.get(a, 0) + 1
    best = max(sorted(count, key=str), key=lambda a: count[a], default=None)
    if len(items) <= 1 or depth > 6 or best is None or count[best] < 2:
        return [_term_tex(m, c, symbols) for m, c in items]
    with_ = {m: c for m, c in p.items() if any(a == best for a, _ in m)}
    rest = {m: c for m, c in p.items() if m not in with_}
    e = min(dict(m)[best] for m in with_)
    factor = ((best, e),)
    inner = {_divide(m, factor): c for m, c in with_.items()}
    head = _factored_tex(factor, inner, symbols, depth + 1)
    return [head, *(_sum_parts(rest, symbols, depth + 1) if rest else [])]


def _sum_tex(p: Poly, symbols: Mapping[str, str], depth: int = 0) -> str:
    """``p`` as a sum, greedily factored: the variable in most terms (at least two) is pulled out of them."""
    return _join(_sum_parts(p, symbols, depth))


def _content(inner: Poly) -> tuple[Poly, bool, int]:
    """``inner`` = sign * k * result, with k the integer common to every coefficient's numerator."""
    neg = all(c < 0 for c in inner.values())
    k = 0
    for c in inner.values():
        k = math.gcd(k, abs(c.numerator))
    k = max(k, 1)
    return _scale(inner, Fraction(-1 if neg else 1, k)), neg, k


def _factored_tex(factor: Monomial, inner: Poly, symbols: Mapping[str, str], depth: int) -> str:
    """``factor * inner``: ``inner`` in parentheses when it has several terms, its sign pulled out."""
    if len(inner) == 1:
        (m, c), = inner.items()
        return _term_tex(_mono_mul(m, factor), c, symbols)
    inner, neg, k = _content(inner)
    f = _mono_tex(factor, symbols)
    if k > 1:
        f = f"{k} \\, {f}" if f else str(k)
    body = rf"\left({_sum_tex(inner, symbols, depth)}\right)"
    body = f"{f} {body}" if f else body
    return f"-{body}" if neg else body


def _group_tex(p: Poly, symbols: Mapping[str, str]) -> str:
    """Terms grouped by their trigonometric/absolute-value factor (constant group first)."""
    groups: dict[Monomial, Poly] = {}
    for m, c in p.items():
        trig = tuple((a, e) for a, e in m if isinstance(a, tuple))
        rest = tuple((a, e) for a, e in m if not isinstance(a, tuple))
        groups.setdefault(trig, {})[rest] = c
    parts: list[str] = []
    for trig in sorted(groups, key=lambda t: (len(t), [(a, -e) for a, e in t])):
        g = groups[trig]
        common = _common(g)
        inner = {_divide(m, common): c for m, c in g.items()}
        # the trigonometric factor after the coefficient: (m_tr + m_ts) L_t^2 \cos^2\varphi
        if len(inner) == 1:
            (m, c), = inner.items()
            text = _term_tex(_mono_mul(_mono_mul(m, common), trig), c, symbols)
        elif not common and not trig:  # the constant group: a plain sum
            text = _sum_tex(inner, symbols)
        else:
            inner, neg, k = _content(inner)
            text = rf"\left({_sum_tex(inner, symbols)}\right)"
            if k > 1:
                text = f"{k} \\, {text}"
            tail = _mono_tex(_mono_mul(common, trig), symbols)
            text = ("-" if neg else "") + text + (rf" \, {tail}" if tail else "")
        parts.append(text)
    return _join(parts, reorder=False)


def _canonical(expr: ca.SX) -> Poly | None:
    try:
        return _pythagoras(_poly(expr, {}))
    except (_NotPolynomial, RecursionError):  # outside the class, or nested too deep to walk: the direct form
        return None


def collected(expr: ca.SX, symbols: Mapping[str, str], variables: Mapping[str, ca.SX]) -> tuple[str, ca.SX] | None:
    """:func:`collected_latex` and :func:`collected_sx` of ``expr`` from one canonical form, or None."""
    p = _canonical(expr)
    return None if p is None else (_latex_of(p, symbols), _sx_of(p, variables))


def collected_sx(expr: ca.SX, variables: Mapping[str, ca.SX]) -> ca.SX | None:
    """The canonical polynomial of ``expr`` rebuilt as an SX in ``variables`` (for the numeric check), or None."""
    p = _canonical(expr)
    return None if p is None else _sx_of(p, variables)


def _sx_of(p: Poly, variables: Mapping[str, ca.SX]) -> ca.SX:
    fns = {"sin": ca.sin, "cos": ca.cos, "fabs": ca.fabs}
    total = ca.SX(0)
    for m, c in p.items():
        t = ca.SX(float(c))
        for a, e in m:
            base = fns[a[0]](variables[a[1]]) if isinstance(a, tuple) else variables[a]
            t = t * base**e
        total = total + t
    return total


def collected_latex(expr: ca.SX, symbols: Mapping[str, str] | None = None) -> str | None:
    """LaTeX of ``expr`` expanded, collected and factored (see the module docstring), or None.

    Parameters
    ----------
    expr : casadi.SX
        A 1x1 expression.
    symbols : mapping, optional
        Variable name -> LaTeX symbol.

    Returns
    -------
    str or None
        None when ``expr`` is not a polynomial in its symbols and their sines, cosines and absolute values
        with small rational coefficients.
    """
    p = _canonical(expr)
    return None if p is None else _latex_of(p, symbols or {})


def _latex_of(p: Poly, symbols: Mapping[str, str]) -> str:
    return _poly_tex(p, symbols) if p else "0"


def _poly_tex(p: Poly, symbols: Mapping[str, str]) -> str:
    common = _common(p)
    below = tuple((a, e) for a, e in common if not isinstance(a, tuple) and e < 0)
    if below:  # a denominator common to every term (1/det J): one fraction bar over the whole numerator
        num = {_divide(m, below): c for m, c in p.items()}
        neg = all(c < 0 for c in num.values())
        if neg:
            num = _scale(num, Fraction(-1))
        den = _mono_tex(tuple((a, -e) for a, e in below), symbols)
        # a common factor that is itself a fraction (dF/dw) stays outside the bar
        outside = tuple((a, e) for a, e in _common(num)
                        if not isinstance(a, tuple) and e > 0 and _atom_tex(a, symbols).startswith("\\frac"))
        num = {_divide(m, outside): c for m, c in num.items()}
        text = rf"\frac{{{_poly_tex(num, symbols)}}}{{{den}}}"
        if outside:
            text += rf" \, {_mono_tex(outside, symbols)}"
        return f"-{text}" if neg else text
    common_plain = tuple((a, e) for a, e in common if not isinstance(a, tuple))
    inner = {_divide(m, common_plain): c for m, c in p.items()}
    if common_plain and len({tuple(a for a, _ in m if isinstance(a, tuple)) for m in inner}) > 1:
        # a factor common to every group (g of T_g, d of I_yz): pulled in front of them all
        neg = all(c < 0 for c in inner.values())
        if neg:
            inner = _scale(inner, Fraction(-1))
        text = rf"{_mono_tex(common_plain, symbols)} \left({_group_tex(inner, symbols)}\right)"
        return f"-{text}" if neg else text
    return _group_tex(p, symbols)
