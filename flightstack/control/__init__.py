"""Inner loops, one module each, found by name: ``pd``, ``smc``, ``bsc`` (see ``base.py`` for the interface)."""

from __future__ import annotations

import importlib
import pkgutil
from types import ModuleType

from flightstack.control.base import GAIN_SETS, Controller, Gain, GainTable

_NOT_CONTROLLERS = {"base", "common", "template"}


def controller_modules() -> dict[str, ModuleType]:
    """Every controller module of this package, by its NAME."""
    found: dict[str, ModuleType] = {}
    for info in pkgutil.iter_modules(__path__):
        if info.name in _NOT_CONTROLLERS or info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(module, "law") and hasattr(module, "NAME"):
            found[module.NAME] = module
    return dict(sorted(found.items(), key=lambda kv: ORDER.index(kv[0]) if kv[0] in ORDER else 99))


ORDER = ("pd", "smc", "bsc")


def controller_module(name: str) -> ModuleType:
    """The controller module called name; ValueError naming the choices otherwise."""
    modules = controller_modules()
    if name not in modules:
        raise ValueError(f"unknown controller {name!r} (choose from {', '.join(modules)})")
    return modules[name]


def make_controller(name: str, gains: str | dict[str, float] = "tuned", model=None) -> Controller:
    """A ready Controller by name with a gain set name (``seed``/``tuned``) or explicit gain values."""
    return Controller(controller_module(name), gains, model)


__all__ = ["GAIN_SETS", "Controller", "Gain", "GainTable", "controller_module", "controller_modules",
           "make_controller"]
