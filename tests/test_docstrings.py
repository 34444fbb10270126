"""Every public function and class documents every parameter of its signature (numpydoc), as python-control checks.

For each name of ``stickskid_ctrl.__all__`` that is a function or a class,
the parameters of its signature (a class: of its constructor) must each be
named in the docstring's Parameters section (``a, b : float`` names both);
a dataclass may document its fields as Attributes or in the fields' own
metadata (``Parameters``). ``self`` and ``cls`` aside, nothing is exempt:
``*args`` and ``**kwargs`` are documented under their names too.
"""

import dataclasses
import enum
import inspect

import pytest
from numpydoc.docscrape import ClassDoc, FunctionDoc

import stickskid_ctrl

PUBLIC = sorted(name for name in stickskid_ctrl.__all__
                if inspect.isfunction(getattr(stickskid_ctrl, name)) or inspect.isclass(getattr(stickskid_ctrl, name)))


def _documented(obj):
    """Names in the Parameters (and, for a dataclass, Attributes) sections of the docstring of `obj`."""
    doc = ClassDoc(obj, config={"show_class_members": False}) if inspect.isclass(obj) else FunctionDoc(obj)
    sections = ["Parameters"] + (["Attributes"] if dataclasses.is_dataclass(obj) else [])
    names = set()
    for section in sections:
        for item in doc[section]:
            names.update(n.strip().lstrip("*") for n in item.name.split(","))
    if dataclasses.is_dataclass(obj):  # fields documented in their metadata (Parameters)
        names.update(f.name for f in dataclasses.fields(obj) if "doc" in f.metadata)
    return names


def _signature_names(obj):
    if inspect.isclass(obj) and issubclass(obj, (BaseException, enum.Enum)):
        return []  # their constructors are the built-in ones
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):  # pragma: no cover - builtins have none
        return []
    return [p.name for p in sig.parameters.values() if p.name not in ("self", "cls")]


def test_there_is_something_to_check():
    assert len(PUBLIC) > 40


@pytest.mark.parametrize("name", PUBLIC)
def test_every_parameter_is_documented(name):
    obj = getattr(stickskid_ctrl, name)
    missing = [p for p in _signature_names(obj) if p not in _documented(obj)]
    assert not missing, f"{name} does not document {missing} in its Parameters section"
