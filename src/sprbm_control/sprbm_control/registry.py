"""The controllers by name: the one list that the runner, the compiled loop, sprbm-experiment,
the bench, the nodes, the composed graph and start_graph.sh read (docs/controllers.md).

Every module of the package sprbm_control.controllers is imported once, on the first look-up;
each registers its controller classes with @register("name"). Adding a controller is adding a
file there (and its test): nothing else names it.
"""
from __future__ import annotations

import importlib
import pkgutil
import sys

_REGISTRY = {}
_LOADED = False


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
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    from . import controllers
    for info in sorted(pkgutil.iter_modules(controllers.__path__), key=lambda i: i.name):
        importlib.import_module(f"{controllers.__name__}.{info.name}")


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
    (exit status 2 and a one-line error for an unknown one). start_graph.sh asks this."""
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
