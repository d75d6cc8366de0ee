"""The config reference: every key with its default (as TOML) and its meaning, from the
option declarations of :mod:`photoelastic.pipeline.config` (``photoelastic config``,
docs/config.md)."""

from __future__ import annotations

import dataclasses
from typing import cast, get_args, get_origin, get_type_hints

from photoelastic.pipeline.config import Config, _type_name


def _toml_literal(v) -> str:
    """A default as it is written in a config file (None: not set, so "unset")."""
    if v is None:
        return "unset"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_literal(x) for x in v) + "]"
    return repr(v)


def reference() -> str:
    """Markdown table of every option with its default, as written in a TOML config (the
    TOML literal; ``unset`` for an option that has no value unless given), and its doc."""
    rows = ["| key | default | meaning |", "|---|---|---|"]

    def walk(cls: type, prefix: str) -> None:
        hints = get_type_hints(cls)
        for f in dataclasses.fields(cls):
            tp = hints[f.name]
            key = f"{prefix}{f.name}"
            if dataclasses.is_dataclass(tp):
                walk(cast(type, tp), key + ".")
                continue
            if get_origin(tp) is list and dataclasses.is_dataclass(get_args(tp)[0]):
                walk(get_args(tp)[0], f"[[{key}]].")
                continue
            if f.default is not dataclasses.MISSING:
                default = _toml_literal(f.default)
            elif f.default_factory is not dataclasses.MISSING:
                default = _toml_literal(f.default_factory())
            else:
                default = "required"
            doc = f.metadata.get("doc", "")
            lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
            if lo is not None or hi is not None:
                doc += f" [{'' if lo is None else lo}..{'' if hi is None else hi}]"
            rows.append(f"| `{key}` | `{default}` | {doc} ({_type_name(tp)}) |")

    walk(Config, "")
    return "\n".join(rows)


def template() -> str:
    """A commented TOML config: every section and key, its meaning as a comment and its
    default as a commented-out line (uncomment to change it), ``[[loads]]`` as an example."""
    import textwrap
    out = ["# photoelastic config (photoelastic config --template): every key with its default.",
           "# Uncomment a line to change it; the reference is docs/config.md.", ""]

    def keys(cls: type) -> list[str]:
        hints = get_type_hints(cls)
        lines = []
        for f in dataclasses.fields(cls):
            tp = hints[f.name]
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                default = None
            doc = f.metadata.get("doc", "")
            lines += ["# " + t for t in textwrap.wrap(f"{doc} ({_type_name(tp)})", 94)]
            lines.append(f"# {f.name} = {_toml_literal(default)}" if default is not None
                         else f"# {f.name} =    (unset)")
        return lines

    hints = get_type_hints(Config)
    for f in dataclasses.fields(Config):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            out += [f"[{f.name}]"] + keys(cast(type, tp)) + [""]
        elif get_origin(tp) is list and dataclasses.is_dataclass(get_args(tp)[0]):
            out += [f"# [[{f.name}]]    (one table per entry)"]
            out += keys(get_args(tp)[0]) + [""]
    return "\n".join(out)
