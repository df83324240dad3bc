"""The controllers by name: the one list that the runner, sprbm-experiment, the studies, the
bench, the nodes, the composed graph and start_graph.sh read (docs/controllers.md).

Every module of the package sprbm_control.controllers is imported once, on the first look-up;
each registers its controller classes with @register("name"). Adding a controller is adding a
file there (and its test): nothing else names it. A controller kept outside the source tree is a
file in a folder of SPRBM_CONTROLLER_PATH (folders separated by os.pathsep, as PYTHONPATH),
imported the same way; every process of a run (the nodes started by start_graph.sh, the studies'
workers) inherits the variable.
"""
from __future__ import annotations

import glob
import importlib
import importlib.util
import os
import pkgutil
import sys

PATH_VARIABLE = "SPRBM_CONTROLLER_PATH"
_REGISTRY = {}
_LOADED = False
_FOLDERS = set()            # the SPRBM_CONTROLLER_PATH folders imported so far


def register(name):
    """Class decorator: make the Controller subclass available as `name`."""
    def deco(cls):
        key = str(name).lower()
        if key in _REGISTRY and _REGISTRY[key] is not cls:
            raise ValueError(f"controller {key!r} registered twice: {_REGISTRY[key].__module__} and {cls.__module__}")
        cls.name = key
        _REGISTRY[key] = cls
        return cls
    return deco


def _load():
    """Import the package's controllers once, and every SPRBM_CONTROLLER_PATH folder not yet
    imported (the variable is read at each look-up)."""
    global _LOADED
    if not _LOADED:
        _LOADED = True
        from . import controllers
        for info in sorted(pkgutil.iter_modules(controllers.__path__), key=lambda i: i.name):
            importlib.import_module(f"{controllers.__name__}.{info.name}")
    for folder in [f for f in os.environ.get(PATH_VARIABLE, "").split(os.pathsep) if f]:
        folder = os.path.abspath(folder)
        if folder in _FOLDERS:
            continue
        if not os.path.isdir(folder):
            raise ValueError(f"{PATH_VARIABLE}: {folder} is not a folder")
        _FOLDERS.add(folder)
        for path in sorted(glob.glob(os.path.join(folder, "*.py"))):
            _import_file(path)


def _import_file(path):
    """Import a controller file of SPRBM_CONTROLLER_PATH as a module of its own (its name: the file
    name under sprbm_control.plugins), so that its @register runs once."""
    name = f"sprbm_control.plugins.{os.path.splitext(os.path.basename(path))[0]}"
    if name in sys.modules:
        return
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception:
        del sys.modules[name]
        raise


def names():
    """Every registered controller's name, in a stable order."""
    _load()
    return tuple(sorted(_REGISTRY))


def controller_class(name):
    _load()
    key = str(name).lower()
    if key not in _REGISTRY:
        raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(names())}")
    return _REGISTRY[key]


def make_controller(name, model_nominal, failed_motors=(), gains=None):
    """An instance of the controller `name`, configured from the nominal model; gains: {key:
    value} overrides of its gains (sprbm_control.gains), None for its own."""
    from .gains import controller_kwargs
    cls = controller_class(name)
    return cls(model_nominal, failed_motors=failed_motors, **controller_kwargs(cls, gains, name))


def graph_of(name):
    """Where the controller runs in the node graph: centralized, distributed or recursive."""
    return controller_class(name).graph


def __getattr__(attr):
    if attr == "CONTROLLERS":
        return names()
    raise AttributeError(attr)


def main(argv=None):
    """python -m sprbm_control.registry [NAME]: the names, one a line; with NAME, its graph kind
    (exit status 2 and a one-line error for an unknown one)."""
    from sprbm_control import registry          # the imported module (run as __main__, this one is a copy)
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print("\n".join(registry.names()))
        return 0
    try:
        print(registry.graph_of(argv[0]))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
