"""MkDocs hooks: the API reference pages and the Performance page, generated at build time.

Nothing here is written into ``docs/``: the pages exist only in the build, so they cannot go
stale. The API pages follow the package: one page per public subpackage of ``ladjax``
(``ladjax.<name>`` with an ``__all__``), and for a package without one (``ladjax.io``,
``ladjax.experiments``) a page per public submodule. The Performance page is rendered by
``bench/report.py`` from ``bench/results/*.json``.
"""

from __future__ import annotations

import ast
import importlib.util
import sys
from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "ladjax"
SKIP = {"commands"}  # the CLI's internals: the `ladjax` command documents itself (--help)


def _has_all(init: Path) -> bool:
    tree = ast.parse(init.read_text())
    return any(
        isinstance(node, ast.Assign)
        and any(getattr(t, "id", None) == "__all__" for t in node.targets)
        for node in tree.body
    )


def _modules(path: Path, dotted: str) -> list[str]:
    """Dotted names to document under the package at ``path``, in a stable order."""
    init = path / "__init__.py"
    if _has_all(init):
        return [dotted]
    out = []
    for child in sorted(path.iterdir()):
        if child.name.startswith("_") or child.name in SKIP:
            continue
        if child.is_dir() and (child / "__init__.py").exists():
            out += _modules(child, f"{dotted}.{child.name}")
        elif child.suffix == ".py":
            out.append(f"{dotted}.{child.stem}")
    return out


# Layer order, bottom up; a subpackage not listed here follows them alphabetically.
ORDER = ["data", "kernels", "sogp", "mixture", "policy", "sim", "io", "experiments"]


def _rank(path: Path) -> tuple[int, str]:
    return (ORDER.index(path.name) if path.name in ORDER else len(ORDER), path.name)


def api_pages() -> dict[str, list[str]]:
    """``{subpackage: [dotted module names]}`` for every public subpackage of ``ladjax``."""
    pages = {}
    for child in sorted(PACKAGE.iterdir(), key=_rank):
        if child.name.startswith("_") or child.name in SKIP or not (child / "__init__.py").exists():
            continue
        pages[child.name] = _modules(child, f"ladjax.{child.name}")
    return pages


def _api_markdown(name: str, modules: list[str]) -> str:
    lines = [f"# ladjax.{name}", ""]
    if modules != [f"ladjax.{name}"]:
        lines += [f"::: ladjax.{name}", "    options:", "      members: false", ""]
    for mod in modules:
        lines += [f"::: {mod}", ""]
    return "\n".join(lines)


def on_config(config, **kwargs):
    pages = api_pages()
    entries = [{"Overview": "api/index.md"}, {"ladjax": "api/ladjax.md"}]
    entries += [{f"ladjax.{name}": f"api/{name}.md"} for name in pages]
    for item in config["nav"]:
        if isinstance(item, dict) and "API reference" in item:
            item["API reference"] = entries
        # The experiments' study is written by its own job; list it once it exists.
        if isinstance(item, dict) and "Reproducing the paper" in item:
            if (ROOT / "docs" / "study.md").exists():
                item["Reproducing the paper"] = [
                    {"Results": "reproducing.md"},
                    {"The study": "study.md"},
                ]
    return config


def _report():
    spec = importlib.util.spec_from_file_location(
        "ladjax_bench_report", ROOT / "bench" / "report.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def on_files(files, config, **kwargs):
    for name, modules in api_pages().items():
        files.append(File.generated(config, f"api/{name}.md", content=_api_markdown(name, modules)))
    files.append(File.generated(config, "api/ladjax.md", content="# ladjax\n\n::: ladjax\n"))
    page, images = _report().render(ROOT / "bench" / "results", image_dir="performance")
    files.append(File.generated(config, "performance.md", content=page))
    for uri, png in images.items():
        files.append(File.generated(config, uri, content=png))
    return files
