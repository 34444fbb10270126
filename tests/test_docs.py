"""The repository's own documentation stays in step with the code: the model page has the
sections the code cites, its table of corrections names tests that exist, README lists every
command of the CLI, every relative link of README and docs/ leads to a file, and the docstrings
parse as reStructuredText the way the API reference reads them."""

import dataclasses
import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import pytest

import stickskid_ctrl
from stickskid_ctrl.cli import COMMANDS

docutils_core = pytest.importorskip("docutils.core")  # the docs extra, part of [dev]
docutils_nodes = pytest.importorskip("docutils.nodes")

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "docs" / "model.md"
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _model_sections():
    return {int(n) for n in re.findall(r"^## (\d+)\. ", MODEL.read_text(), flags=re.M)}


def test_model_page_keeps_sections_1_to_11():
    assert _model_sections() == set(range(1, 12))


def test_every_citation_of_the_model_page_names_a_section():
    cited = {}
    for folder in ("stickskid_ctrl", "tests", "notebooks", "benchmarks", "identification", "docs"):
        for path in (ROOT / folder).rglob("*"):
            if path.suffix not in (".py", ".ipynb", ".md") or ".ipynb_checkpoints" in path.parts:
                continue
            # "docs/model.md §4, §6" or "docs/model.md §7 and §11": every § after the page's name
            for m in re.finditer(r"model\.md((?:[ ,]*(?:and )?§\d+)+)", path.read_text(encoding="utf-8")):
                for n in re.findall(r"§(\d+)", m.group(1)):
                    cited.setdefault(int(n), []).append(path.relative_to(ROOT).as_posix())
    assert len(cited) >= 8, "the code cites the model page by section"
    missing = {n: where for n, where in cited.items() if n not in _model_sections()}
    assert not missing, f"citations of sections docs/model.md does not have: {missing}"


def test_corrections_table_names_tests_that_exist():
    table = MODEL.read_text().split("## Corrections and the tests that check them")[1].split("\n## ")[0]
    for n in range(1, 5):
        assert re.search(rf"^\| {n}, §\d+ \|", table, flags=re.M), f"Correction {n} is not in the table"
    refs = re.findall(r"`(tests/[\w/]+\.py)::(test_\w+)`", table)
    assert len(refs) >= 4
    for path, name in refs:
        source = ROOT / path
        assert source.is_file(), path
        assert re.search(rf"^def {name}\(", source.read_text(), flags=re.M), f"{path} has no {name}"


def test_layer_table_lists_every_public_module():
    table = MODEL.read_text().split("## The package, layer by layer")[1]
    for package in ("model", "sim", "analysis", "ident", "positioning"):
        row = re.search(rf"^\| `stickskid_ctrl\.{package}` \| ([^|]*) \|", table, flags=re.M)
        assert row, f"the layer table has no row for {package}"
        listed = set(re.findall(r"`(\w+)`", row.group(1)))
        modules = {m.name for m in pkgutil.iter_modules(importlib.import_module(f"stickskid_ctrl.{package}").__path__)
                   if not m.name.startswith("_")}
        assert listed == modules, f"{package}: the table lists {sorted(listed)}, the package has {sorted(modules)}"


def test_readme_lists_every_command():
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Command line")[1].split("\n## ")[0]
    listed = set(re.findall(r"^    stickskid (\w+)", section, flags=re.M))
    assert listed == set(COMMANDS), "README's Command line section lists each `stickskid` command once"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_lead_to_files_in_the_repository(page):
    text = re.sub(r"`[^`\n]*`", "", page.read_text())  # not the examples in inline code
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    for target in targets:
        if re.match(r"[a-z]+://", target):
            continue
        path = (page.parent / target).resolve()
        assert path.is_file(), f"{page.name} links to {target}, which does not exist"
        assert ROOT in path.parents, f"{page.name} links outside the repository: {target}"


def _documented_texts():
    """(where, text) of every docstring, ``#:`` comment and field ``doc`` the API reference reads."""
    for info in pkgutil.walk_packages(stickskid_ctrl.__path__, "stickskid_ctrl."):
        if info.name.rsplit(".", 1)[-1].startswith("_"):
            continue  # private modules are not in the reference
        mod = importlib.import_module(info.name)
        yield info.name, mod.__doc__ or ""
        source = inspect.getsource(mod)
        for lineno, line in enumerate(source.splitlines(), 1):
            if "#:" in line:
                yield f"{info.name}:{lineno}", line.split("#:", 1)[1]
        for name, obj in vars(mod).items():
            if (name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__
                    or not (inspect.isclass(obj) or inspect.isfunction(obj))):
                continue
            yield f"{info.name}.{name}", obj.__doc__ or ""
            if inspect.isclass(obj):
                for member, value in vars(obj).items():
                    if member.startswith("_"):
                        continue
                    doc = getattr(value, "__doc__", None) if callable(value) or isinstance(value, property) else None
                    if doc and doc != getattr(type(value), "__doc__", None):
                        yield f"{info.name}.{name}.{member}", doc
                if dataclasses.is_dataclass(obj):
                    for f in dataclasses.fields(obj):
                        yield f"{info.name}.{name}.{f.name}", f.metadata.get("doc", "")


def test_docstrings_have_no_bare_bars():
    """``|x|`` is a reStructuredText substitution, an error in the API reference: write abs(x)."""
    bad = []
    for where, text in _documented_texts():
        if "|" not in text:
            continue
        tree = docutils_core.publish_doctree(
            inspect.cleandoc(text), settings_overrides={"report_level": 5, "halt_level": 5, "warning_stream": False})
        for node in tree.findall(docutils_nodes.problematic):
            if node.astext().startswith("|"):
                bad.append(f"{where}: {node.astext()}")
    assert not bad, "write abs(x) or ``|x|`` instead of |x| in: " + "; ".join(bad)
