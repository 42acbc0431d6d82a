"""One JSON (de)serialisation for the dataclass configs that checkpoints, dataset manifests and
run folders hold."""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from functools import cache
from typing import Any, Self


class ConfigDict:
    """`to_dict` / `from_dict` for a dataclass whose instances are written to JSON.

    `to_dict`: every field given to the constructor, tuples as lists, arrays as lists, nested
    configs as dicts. `from_dict`: refuses keys that are not such fields (a ValueError naming
    the class and the keys: a file from another version, or a typo, is not silently read as
    something else), keeps the default of a missing key, turns lists back into tuples for
    tuple fields and objects into nested ConfigDicts; the class's own `__post_init__` checks
    the values. A subclass adjusts one field's reading in `_field_from_json`.
    """

    def to_dict(self) -> dict[str, Any]:
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)
                if f.init}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Self:
        if not isinstance(data, Mapping):
            raise ValueError(f"{cls.__name__} is read from an object, not "
                             f"{type(data).__name__}")
        known = {f.name: f for f in dataclasses.fields(cls) if f.init}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ValueError(f"{cls.__name__}: unknown keys {unknown}")
        missing = [name for name, f in known.items() if name not in data
                   and f.default is dataclasses.MISSING
                   and f.default_factory is dataclasses.MISSING]
        if missing:
            raise ValueError(f"{cls.__name__}: missing keys {missing}")
        return cls(**{name: cls._field_from_json(known[name], value)
                      for name, value in data.items()})

    @classmethod
    def _field_from_json(cls, f: dataclasses.Field, value: Any) -> Any:
        """The value of field `f` from its JSON form (lists for tuples, objects for nested
        configs); anything else as it is."""
        kind = _field_kinds(cls).get(f.name)
        if kind is tuple and isinstance(value, list):
            return tuple(value)
        if isinstance(kind, type) and issubclass(kind, ConfigDict) and isinstance(value,
                                                                                Mapping):
            return kind.from_dict(value)
        return value


def _plain(value: Any) -> Any:
    """`value` as JSON types: nested configs as dicts, tuples as lists, numpy and torch arrays
    (and their scalars) through `tolist`."""
    if isinstance(value, ConfigDict):
        return value.to_dict()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


@cache
def _field_kinds(cls: type) -> dict[str, Any]:
    """Per field, `tuple` for a tuple field, the class of a nested ConfigDict field, or None
    (optional fields count by their other type)."""
    try:
        hints = typing.get_type_hints(cls)
    except (NameError, TypeError):  # a name only a type checker resolves: read the text
        hints = {}
    kinds: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        hint = hints.get(f.name)
        if hint is None:
            text = f.type if isinstance(f.type, str) else ""
            kinds[f.name] = tuple if text.startswith(("tuple", "Tuple")) else None
            continue
        options = (typing.get_args(hint)
                   if typing.get_origin(hint) in (typing.Union, types.UnionType) else (hint,))
        kinds[f.name] = None
        for option in options:
            if option is tuple or typing.get_origin(option) is tuple:
                kinds[f.name] = tuple
            elif isinstance(option, type) and issubclass(option, ConfigDict):
                kinds[f.name] = option
    return kinds
