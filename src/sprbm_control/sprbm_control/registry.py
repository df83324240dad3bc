"""The controllers by name: what `sprbm-experiment --controller`, the runner and the bench accept."""
from __future__ import annotations

from .controllers import BusRootedRecursiveController, CentralizedController, RecursiveController
from .dft import DecentralizedController, DecentralizedCoupledController

CONTROLLERS = ("cft", "dft", "rpd", "rft", "rpd-paper", "rft-paper", "dft-coupled")


def make_controller(name, model_nominal, failed_motors=()):
    name = str(name).lower()
    if name == "rft":
        return BusRootedRecursiveController(model_nominal, "ft", failed_motors)
    if name == "rpd":
        return BusRootedRecursiveController(model_nominal, "pd", failed_motors)
    if name == "rft-paper":
        return RecursiveController(model_nominal, "ft")
    if name == "rpd-paper":
        return RecursiveController(model_nominal, "pd")
    if name == "cft":
        return CentralizedController(model_nominal)
    if name == "dft":
        return DecentralizedController(model_nominal, failed_motors=failed_motors)
    if name == "dft-coupled":
        return DecentralizedCoupledController(model_nominal)
    raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
