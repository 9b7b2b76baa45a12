"""Message catalogs: the only place the report's language lives.

A catalog is a flat TOML file ``templates/catalogs/<lang>.toml`` mapping message keys (``"lqr.J_change_R"``)
to Python format strings (``"Raising R by {factor:g} changes J by {pct:+.1f} %."``). Experiments emit keys
plus parameters (:class:`labsuite.experiments.results.Finding`, caption keys, title keys); the report
looks them up here. A missing key (or a string whose parameters do not fit) renders visibly as the key
itself and logs a warning, so an incomplete catalog is noticed but never breaks a report.
"""

from __future__ import annotations

import logging
import string
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from markupsafe import Markup, escape

from labsuite.errors import InputError, suggest

__all__ = ["LANGUAGES", "Catalog", "MessageFormatter", "load_catalog", "catalog_dir", "format_fields"]

log = logging.getLogger(__name__)

#: Languages with a complete catalog.
LANGUAGES = ("es", "en")


def catalog_dir() -> Path:
    """Directory of the shipped catalogs (package data)."""
    return Path(__file__).resolve().parent / "templates" / "catalogs"


class MessageFormatter(string.Formatter):
    """``str.format`` for report messages, tolerant of the values experiments emit.

    * ``None`` (NaN in JSON) -> an em dash, whatever the format spec;
    * booleans -> the catalog's ``word.yes`` / ``word.no``, or, with a choice spec ``{flag:?text if true|text
      if false}``, one of the two texts (so a sentence can read "with the sweep" / "without the sweep"
      instead of "sweep: yes"); the false text may be empty, and ``None`` selects neither (an em dash) unless
      a third text is given, ``{x:?if true|if false|if None}``; the texts may hold nested fields, e.g.
      ``{t_s:?{t_s:.3g} s|0 s|not reached}``;
    * a plural spec ``{n:#singular|plural}`` prints the count and the word that agrees with it:
      ``{n:#modo no controlable|modos no controlables}`` -> "1 modo no controlable", "0 modos no controlables";
    * a spec ``@prefix`` translates a label through the catalog: ``{gains:@heli.gains}`` with ``"paper"``
      prints the message ``heli.gains.paper`` (the label itself when that key is absent); on a list every
      element is translated (joined by ``", "``), on a mapping every value list, as ``"key (a, b); ..."``;
    * lists and tuples -> elements formatted with the spec and joined by ``", "``;
    * mappings -> ``"key = value"`` pairs (the spec applies to the values);
    * a spec ending in ``j`` formats a complex number (``complex``, ``[re, im]`` or ``{"re", "im"}``) as
      ``a ± bj`` with the rest of the spec applied to both parts, e.g. ``{eig:.3gj}``;
    * a minus sign is printed as U+2212 (typographic minus).
    """

    def __init__(self, yes: str = "yes", no: str = "no", *, messages: Mapping[str, str] | None = None):
        super().__init__()
        self.yes, self.no = yes, no
        self.messages = messages or {}

    def format_field(self, value: Any, format_spec: str) -> str:
        if format_spec.startswith("?"):
            if_true, _, rest = format_spec[1:].partition("|")
            if_false, bar, if_none = rest.partition("|")
            if value is None:
                return if_none if bar else "—"
            return if_true if value else if_false
        if format_spec.startswith("#"):
            one, _, many = format_spec[1:].partition("|")
            if value is None or isinstance(value, bool) or not isinstance(value, int | float):
                return f"— {many}"
            n = int(value) if float(value).is_integer() else value
            return f"{self._num(n, 'd' if isinstance(n, int) else 'g')} {one if n == 1 else many}"
        if format_spec.startswith("@"):
            if value is None:
                return "—"
            if isinstance(value, Mapping):  # {"Q × 0.3": ["regulates", "fast"]} -> "Q × 0.3 (regula, rápido)"
                return "; ".join(f"{k} ({self.format_field(v, format_spec)})" for k, v in value.items())
            if isinstance(value, list | tuple):
                return ", ".join(self.format_field(v, format_spec) for v in value)
            return self.messages.get(f"{format_spec[1:]}.{value}", str(value))
        if format_spec.endswith("j"):
            z = _as_complex(value)
            if z is not None:
                spec = format_spec[:-1] or "g"
                sign = "−" if z.imag < 0 else "+"
                return f"{self._num(z.real, spec)} {sign} {self._num(abs(z.imag), spec)}j"
            format_spec = format_spec[:-1]
        if value is None:
            return "—"
        if isinstance(value, bool):
            return self.yes if value else self.no
        if isinstance(value, Mapping):
            return ", ".join(f"{k} = {self.format_field(v, format_spec)}" for k, v in value.items())
        if isinstance(value, list | tuple):
            return ", ".join(self.format_field(v, format_spec) for v in value)
        if isinstance(value, int | float):
            return self._num(value, format_spec)
        return super().format_field(value, format_spec)

    @staticmethod
    def _num(value: float, spec: str) -> str:
        if isinstance(value, float) and value != value:  # NaN
            return "—"
        return format(value, spec).replace("-", "−")


def _as_complex(value: Any) -> complex | None:
    if isinstance(value, complex):
        return value
    if isinstance(value, Mapping) and set(value) == {"re", "im"}:
        return complex(value["re"] or 0.0, value["im"] or 0.0)
    if isinstance(value, list | tuple) and len(value) == 2 and all(isinstance(v, int | float) for v in value):
        return complex(value[0], value[1])
    return None


def format_fields(text: str) -> set[str]:
    """Names of the replacement fields of a format string (``"{pct:.1f} of {n}"`` -> ``{"pct", "n"}``)."""
    names = set()
    for _, name, spec, _ in string.Formatter().parse(text):
        if name:
            names.add(name.split(".")[0].split("[")[0])
        if spec and "{" in spec:
            names |= format_fields(spec)  # fields nested in a choice text ({flag:?... {x:.3g} ...|...})
    return names


@dataclass
class Catalog:
    """One language's messages.

    Parameters
    ----------
    lang : str
        Language code (``"es"``, ``"en"``).
    messages : mapping of str to str
        Message key -> format string.
    missing : set of str
        Keys requested but absent (filled while rendering; reported in the log and results.json).
    """

    lang: str
    messages: Mapping[str, str]
    missing: set[str] = field(default_factory=set)

    def has(self, key: str) -> bool:
        """Whether ``key`` is in the catalog."""
        return key in self.messages

    def raw(self, key: str, default: str | None = None) -> str:
        """The unformatted message of ``key`` (``default`` or the key itself when absent, with a warning)."""
        if key in self.messages:
            return self.messages[key]
        if default is not None:
            return default
        self._missing(key)
        return key

    def text(self, key: str, params: Mapping[str, Any] | None = None, *, default: str | None = None) -> str:
        """Plain-text message ``key`` formatted with ``params``.

        Parameters
        ----------
        key : str
            Message key.
        params : mapping, optional
            Format parameters.
        default : str, optional
            Text used (without a warning) when the key is absent; without it a missing key returns the
            key itself and logs a warning.

        Returns
        -------
        str
            The formatted message, or the key (plus its parameters) when it cannot be formatted.
        """
        params = dict(params or {})
        if key not in self.messages:
            if default is not None:
                return default.format(**params) if params else default
            self._missing(key)
            return key + (f" {params}" if params else "")
        template = self.messages[key]
        try:
            return MessageFormatter(self.messages.get("word.yes", "yes"), self.messages.get("word.no", "no"),
                                    messages=self.messages).vformat(template, (), params)
        except (KeyError, IndexError, ValueError, TypeError) as exc:
            log.warning("catalog %s: message %r does not fit its parameters %r: %s", self.lang, key, params, exc)
            self.missing.add(key)
            return key + (f" {params}" if params else "")

    def html(self, key: str, params: Mapping[str, Any] | None = None, *, default: str | None = None) -> Markup:
        """Like :meth:`text` but HTML-escaped; a missing key is wrapped in ``<span class="missing-key">``."""
        absent = key not in self.messages and default is None
        out = self.text(key, params, default=default)
        if absent or (key in self.messages and key in self.missing):
            return Markup('<span class="missing-key" title="missing message key">{}</span>').format(out)
        return Markup(escape(out))

    def _missing(self, key: str) -> None:
        if key not in self.missing:
            log.warning("catalog %s: missing message key %r (rendered as the key itself)", self.lang, key)
        self.missing.add(key)

    def check(self, keys: Iterable[str]) -> list[str]:
        """Return the keys of ``keys`` absent from the catalog (sorted)."""
        return sorted({k for k in keys if k not in self.messages})


@lru_cache(maxsize=8)
def _read(path: str, mtime_ns: int) -> dict[str, str]:
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    out: dict[str, str] = {}

    def walk(prefix: str, obj: Any) -> None:
        for k, v in obj.items():
            name = f"{prefix}{k}"
            if isinstance(v, dict):
                walk(name + ".", v)
            elif isinstance(v, str):
                out[name] = v
            else:
                raise InputError(f"catalog {path}: key {name!r} has a {type(v).__name__}, expected a string")

    walk("", data)
    return out


def load_catalog(lang: str, *, directory: str | Path | None = None) -> Catalog:
    """Load the catalog of ``lang``.

    Parameters
    ----------
    lang : str
        ``"es"`` or ``"en"``.
    directory : path, optional
        Where the ``<lang>.toml`` files are (default: the shipped catalogs).

    Returns
    -------
    Catalog
        A fresh catalog (its ``missing`` set is empty).

    Raises
    ------
    InputError
        Unknown language.
    """
    if lang not in LANGUAGES:
        raise InputError(f"--lang {lang!r}: expected one of {', '.join(LANGUAGES)}{suggest(lang, LANGUAGES)}")
    path = Path(directory) if directory is not None else catalog_dir()
    path = path / f"{lang}.toml"
    messages = _read(str(path), path.stat().st_mtime_ns)
    return Catalog(lang=lang, messages=dict(messages))
