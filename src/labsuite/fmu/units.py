"""SI unit strings of the models -> FMI ``UnitDefinitions`` base-unit exponents.

Unit strings are written as in the models: factors joined by ``.``, one optional ``/`` and
integer powers appended to a symbol (``"N.m.s/rad"``, ``"kg.m2"``, ``"N.s2/rad2"``, ``"1"``).
"""

from __future__ import annotations

import re

from labsuite.errors import BuildError

__all__ = ["BASE_UNITS", "base_unit_exponents"]

#: FMI base units in the order of the ``BaseUnit`` attributes.
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

# Derived SI units as base-unit exponents.
_SYMBOLS: dict[str, dict[str, int]] = {
    "kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "K": {"K": 1}, "mol": {"mol": 1},
    "cd": {"cd": 1}, "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
    "Hz": {"s": -1},
}
_FACTOR = re.compile(r"^([A-Za-z]+)(-?\d+)?$")


def base_unit_exponents(unit: str) -> dict[str, int]:
    """Return the non-zero base-unit exponents of ``unit``.

    Parameters
    ----------
    unit : str
        Unit string, e.g. ``"N.m.s/rad"``; ``"1"`` or ``""`` is dimensionless.

    Returns
    -------
    dict of str to int
        Exponent per base unit (``{"kg": 1, "m": 2, "s": -1, "rad": -1}``), in :data:`BASE_UNITS` order.

    Raises
    ------
    BuildError
        If a factor is not a known SI symbol.
    """
    out = dict.fromkeys(BASE_UNITS, 0)
    if unit in ("", "1"):
        return {}
    num, _, den = unit.partition("/")
    for sign, part in ((1, num), (-1, den)):
        if not part:
            continue
        for factor in part.split("."):
            if factor == "1":
                continue
            match = _FACTOR.match(factor)
            if not match or match.group(1) not in _SYMBOLS:
                raise BuildError(f"unit '{unit}': unknown factor '{factor}' (known: {', '.join(_SYMBOLS)})")
            power = int(match.group(2) or 1) * sign
            for base, exp in _SYMBOLS[match.group(1)].items():
                out[base] += exp * power
    return {k: v for k, v in out.items() if v}
