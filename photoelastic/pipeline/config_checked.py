"""Config values set from outside a file: options checked when set from Python, with the TOML
loader's messages, and the command line's ``--set section.key=value`` overrides.

A config built or changed in Python was not checked (``photo.f_sigma = -5`` failed the
frame later, ``detect.radius_min = "45"`` ran): every options class of
:mod:`photoelastic.pipeline.config` checks each value set on it as the loader checks the
file's (``pipeline.config._coerce``, handed over by that module: it defines the classes
built on this one, so this module cannot import it).
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
from collections.abc import Callable
from typing import Any, Union, cast, get_args, get_origin, get_type_hints

#: the most entries of any list in a config ([[loads]] included)
MAX_LIST = 1000
#: the loader's coercion (``pipeline.config._coerce``), set by that module once defined
COERCE: Callable[[Any, Any, str, dict], Any] | None = None


class ConfigError(ValueError):
    """A configuration key, type or value the user must fix (message names the key)."""


class _Checked:
    """Options checked when set (module docstring). Tuples are taken for lists."""

    def __setattr__(self, name: str, value: Any) -> None:
        f = self.__dataclass_fields__.get(name)  # type: ignore[attr-defined]
        if f is not None:
            cls = type(self)
            key = f"{_SECTION_OF.get(cls.__name__, cls.__name__)}.{name}".lstrip(".")
            value = _coerce_set(value, _hints(cls)[name], key, dict(f.metadata))
        object.__setattr__(self, name, value)


def _hints(cls: type) -> dict:
    got = _HINTS.get(cls)
    if got is None:
        got = _HINTS[cls] = get_type_hints(cls)
    return got


_HINTS: dict[type, dict] = {}
#: the config section each options class is (message keys: "detect.radius_min")
_SECTION_OF = {"InputOptions": "input", "DetectOptions": "detect", "WallOptions": "walls",
               "ContactOptions": "contacts", "FabricOptions": "fabric", "LoadSpec": "loads",
               "TraceOptions": "trace", "PhotoOptions": "photo", "ChainOptions": "chains",
               "ForceOptions": "forces", "ScoreOptions": "score", "OutputOptions": "output",
               "RunOptions": "run", "Config": ""}


def _coerce_set(value: Any, tp: Any, key: str, meta: dict) -> Any:
    """:func:`_coerce` for a value set from Python: option objects as they are, tuples as
    lists."""
    if dataclasses.is_dataclass(tp) and isinstance(value, cast(type, tp)):
        return value
    if get_origin(tp) is list:
        (inner,) = get_args(tp)
        if isinstance(value, tuple):
            value = list(value)
        if dataclasses.is_dataclass(inner) and isinstance(value, list) and all(
                isinstance(v, cast(type, inner)) for v in value):
            if len(value) > MAX_LIST:
                raise ConfigError(f"{key}: {len(value)} entries, more than the limit {MAX_LIST}")
            return value
    if isinstance(value, tuple) and get_origin(tp) in (Union, types.UnionType) and any(
            get_origin(a) is list for a in get_args(tp)):
        value = list(value)
    assert COERCE is not None      # pipeline.config sets it when it is imported
    return COERCE(value, tp, key, meta)


def _override(item: str) -> tuple[str, str, Any]:
    """("section", "key", value) of a "section.key=value" override."""
    name, eq, text = item.partition("=")
    parts = name.strip().split(".")
    if not eq or len(parts) != 2 or not all(parts):
        raise ConfigError(f"--set {item!r}: expected section.key=value (e.g. "
                          f"detect.radius_min=14); [[loads]] are set in a config file")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()      # a bare word: a string (input.layout=channels)
    return parts[0], parts[1], value
