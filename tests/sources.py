"""The package read from its source, without importing it: the module name of every file (the
package-dir mapping of pyproject.toml: maglev_lpv = src/maglev_lpv, maglev_lpv.design = design/,
...), the import statements in a module (relative ones resolved) and the import graph."""

from __future__ import annotations

import ast
import tomllib
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SETUPTOOLS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
STAGES = {  # the folders of the pipeline's stages and of the top (API, CLI, paper job, campaigns)
    "design": ROOT / "design",
    "cosim": ROOT / "cosim",
    "fmu_src": ROOT / "fmu_src",
    "top": ROOT / "src" / "maglev_lpv",
}


def package_folder(package: str) -> Path:
    """The folder of a package: its longest prefix in package-dir, the rest as subfolders."""
    mapped = max(
        (p for p in SETUPTOOLS["package-dir"] if f"{package}.".startswith(f"{p}.")), key=len
    )
    rest = package.removeprefix(mapped).strip(".")
    return ROOT / SETUPTOOLS["package-dir"][mapped] / Path(*rest.split(".") if rest else ())


def source_modules() -> dict[str, Path]:
    """Module name → source file, for every module of the packages pyproject.toml lists."""
    modules = {}
    for package in SETUPTOOLS["packages"]:
        for path in sorted(package_folder(package).glob("*.py")):
            modules[package if path.name == "__init__.py" else f"{package}.{path.stem}"] = path
    return modules


def import_statements(
    source: str, module: str, is_package: bool, top_level: bool = False
) -> Iterator[tuple[str, tuple[str, ...]]]:
    """(module, names) for each import statement of `module`'s source: ``import a.b`` gives
    ("a.b", ()), ``from .x import y, z`` ("<package>.x", ("y", "z")).

    top_level: only the imports that run when the module is imported: none inside a function,
    none under ``if TYPE_CHECKING:`` (class bodies and other blocks run, so they count)."""
    package = module.split(".") if is_package else module.split(".")[:-1]

    def walk(body: Iterable[ast.stmt]) -> Iterator[ast.stmt]:
        for node in body:
            yield node
            if top_level and isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            if top_level and isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                yield from walk(node.orelse)
                continue
            yield from walk(n for n in ast.iter_child_nodes(node) if isinstance(n, ast.stmt))
            for block in (*getattr(node, "handlers", ()), *getattr(node, "cases", ())):
                yield from walk(block.body)  # except clauses, match cases

    for node in walk(ast.parse(source).body):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, ()
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            name = ".".join([*base, node.module] if node.module else base)
            yield name, tuple(a.name for a in node.names)


def module_of(path: Path) -> str:
    """The module name of a source file."""
    return next(name for name, p in source_modules().items() if p == path.resolve())


def imported_modules(path: Path, module: str | None = None) -> set[str]:
    """Absolute names of the modules a source file imports (relative imports resolved), and
    ``module.name`` for every name imported from a module; every import, also inside functions.
    module: the file's module name (default: the package's module of that file)."""
    names = set()
    module = module_of(path) if module is None else module
    for name, imported in import_statements(path.read_text(), module, path.name == "__init__.py"):
        names |= {name, *(f"{name}.{n}" for n in imported)}
    return names


def import_graph(
    sources: Mapping[str, str], packages: set[str], top_level: bool = True
) -> dict[str, set[str]]:
    """Module → the modules among `sources` (name → source text) it imports: for
    ``from m import x`` the module m.x if there is one, otherwise m. `packages`: the names in
    `sources` that are packages (__init__.py)."""
    graph = {}
    for module, source in sources.items():
        edges = set()
        for name, imported in import_statements(source, module, module in packages, top_level):
            submodules = {f"{name}.{n}" for n in imported} & sources.keys()
            edges |= submodules or ({name} & sources.keys())
        graph[module] = edges - {module}
    return graph


def cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = stack[stack.index(v) :]
            del stack[stack.index(v) :]
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def reachable(graph: Mapping[str, set[str]], roots: Iterable[str]) -> set[str]:
    """The modules that importing `roots` loads: their imports, transitively, and the packages
    that contain each of them."""
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        v = todo.pop()
        if v in seen or v not in graph:
            continue
        seen.add(v)
        parts = v.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]
        todo += graph[v]
    return seen
