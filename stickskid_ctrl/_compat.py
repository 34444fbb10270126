"""Import paths of the flat 0.1 layout, kept working with a DeprecationWarning.

``import stickskid_ctrl.linear`` and ``from stickskid_ctrl.closed_loop import
run_closed_loop`` still work and warn where the module now lives. (The names
exported by the package itself, ``from stickskid_ctrl import simulate``, are
not deprecated.)
"""

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

MOVED = {
    "params": "model.params",
    "piezo": "model.piezo",
    "friction": "model.friction",
    "plant": "model.plant",
    "drive": "sim.drive",
    "linear": "analysis.linear",
    "dataio": "ident.dataio",
    "experiment": "ident.experiment",
    "identify": "ident.identify",
    "sensor": "positioning.sensor",
    "observer": "positioning.observer",
    "controller": "positioning.controller",
    "closed_loop": "positioning.closed_loop",
}


class _MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Resolve ``stickskid_ctrl.<old>`` to the module's new home."""

    def __init__(self, package):
        self.package = package
        self.moved = {f"{package}.{old}": f"{package}.{new}" for old, new in MOVED.items()}

    def find_spec(self, fullname, path=None, target=None):
        if fullname in self.moved:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        new = self.moved[spec.name]
        warnings.warn(f"`{spec.name}` has moved to `{new}`; import it from there or from `{self.package}`",
                      DeprecationWarning, stacklevel=2)
        return importlib.import_module(new)

    def exec_module(self, module):
        """The module is the new one, already executed."""


def install(package):
    """Put the finder of `package`'s old module paths on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _MovedModuleFinder) and f.package == package for f in sys.meta_path):
        sys.meta_path.append(_MovedModuleFinder(package))
