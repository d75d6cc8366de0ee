"""The house rules of the package layout (docs/ARCHITECTURE.md), checked on the source.

Subpackages by stage, data flowing one way: no import cycle between modules (function-level
imports included, ``TYPE_CHECKING`` blocks excepted), no private name imported across
subpackages, a stage never importing a later one, no module over 600 lines.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = next(p / "photoelastic" for p in Path(__file__).resolve().parents
           if (p / "photoelastic" / "__init__.py").is_file())

#: the stage order: a subpackage may import only those before it (and itself)
#: (photo before contacts: contact validation samples the G^2 map)
ORDER = ("schema", "_shared", "data", "io", "detect", "photo", "contacts", "forces", "theory",
         "chains", "score", "output", "pipeline")

MAX_LINES = 600


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        parts = p.relative_to(PKG.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def _type_checking(node: ast.AST) -> bool:
    return (isinstance(node, ast.If) and isinstance(node.test, (ast.Name, ast.Attribute))
            and "TYPE_CHECKING" in ast.unparse(node.test))


def _imports(path: Path, name: str, is_pkg: bool) -> list[tuple[str, list[str], int]]:
    """(imported module, names, line) of every import outside TYPE_CHECKING blocks."""
    tree = ast.parse(path.read_text())
    skip = {id(n) for t in ast.walk(tree) if _type_checking(t) for n in ast.walk(t)}
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((mod, [a.name for a in node.names], node.lineno))
    return out


def _expanded(edges: list[tuple[str, list[str], int]]) -> list[tuple[str, list[str], int]]:
    """``from photoelastic import detect`` imports the subpackage photoelastic.detect: one
    edge per imported subpackage, so the rules see which stage it is."""
    out = []
    for mod, names, line in edges:
        subs = [n for n in names if f"{mod}.{n}" in MODULES]
        if mod == "photoelastic" and subs:
            out += [(f"{mod}.{n}", [], line) for n in subs]
            names = [n for n in names if n not in subs]
            if not names:
                continue
        out.append((mod, names, line))
    return out


MODULES = _modules()
EDGES = {m: _expanded(_imports(p, m, p.name == "__init__.py")) for m, p in MODULES.items()}


def _stage(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "photoelastic" else None


def _targets(importer: str, mod: str, names: list[str]) -> list[str]:
    """The package modules an import loads: the module, and submodules named in it (a
    module importing a sibling from its own package does not run that package's __init__,
    which is already running)."""
    subs = [f"{mod}.{n}" for n in names if f"{mod}.{n}" in MODULES]
    own = importer.startswith(mod + ".")
    out = [] if (own and subs) or mod not in MODULES else [mod]
    return out + subs


def test_the_layout_has_every_stage():
    have = {_stage(m) for m in MODULES}
    assert set(ORDER) <= have | {"schema", "data"}


def test_no_import_cycle():
    graph = {m: sorted({t for mod, names, _ in EDGES[m] for t in _targets(m, mod, names)} - {m})
             for m in MODULES}
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        path.append(m)
        for n in graph[m]:
            if state.get(n) == 1:
                cycle = path[path.index(n):] + [n]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n)
        path.pop()
        state[m] = 2

    for m in MODULES:
        if m not in state:
            visit(m)


def test_no_private_name_crosses_a_subpackage():
    bad = []
    for m, edges in EDGES.items():
        for mod, names, line in edges:
            if not mod.startswith("photoelastic.") or _stage(mod) == _stage(m):
                continue
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if private or any(part.startswith("_") and part != "_shared"
                              for part in mod.split(".")[1:]):
                bad.append(f"{MODULES[m].relative_to(PKG.parent)}:{line} imports "
                           f"{mod} {', '.join(private)}")
    assert not bad, "\n".join(bad)


def test_data_flows_one_way():
    bad = []
    for m, edges in EDGES.items():
        src = _stage(m)
        if src not in ORDER:
            continue
        for mod, _, line in edges:
            dst = _stage(mod)
            if dst in ORDER and ORDER.index(dst) > ORDER.index(src):
                bad.append(f"{MODULES[m].relative_to(PKG.parent)}:{line}: {src} imports {dst}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_module_over_600_lines(module):
    n = len(MODULES[module].read_text().splitlines())
    assert n <= MAX_LINES, f"{module}: {n} lines; split it along its jobs"


@pytest.mark.parametrize("path", sorted(p.name if p.parent.name == "synthetic_images"
                                        else f"{p.parent.name}/{p.name}"
                                        for p in (PKG.parent / "synthetic_images").rglob("*.py")))
def test_no_generator_module_over_600_lines(path):
    n = len((PKG.parent / "synthetic_images" / path).read_text().splitlines())
    assert n <= MAX_LINES, f"synthetic_images/{path}: {n} lines; split it along its jobs"
