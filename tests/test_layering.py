"""The package's layering, checked from the source: every import of every module (parsed, so
imports inside functions and under ``TYPE_CHECKING`` count too) goes down the layers that
``ladjax/__init__.py`` documents, no module imports another module's private names, there is
no import cycle anywhere in ``ladjax/``, and the core dependencies are exactly what the core
imports."""

from __future__ import annotations

import ast
import pathlib
import re
import sys
import tomllib

import pytest

import ladjax

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "ladjax"

# What each part of ladjax imports directly; it may also import everything those import. A
# part is a sub-package (``ladjax.sogp``), a top-level module (``ladjax._jit``, ``ladjax.cli``)
# or the package's own ``__init__`` (``ladjax``). Keep in step with ``ladjax/__init__.py``.
BELOW: dict[str, tuple[str, ...]] = {
    "_compat": (),
    "_branch": (),
    "_packed": (),
    "_platform": (),
    "_jit": ("_compat",),
    "data": ("_compat",),
    "kernels": ("data",),
    "sogp": ("kernels", "_branch", "_jit", "_packed"),
    "ladjax": ("sogp",),
    "mixture": ("sogp",),
    "policy": ("mixture", "ladjax"),
    "sim": ("data",),
    "io": ("policy",),
    "experiments": ("io", "sim", "_platform"),
    "commands": ("experiments",),
    "cli": ("commands",),
}


def allowed(part: str) -> set[str]:
    """Every part that ``part`` may import: the closure of :data:`BELOW`."""
    out: set[str] = set()
    todo = list(BELOW[part])
    while todo:
        p = todo.pop()
        if p not in out:
            out.add(p)
            todo.extend(BELOW[p])
    return out


def module_names(package: pathlib.Path = PACKAGE) -> dict[str, pathlib.Path]:
    """``{"ladjax.sogp.update": path, "ladjax.sogp": path/__init__.py, ...}``."""
    out = {}
    for f in sorted(package.rglob("*.py")):
        parts = list(f.relative_to(package.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


class Import:
    """One imported ladjax name: ``module`` (the module it resolves to), ``name`` (the name
    taken from it, or ``None`` for a module import) and the importing line."""

    def __init__(self, module: str, name: str | None, line: int):
        self.module, self.name, self.line = module, name, line


def imports(name: str, source: str, modules: set[str], is_package: bool) -> list[Import]:
    """Every import of a ladjax module in ``source`` (module ``name``), wherever it sits.

    ``from pkg import sub`` where ``pkg.sub`` is a module imports that module (not ``pkg``'s
    ``__init__``, which is already importing when a sibling asks for it); otherwise ``from
    mod import x`` imports ``mod`` and takes its name ``x``.
    """
    package = name if is_package else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name in modules:
                    found.append(Import(a.name, None, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the package, up level - 1
                parts = package.split(".")
                parts = parts[: len(parts) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            for a in node.names:
                full = f"{base}.{a.name}"
                if full in modules:
                    found.append(Import(full, None, node.lineno))
                elif base in modules:
                    found.append(Import(base, a.name, node.lineno))
    return found


def part_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "ladjax"


def graph(sources: dict[str, str], packages: set[str]) -> dict[str, list[Import]]:
    modules = set(sources)
    return {m: imports(m, src, modules, m in packages) for m, src in sources.items()}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    counter = 0
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        found.append(sorted(comp))
    return found


def private_imports(g: dict[str, list[Import]], modules: set[str]) -> list[str]:
    """``"a imports b._x (line n)"`` for every private name taken from another module."""
    out = []
    for m, found in g.items():
        for imp in found:
            private = imp.name is not None and imp.name.startswith("_")
            if private and not imp.name.startswith("__") and imp.module != m:
                out.append(f"{m} imports {imp.module}.{imp.name} (line {imp.line})")
    return out


def private_attributes(name: str, source: str, modules: set[str]) -> list[str]:
    """``"a uses b._x (line n)"`` where a module bound to a local name (``import ladjax.x as
    y``, ``from ladjax import x``) has a private attribute read that is not a module."""
    tree = ast.parse(source)
    bound = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name in modules and a.asname:
                    bound[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            for a in node.names:
                if f"{node.module}.{a.name}" in modules:
                    bound[a.asname or a.name] = f"{node.module}.{a.name}"
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            target = bound.get(node.value.id)
            attr = node.attr
            if target and attr.startswith("_") and not attr.startswith("__"):
                if f"{target}.{attr}" not in modules and target != name:
                    out.append(f"{name} uses {target}.{attr} (line {node.lineno})")
    return out


PATHS = module_names()
SOURCES = {m: p.read_text() for m, p in PATHS.items()}
PACKAGES = {m for m, p in PATHS.items() if p.name == "__init__.py"}
GRAPH = graph(SOURCES, PACKAGES)
PARTS = sorted({part_of(m) for m in PATHS})


def test_every_part_of_the_package_has_a_layer_and_the_layers_have_no_cycle():
    assert set(PARTS) == set(BELOW), "add the new part to BELOW (and to ladjax/__init__.py)"
    assert not cycles({p: set(b) for p, b in BELOW.items()})
    for part in BELOW:
        assert part not in allowed(part)


@pytest.mark.parametrize("part", PARTS)
def test_imports_go_down_the_layers(part):
    may = allowed(part) | {part}
    wrong = [
        f"{m} imports {imp.module} (line {imp.line})"
        for m, found in GRAPH.items()
        if part_of(m) == part
        for imp in found
        if part_of(imp.module) not in may
    ]
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("part", PARTS)
def test_no_import_cycle(part):
    """No cycle among a part's modules (a cycle across parts would break the layering,
    which the tests above check)."""
    edges = {
        m: {i.module for i in found if part_of(i.module) == part and i.module != m}
        for m, found in GRAPH.items()
        if part_of(m) == part
    }
    assert not cycles(edges), cycles(edges)


@pytest.mark.parametrize("part", PARTS)
def test_no_module_imports_another_modules_private_names(part):
    modules = set(SOURCES)
    g = {m: f for m, f in GRAPH.items() if part_of(m) == part}
    wrong = private_imports(g, modules)
    for m in g:
        wrong += private_attributes(m, SOURCES[m], modules)
    assert not wrong, "\n".join(wrong)


def test_the_checks_see_imports_inside_functions_and_type_checking_blocks():
    """The checker on a made-up package: the hidden imports are found, and so are the cycle
    and the private name they make."""
    sources = {
        "ladjax": "",
        "ladjax.a": "import numpy\n\ndef f():\n    from ladjax.b import g\n    return g\n",
        "ladjax.b": (
            "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ladjax.a import f\n"
            "from ladjax import a as mod\n\ndef g():\n    return mod._hidden\n"
        ),
        "ladjax.c": "from . import a\nfrom .b import _private\n",
    }
    g = graph(sources, {"ladjax"})
    assert {i.module for i in g["ladjax.a"]} == {"ladjax.b"}
    assert {i.module for i in g["ladjax.c"]} == {"ladjax.a", "ladjax.b"}
    edges = {m: {i.module for i in f} for m, f in g.items()}
    assert cycles(edges) == [["ladjax.a", "ladjax.b"]]
    assert private_imports(g, set(sources)) == ["ladjax.c imports ladjax.b._private (line 2)"]
    modules = set(sources)
    uses = private_attributes("ladjax.b", sources["ladjax.b"], modules)
    assert uses == ["ladjax.b uses ladjax.a._hidden (line 7)"]


def _requirement_name(req: str) -> str:
    return re.match(r"[A-Za-z0-9_.\-]+", req).group(0).lower()


# Distribution name -> the top-level module it installs, where they differ.
_IMPORT_NAME = {"python-can": "can", "mujoco-mjx": "mujoco", "mcap-ros2-support": "mcap_ros2"}


def _third_party_imports() -> set[str]:
    names = set()
    for src in SOURCES.values():
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names) - {"ladjax"}


def test_core_dependencies_are_what_the_core_imports():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = {_IMPORT_NAME.get(n, n) for n in map(_requirement_name, project["dependencies"])}
    extras = {
        _IMPORT_NAME.get(n, n)
        for reqs in project["optional-dependencies"].values()
        for n in map(_requirement_name, reqs)
        if not n.startswith("ladjax")
    }
    used = _third_party_imports()
    assert core <= used, f"core dependencies that ladjax never imports: {sorted(core - used)}"
    assert used <= core | extras, f"imported but not declared: {sorted(used - core - extras)}"


def test_the_package_docstring_names_every_layer():
    doc = ladjax.__doc__
    for part in ("data", "kernels", "sogp", "mixture", "policy", "sim", "io", "experiments"):
        assert f"``{part}``" in doc, part
