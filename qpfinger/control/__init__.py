"""Controllers: the interface, the paper's law (baseline), the QP controller, recipes."""

from qpfinger.control.controller import Controller, safe_torque
from qpfinger.control.factory import CONTROLLER_FAMILIES, build_controller, default_formulations
from qpfinger.control.paper_controller import PaperController, PaperGains
from qpfinger.control.recipe import load_recipe

__all__ = [
    "CONTROLLER_FAMILIES",
    "Controller",
    "PaperController",
    "PaperGains",
    "build_controller",
    "default_formulations",
    "load_recipe",
    "safe_torque",
]
