"""Controllers for the WIP testbench.  This package never imports MuJoCo."""

from controllers.backstepping import LAWS, AdaptiveBackstepping, BacksteppingConfig
from controllers.base import Controller, LawController, Output
from controllers.lqr import Lqr, LqrConfig
from controllers.reference import RampHeading, Reference

__all__ = [
    "LAWS",
    "AdaptiveBackstepping",
    "BacksteppingConfig",
    "Controller",
    "LawController",
    "Lqr",
    "LqrConfig",
    "Output",
    "RampHeading",
    "Reference",
]
