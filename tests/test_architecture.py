"""The package's layers (docs/architecture.md): camless modules are imported at module top, a
lower layer never imports a higher one, and no camless modules import each other in a circle.

Each test reads every module under src/camless with ``ast`` (nothing is imported) and lists ALL
offenders in its failure message, one per line with file and line number. ``lint-imports``
(import-linter, the contract in pyproject.toml) checks the same layers in CI; the last test
keeps the two layer lists the same.
"""

from __future__ import annotations

import ast
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
PACKAGE = "camless"

# highest first; a module may import its own layer and the layers below it. Layers on one line
# are siblings: independent of each other, at the same height.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("camless.cli",),
    ("camless.io",),
    ("camless.campaigns",),
    ("camless.robustness", "camless.control"),
    ("camless.optimisation",),
    ("camless.simulation",),
    ("camless.physics",),
    ("camless.problem",),
    ("camless.errors", "camless._threads"),
)


@dataclass(frozen=True)
class Import:
    importer: str  # dotted module name
    imported: str  # dotted module name (the deepest existing camless module named)
    path: Path
    line: int
    in_function: str | None  # the enclosing def's name, None at module level

    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def module_files() -> dict[str, Path]:
    """Dotted name -> file of every module of the package (a package: its __init__.py)."""
    out = {}
    for path in sorted((SRC / PACKAGE).rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


MODULES = module_files()


def _resolve(name: str) -> str:
    """The deepest module of the package that ``name`` (a module or a name in one) refers to."""
    while name not in MODULES and "." in name:
        name = name.rsplit(".", 1)[0]
    return name


def _targets(node: ast.Import | ast.ImportFrom, importer: str, is_package: bool) -> list[str]:
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:  # relative: resolved against the importer's package
            pkg = importer.split(".") if is_package else importer.split(".")[:-1]
            pkg = pkg[: len(pkg) - (node.level - 1)]
            base = ".".join(pkg + ([base] if base else []))
        names = [f"{base}.{a.name}" for a in node.names]
    return [_resolve(n) for n in names if n == PACKAGE or n.startswith(PACKAGE + ".")]


def _walk(node: ast.AST, func: str | None) -> Iterator[tuple[ast.AST, str | None]]:
    for child in ast.iter_child_nodes(node):
        inner = child.name if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else func
        yield child, func
        yield from _walk(child, inner)


def camless_imports() -> list[Import]:
    """Every import of a camless module by a camless module, module-level and in functions."""
    found: dict[tuple[str, str, int], Import] = {}
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        is_package = path.name == "__init__.py"
        for node, func in _walk(tree, None):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for target in _targets(node, module, is_package):
                    if target != module:
                        found.setdefault(
                            (module, target, node.lineno),
                            Import(module, target, path, node.lineno, func),
                        )
    return list(found.values())


IMPORTS = camless_imports()


def layer_of(module: str) -> int | None:
    """Index of the module's layer in LAYERS (0 = highest); None: the package root or no layer."""
    for k, siblings in enumerate(LAYERS):
        if any(module == s or module.startswith(s + ".") for s in siblings):
            return k
    return None


def _sibling(module: str) -> str | None:
    k = layer_of(module)
    if k is None:
        return None
    return next(s for s in LAYERS[k] if module == s or module.startswith(s + "."))


def _name(k: int) -> str:
    return " | ".join(LAYERS[k])


def _check(title: str, lines: list[str]) -> None:
    """Fail with every offender listed, one a line (no assertion rewriting of the list)."""
    if lines:
        pytest.fail(f"{title} ({len(lines)}):\n  " + "\n  ".join(lines), pytrace=False)


def test_camless_modules_are_imported_at_module_top():
    bad = [
        f"{i.where()}: {i.importer} imports {i.imported} inside {i.in_function}()"
        for i in IMPORTS
        if i.in_function is not None
    ]
    _check("camless imports inside functions; move them to the module top", bad)


def test_every_module_belongs_to_a_layer():
    bad = [
        f"{path.relative_to(ROOT)}: {m}"
        for m, path in MODULES.items()
        if m != PACKAGE and layer_of(m) is None
    ]
    _check(
        "modules in no layer; add them to LAYERS, the import-linter "
        "contract and docs/architecture.md",
        bad,
    )


def test_no_layer_imports_a_higher_one():
    bad = []
    for i in IMPORTS:
        if i.importer == PACKAGE:
            continue  # the package root re-exports the public API from every layer
        lo, hi = layer_of(i.importer), layer_of(i.imported)
        if i.imported == PACKAGE:
            bad.append(
                f"{i.where()}: {i.importer} imports the package root (the public API "
                "sits above every layer; import the defining module)"
            )
        elif (
            lo is not None
            and hi is not None
            and (hi < lo or (hi == lo and _sibling(i.importer) != _sibling(i.imported)))
        ):
            bad.append(
                f"{i.where()}: {i.importer} (layer {_name(lo)}) imports "
                f"{i.imported} (layer {_name(hi)})"
            )
    _check("imports against the layers (a lower layer never imports a higher one)", bad)


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index, low, on_stack, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(root: str) -> None:
        work = [(root, iter(sorted(edges.get(root, ()))))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        m = stack.pop()
                        on_stack.discard(m)
                        comp.append(m)
                        if m == node:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
            elif child not in index:
                index[child] = low[child] = counter[0]
                counter[0] += 1
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(edges.get(child, ())))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])

    for m in sorted(edges):
        if m not in index:
            visit(m)
    return out


def test_no_import_cycles():
    edges: dict[str, set[str]] = {}
    for i in IMPORTS:
        # a package's __init__ importing its own submodules is no cycle of the design
        if not i.imported.startswith(i.importer + "."):
            edges.setdefault(i.importer, set()).add(i.imported)
    bad = []
    for comp in _cycles(edges):
        links = [
            f"{i.importer} -> {i.imported} ({i.where()})"
            for i in IMPORTS
            if i.importer in comp and i.imported in comp
        ]
        bad.append(" <-> ".join(comp) + ":\n    " + "\n    ".join(links))
    _check("import cycles among camless modules", bad)


def test_the_import_linter_contract_has_the_same_layers():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    contracts = cfg["tool"]["importlinter"]["contracts"]
    layers = next(c["layers"] for c in contracts if c["type"] == "layers")
    parsed = tuple(tuple(s.strip().strip("()") for s in entry.split("|")) for entry in layers)
    assert parsed == LAYERS
