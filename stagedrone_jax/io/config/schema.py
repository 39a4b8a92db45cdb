"""The schema machinery: a config key is declared once, as a dataclass field.

Each ``[section]`` of a case config is a frozen dataclass whose fields are declared with
:func:`key`: the field's default is the config default and its ``metadata`` holds the rest of the
schema entry (unit, doc, bounds, choices, conditions, path flags). The schema type comes from the
field's annotation (``float``, ``int | None``, ``tuple[float, ...]``, ...). :func:`fields_of`
turns such a class into :class:`Field` objects, so the loader, the starter config and the
reference docs all read the same declaration. The sections themselves are declared with
:func:`section` as the fields of :class:`~stagedrone_jax.io.config.Config`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from .formatting import TYPE_DESC, Condition, condition_text, fmt_value, num

__all__ = ["REQUIRED", "Condition", "Field", "fields_of", "key", "section", "sections_of"]


class _Required:
    """Sentinel type for a field that must be given."""

    _instance: _Required | None = None

    def __new__(cls) -> _Required:
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()
"""Default value marking a field that must always be present."""


@dataclass(frozen=True)
class Field:
    """One config key.

    Attributes:
        section: TOML table name.
        key: key within the table.
        type: ``"float" | "int" | "str" | "bool" | "list[float]" | "list[int]"``.
        unit: physical unit (``"-"`` for dimensionless, ``""`` for non-numeric).
        default: the default value, :data:`REQUIRED`, or ``None`` (optional, no default).
        doc: one-paragraph description.
        min, max: numeric bounds (applied to each element for lists); ``None`` = unbounded.
        min_inclusive, max_inclusive: whether the bounds themselves are allowed.
        choices: allowed string values.
        when: the key is only meaningful when this condition holds; giving it otherwise is an
            error (so nothing is silently ignored).
        required_if: the key must be given when this condition holds.
        path: the value may be a file path, resolved relative to the config file.
        builtin_names: known non-path values for a path field (``None`` = unknown, builder checks).
        range_note: extra text for the allowed range (cross-field bounds).
        requirement: extra text describing a cross-field requirement, for the docs.
    """

    section: str
    key: str
    type: str
    unit: str
    default: Any
    doc: str
    min: float | None = None
    max: float | None = None
    min_inclusive: bool = True
    max_inclusive: bool = True
    choices: tuple[str, ...] | None = None
    when: Condition | None = None
    required_if: Condition | None = None
    path: bool = False
    builtin_names: tuple[str, ...] | None = None
    range_note: str = ""
    requirement: str = ""

    @property
    def dotted(self) -> str:
        """``section.key``."""
        return f"{self.section}.{self.key}"

    @property
    def required(self) -> bool:
        """True when the key must always be present."""
        return self.default is REQUIRED

    def in_range(self, value: float) -> bool:
        """``value`` inside [min, max] (open where the field says; no bound: no limit)."""
        lo_bad = self.min is not None and (
            value < self.min or (value == self.min and not self.min_inclusive)
        )
        hi_bad = self.max is not None and (
            value > self.max or (value == self.max and not self.max_inclusive)
        )
        return not (lo_bad or hi_bad)

    def allowed_text(self, element: bool = False) -> str:
        """Human-readable allowed values, e.g. ``(0.01, 10] m`` or ``one of 'a', 'b'``.

        ``element=True`` describes one element of a list-valued field.
        """
        if self.choices is not None:
            return "one of " + ", ".join(fmt_value(c) for c in self.choices)
        parts = []
        lo, hi = self.min, self.max
        if lo is not None and hi is not None:
            lb = "[" if self.min_inclusive else "("
            rb = "]" if self.max_inclusive else ")"
            parts.append(f"{lb}{num(lo)}, {num(hi)}{rb}")
        elif lo is not None:
            parts.append((">= " if self.min_inclusive else "> ") + num(lo))
        elif hi is not None:
            parts.append(("<= " if self.max_inclusive else "< ") + num(hi))
        if parts and self.unit and self.unit != "-":
            parts[-1] += f" {self.unit}"
        if self.range_note:
            parts.append(self.range_note)
        if not parts:
            parts.append(TYPE_DESC[self.type])
            if self.path:
                parts[-1] += " (builtin name or path)"
        text = ", ".join(parts)
        if self.type.startswith("list") and not element:
            text = f"list, each {text}"
        return text

    def requirement_text(self) -> str:
        """``required`` / ``optional`` / ``required when ...`` for docs and messages."""
        if self.required:
            return "required"
        if self.requirement:
            return self.requirement
        if self.required_if is not None:
            return "required " + condition_text(self.required_if)
        return "optional" if self.default is None else f"default {fmt_value(self.default)}"


# --------------------------------------------------------------------------------------------
# Declaring keys and sections
# --------------------------------------------------------------------------------------------

_KEY = "stagedrone_config_key"  # metadata entry of a key: the Field options (unit, doc, ...)
_SECTION = "stagedrone_config_section"  # metadata entry of a section: its description

# Options :func:`key` accepts besides unit and doc: every Field attribute not derived from the
# dataclass field itself (section = the class, key = the name, type = the annotation).
_OPTIONS = frozenset(f.name for f in dataclasses.fields(Field)) - {
    "section",
    "key",
    "type",
    "default",
    "unit",
    "doc",
}

# Field annotation (a string: the section modules use ``from __future__ import annotations``)
# -> schema type. ``X | None`` marks an optional key whose default is None.
_ANNOTATION_TYPES = {
    "float": "float",
    "int": "int",
    "str": "str",
    "bool": "bool",
    "tuple[float, ...]": "list[float]",
    "tuple[int, ...]": "list[int]",
}


def key(default: Any, /, *, doc: str, unit: str = "", **options: Any) -> Any:
    """Declare one config key as a field of a section dataclass.

    Args:
        default: the config default, which is also the dataclass default; :data:`REQUIRED` for a
            key that must be given (the dataclass field then has no default); ``None`` for an
            optional key (annotate it ``X | None``).
        doc: the key's description (docs, starter config, missing-key messages).
        unit: physical unit; ``"-"`` for a dimensionless number, ``""`` for strings and booleans.
        **options: any other :class:`Field` attribute: ``min``, ``max``, ``min_inclusive``,
            ``max_inclusive``, ``choices``, ``when``, ``required_if``, ``path``,
            ``builtin_names``, ``range_note``, ``requirement``.
    """
    unknown = sorted(set(options) - _OPTIONS)
    if unknown:
        raise TypeError(f"key() got unknown schema options {unknown}")
    metadata = {_KEY: {"unit": unit, "doc": doc, **options}}
    if default is REQUIRED:
        return dataclasses.field(metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def section(doc: str, default: Any = REQUIRED) -> Any:
    """Declare one ``[section]`` as a field of the whole-document dataclass.

    Args:
        doc: the section's description (docs and starter config).
        default: the section object used when the table is absent from the file (an instance of
            the section class), or :data:`REQUIRED` when the section must be built from the file.
    """
    metadata = {_SECTION: doc}
    if default is REQUIRED:
        return dataclasses.field(metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def _schema_type(owner: type, name: str, annotation: Any, default: Any) -> str:
    """The schema type of a key from its annotation; checks ``| None`` against the default."""
    where = f"{owner.__name__}.{name}"
    if not isinstance(annotation, str):
        raise TypeError(
            f"{where}: annotation must be a string (use `from __future__ import annotations`)"
        )
    base = annotation.removesuffix(" | None")
    if base not in _ANNOTATION_TYPES:
        raise TypeError(f"{where}: unsupported config annotation {annotation!r}")
    if (base != annotation) != (default is None):
        raise TypeError(f"{where}: annotate `X | None` exactly when the default is None")
    return _ANNOTATION_TYPES[base]


def fields_of(section_name: str, cls: type) -> list[Field]:
    """The :class:`Field` of every field of the section dataclass ``cls``, in declaration order.

    Raises:
        TypeError: for a dataclass field not declared with :func:`key`, or whose annotation is
            not a supported config type.
    """
    out = []
    for f in dataclasses.fields(cls):
        if _KEY not in f.metadata:
            raise TypeError(f"{cls.__name__}.{f.name} is not declared with key()")
        default = REQUIRED if f.default is dataclasses.MISSING else f.default
        out.append(
            Field(
                section_name,
                f.name,
                _schema_type(cls, f.name, f.type, default),
                default=default,
                **f.metadata[_KEY],
            )
        )
    return out


def sections_of(document: type) -> dict[str, str]:
    """Section name -> description, for every field of ``document`` declared with
    :func:`section`, in declaration order."""
    return {
        f.name: f.metadata[_SECTION] for f in dataclasses.fields(document) if _SECTION in f.metadata
    }
