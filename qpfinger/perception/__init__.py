"""Perception: what arrives from a hand (tactile frames, joint state) turned into what a
controller observes: sensor health, contact estimate, contact stability, the finger's dynamics
at the contact, model mismatch. The same chain serves the simulated hand and the real one."""

from qpfinger.perception.chain import Percept, PerceptionChain
from qpfinger.perception.force_filter import ForceFilter
from qpfinger.perception.force_fusion import ForceFusion, FusedForce
from qpfinger.perception.friction_identifier import FrictionEstimate, FrictionIdentifier
from qpfinger.perception.model_monitor import ModelResidualMonitor
from qpfinger.perception.momentum_observer import MomentumObserver

__all__ = [
    "ForceFilter",
    "ForceFusion",
    "FrictionEstimate",
    "FrictionIdentifier",
    "FusedForce",
    "ModelResidualMonitor",
    "MomentumObserver",
    "Percept",
    "PerceptionChain",
]
