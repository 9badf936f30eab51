"""The real hand: an Allegro Hand V4 driver on python-can, a Xela server client on websockets,
and the real-time driver of the shared control loop with its safety layer.

The transports (:mod:`~qpfinger.hardware.allegro_can`, :mod:`~qpfinger.hardware.xela`) know no
control loop, so that another host (a ROS 2 node) can wrap them; the protocol codecs
(:mod:`~qpfinger.hardware.allegro_protocol`, :mod:`~qpfinger.hardware.xela_protocol`) know no
transport.
"""

from qpfinger.hardware.allegro_can import AllegroCAN, AllegroSettings, open_bus, torques_to_pwm
from qpfinger.hardware.xela import XelaClient
from qpfinger.hardware.xela_mapping import XelaMapping
from qpfinger.hardware.xela_protocol import SUPPORTED_VERSIONS, XelaParser

__all__ = [
    "SUPPORTED_VERSIONS",
    "AllegroCAN",
    "AllegroSettings",
    "XelaClient",
    "XelaMapping",
    "XelaParser",
    "open_bus",
    "torques_to_pwm",
]
