"""Sphinx configuration: the API reference (numpydoc + autosummary) and the markdown pages.

Build it with ``sphinx-build -W -b html docs docs/_build/html``. The API pages,
one per subpackage, are written into ``docs/api/`` at each build from the
package itself (every public module of the subpackage, its ``__all__``), so
a module added, split or renamed needs no edit here.
"""

import dataclasses
import importlib
import pkgutil
from pathlib import Path

import stickskid_ctrl

project = "stickskid-ctrl"
author = "stickskid-ctrl contributors"
copyright = "stickskid-ctrl contributors"
release = stickskid_ctrl.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]

myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_default_options = {"members": True}
autosummary_generate = False
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False

html_theme = "alabaster"
html_static_path = []

# --------------------------------------------------------------- API pages
LAYERS = [
    ("model", "Model", "The plant's physics (:doc:`../model`, §2-§8)."),
    ("sim", "Simulation", "Drives and the simulation of the hybrid plant (:doc:`../model`, §8, §9)."),
    ("analysis", "Analysis", "The stick phase as python-control systems, stepping and reachability "
     "(:doc:`../model`, §9-§11)."),
    ("ident", "Identification", "Records, experiments and the fit of the layer's coefficients."),
    ("positioning", "Positioning", "Sensor, observer, fine-loop design, supervisor and closed-loop runs."),
]
TOOLS = ["campaign", "plotting", "cli"]  # leaves and top layers, on one page


def _public_modules(package):
    pkg = importlib.import_module(f"stickskid_ctrl.{package}")
    names = sorted(m.name for m in pkgutil.iter_modules(pkg.__path__) if not m.name.startswith("_"))
    return [f"stickskid_ctrl.{package}.{name}" for name in names]


def _module_section(modname):
    mod = importlib.import_module(modname)
    lines = [modname.rsplit(".", 1)[-1], "-" * len(modname.rsplit(".", 1)[-1]), "",
             f".. automodule:: {modname}", "   :no-members:", ""]
    public = list(getattr(mod, "__all__", []))
    if public:
        lines += [f".. currentmodule:: {modname}", "", ".. autosummary::", ""]
        lines += [f"   {name}" for name in public] + [""]
        for name in public:
            obj = getattr(mod, name)
            kind = ("autoclass" if isinstance(obj, type) else
                    "autofunction" if callable(obj) else "autodata")
            lines += [f".. {kind}:: {name}", ""]
    return lines


def _write_api_pages(app):
    out = Path(app.srcdir) / "api"
    out.mkdir(exist_ok=True)
    pages = []
    for package, title, summary in LAYERS:
        head = f"``stickskid_ctrl.{package}``: {title}"
        lines = [head, "=" * len(head), "", summary, "",
                 f".. automodule:: stickskid_ctrl.{package}", "   :no-members:", ""]
        for modname in _public_modules(package):
            lines += _module_section(modname)
        pages.append((package, lines))
    head = "Campaigns, plots and the command line"
    lines = [head, "=" * len(head), ""]
    for name in TOOLS:
        lines += _module_section(f"stickskid_ctrl.{name}")
    pages.append(("tools", lines))
    for name, lines in pages:
        text = "\n".join(lines) + "\n"
        path = out / f"{name}.rst"
        if not path.exists() or path.read_text() != text:  # unchanged pages keep Sphinx's cache
            path.write_text(text)


def _field_table(app, what, name, obj, options, lines):
    """Document a dataclass's fields from their metadata (``unit``, ``doc``), as an Attributes section.

    Parameters keeps each field's unit and the source of its default in the
    field itself (``Parameters.describe()`` prints them); this puts the same
    text in the reference, so it is written once.
    """
    if what != "class" or not dataclasses.is_dataclass(obj):
        return
    documented = [f for f in dataclasses.fields(obj) if {"unit", "doc"} <= set(f.metadata)]
    if not documented or any(line.strip() == "Attributes" for line in lines):
        return
    lines += ["", "Attributes", "----------"]
    for f in documented:
        default = "" if f.default is dataclasses.MISSING else f"; default {f.default!r}"
        lines += [f"{f.name} : {getattr(f.type, '__name__', f.type)}",
                  f"    {f.metadata['doc']} ({f.metadata['unit']}{default})."]


def setup(app):
    app.connect("builder-inited", _write_api_pages)
    app.connect("autodoc-process-docstring", _field_table, priority=400)  # before numpydoc reads the sections
