"""The hand: its description (URDF + TOML) and the pinocchio model used by the controllers."""

from qpfinger.hand.hand_description import FingerDescription, HandDescription, finger_joints
from qpfinger.hand.hand_model import HandModel

__all__ = ["FingerDescription", "HandDescription", "HandModel", "finger_joints"]
