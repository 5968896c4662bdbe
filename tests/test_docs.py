"""The documentation: the site builds with ``mkdocs build --strict``, and the strict build
fails on what it must catch; the README and the package's docstrings stay free of history.

The docs extra is part of ``[test]``, so these tests do not skip when MkDocs is missing:
a missing MkDocs is a broken test environment, and they fail.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "ladjax"

# A 7-40 digit hex word with at least one letter and one digit: how git abbreviates commits.
COMMIT = re.compile(
    r"(?<![0-9A-Za-z_])(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}(?![0-9A-Za-z_])"
)
DATE = re.compile(r"\b20\d\d-[01]\d-[0-3]\d\b")


def _mkdocs(config: Path, site: Path, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), NO_MKDOCS_2_WARNING="1")
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config), "-d", str(site)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    res = _mkdocs(ROOT / "mkdocs.yml", out, ROOT)
    assert res.returncode == 0, f"mkdocs build --strict failed:\n{res.stdout}\n{res.stderr}"
    return out


def test_site_builds_strict_with_every_part(site):
    api = (site / "api" / "sogp" / "index.html").read_text()
    assert "ladjax.sogp.update" in api  # generated from the docstrings
    assert "Sparse online Gaussian processes" in api
    for page in (site / "api").rglob("*.html"):  # Sphinx roles and "::" rewritten
        html = page.read_text()
        assert ":func:`" not in html and ":class:`" not in html and "::</p>" not in html, page
    perf = (site / "performance" / "index.html").read_text()
    pngs = sorted(p.name for p in (site / "performance").glob("*.png"))
    assert pngs and all(f"performance/{p}" in perf or p in perf for p in pngs)
    assert "Measured on" in perf  # every table names its machine
    tutorial = (site / "tutorials" / "lad-policy" / "index.html").read_text()
    assert "lad_model.npz" in tutorial  # the example script, included from the file
    changelog = (site / "changelog" / "index.html").read_text()
    assert "Performance history" in changelog


def test_every_tutorial_includes_an_example_script():
    pages = sorted((ROOT / "docs" / "tutorials").glob("*.md"))
    assert len(pages) >= 8
    for page in pages:
        names = re.findall(r'--8<-- "(examples/[^"]+\.py)"', page.read_text())
        assert names, f"{page.name}: includes no examples/ script"
        for name in names:
            assert (ROOT / name).is_file(), f"{page.name}: {name} does not exist"


def _mini_project(tmp_path: Path, page: str, module: str) -> Path:
    """A one-page site built with the project's own theme, extensions and plugin options."""
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    src = tmp_path / "src"
    src.mkdir()
    (src / "minimod.py").write_text(module)
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "index.md").write_text(page)
    plugins = []
    for plugin in config["plugins"]:
        if isinstance(plugin, dict) and "mkdocstrings" in plugin:
            python = plugin["mkdocstrings"]["handlers"]["python"]
            python["paths"] = [str(src), str(ROOT)]
            options = python.get("options", {})
            options["extensions"] = [  # local griffe extensions, named from the repository
                str(ROOT / e) if isinstance(e, str) and ".py" in e else e
                for e in options.get("extensions", [])
            ]
        plugins.append(plugin)
    mini = {
        "site_name": "mini",
        "docs_dir": str(docs),
        "strict": True,
        "theme": config["theme"],
        "markdown_extensions": [
            e for e in config["markdown_extensions"] if "pymdownx.snippets" not in str(e)
        ],
        "plugins": plugins,
        "validation": config.get("validation", {}),
        "nav": [{"Home": "index.md"}],
    }
    path = tmp_path / "mkdocs.yml"
    path.write_text(yaml.safe_dump(mini))
    return path


GOOD_MODULE = '''
def scale(x: float, factor: float = 2.0) -> float:
    """Multiply, as :func:`~minimod.scale` says; for example::

        scale(1.0)

    Args:
        x: the value [m].
        factor: the factor.
    """
    return x * factor
'''

# A Google-style docstring that documents a parameter the function does not have.
BAD_MODULE = GOOD_MODULE.replace("        factor: the factor.", "        gain: not a parameter.")


@pytest.mark.parametrize(
    "case, page, module, expect",
    [
        ("good", "# ok\n\n[scale][minimod.scale]\n\n::: minimod\n", GOOD_MODULE, None),
        (
            "broken reference",
            "# ok\n\n[nothing][minimod.no_such_function]\n\n::: minimod\n",
            GOOD_MODULE,
            "no_such_function",
        ),
        ("docstring that does not render", "# ok\n\n::: minimod\n", BAD_MODULE, "gain"),
    ],
)
def test_strict_build_fails_on_broken_references_and_docstrings(
    tmp_path, case, page, module, expect
):
    config = _mini_project(tmp_path, page, module)
    res = _mkdocs(config, tmp_path / "site", tmp_path)
    log = res.stdout + res.stderr
    if expect is None:
        assert res.returncode == 0, f"{case}: the control site failed to build:\n{log}"
    else:
        assert res.returncode != 0, f"{case}: mkdocs build --strict passed:\n{log}"
        assert expect in log, f"{case}: the failure does not name {expect!r}:\n{log}"


def _package_text_files():
    for path in sorted(PACKAGE.rglob("*")):
        if path.is_file() and path.suffix in {".py", ".dbc", ".md", ".txt", ".toml", ".json"}:
            yield path


def test_no_design_reference_commit_hash_or_date_in_the_package():
    found = []
    for path in _package_text_files():
        for n, line in enumerate(path.read_text().splitlines(), 1):
            where = f"{path.relative_to(ROOT)}:{n}"
            if "DESIGN §" in line or "DESIGN.md" in line:
                found.append(f"{where}: cites DESIGN: {line.strip()}")
            for word in COMMIT.findall(line):
                found.append(f"{where}: looks like a commit hash {word!r}: {line.strip()}")
            for word in DATE.findall(line):
                found.append(f"{where}: a date {word!r}: {line.strip()}")
    assert not found, "\n".join(found)


def test_the_hash_check_can_fail():
    assert COMMIT.findall("measured at 9c12861 on an H100") == ["9c12861"]
    assert COMMIT.findall("vendor 0x0403, product 0xcb48, float32, deadbeef1") == ["deadbeef1"]
    assert not COMMIT.findall("1234567 and abcdefab and ladjax_9c12861")


README = (ROOT / "README.md").read_text()


def test_readme_is_short_and_has_no_history():
    lines = README.splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines (at most 200)"
    assert not COMMIT.findall(README), COMMIT.findall(README)
    assert not DATE.findall(README), DATE.findall(README)


def test_readme_keeps_the_two_commands_and_ci_runs_the_test_one():
    assert 'python3 -m pip install ".[all]" && ladjax reproduce' in README
    ci = (ROOT / ".ci" / "run").read_text()
    skip = ("#", "set ", "cd ")
    ci_command = [line for line in ci.splitlines() if line.strip() and not line.startswith(skip)]
    assert len(ci_command) == 1, ci_command
    assert f"{ci_command[0].strip()}\n" in README, "README's test command differs from .ci/run"
    assert "set -euo pipefail" in ci  # pytest's exit 5 (no test collected) fails the run
    assert shlex.split(ci_command[0])[-1] == "loadfile"  # pytest is the last command
    assert "examples/" in README


def test_performance_report_refuses_to_overwrite(tmp_path):
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import report
    finally:
        sys.path.remove(str(ROOT / "bench"))
    assert report.main(["--out", str(tmp_path)]) == 0
    page = (tmp_path / "index.md").read_text()
    for name in report.CURRENT.values():
        for one in [name] if isinstance(name, str) else name:
            assert f"bench/results/{one}" in page or f"`{one}`" in page
    assert report.main(["--out", str(tmp_path)]) == 1  # index.md exists now


def test_readme_links_resolve():
    missing = [
        link
        for link in re.findall(r"\]\(([^)#\s]+)", README)
        if not link.startswith(("http://", "https://")) and not (ROOT / link).exists()
    ]
    assert not missing, f"README.md links to missing files: {missing}"
