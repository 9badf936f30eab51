"""Perception: what arrives from a hand (tactile frames, joint state) turned into what a
controller observes: sensor health, contact estimate, contact stability, the finger's dynamics
at the contact, model mismatch. The same chain serves the simulated hand and the real one."""

from qpfinger.perception.chain import Percept, PerceptionChain
from qpfinger.perception.force_filter import ForceFilter
from qpfinger.perception.model_monitor import ModelResidualMonitor

__all__ = ["ForceFilter", "ModelResidualMonitor", "Percept", "PerceptionChain"]
