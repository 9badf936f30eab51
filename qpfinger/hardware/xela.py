"""A client of the Xela server: websocket JSON in, one :class:`~qpfinger.types.TactileFrame`
per fingertip out, on the controller's clock.

:meth:`XelaClient.connect` opens the first connection and checks it (a welcome of a supported
version, then a routine frame whose sensor fits the mapping file, kept as ``first_reading`` and not
delivered as a frame); any problem is a
:class:`~qpfinger.exceptions.HardwareError` (or the mapping's ConfigError) naming it, before the
hand gets any torque. :meth:`XelaClient.start` then reads in a background thread: each routine
frame becomes a frame per mapped fingertip (:class:`~qpfinger.hardware.xela_mapping.
XelaMapping`), held as the latest one (:meth:`XelaClient.latest`). A lost connection is retried
with exponential back-off (``backoff_min`` doubling up to ``backoff_max``); malformed messages
are counted by the parser and skipped, never raised into the control loop.

Timestamps: the server stamps its readings with its own clock (Unix time on the PC that runs
it). ``server_to_clock`` maps a server time to the controller's clock; the default assumes the
server's clock is this machine's wall clock (the server runs on the same PC, or NTP keeps them
together): t_ctrl = t_server - (time.time() - clock()). ``TactileFrame.timestamp`` is that
mapped server time (the sample time kept), ``received`` the controller's clock at arrival.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from qpfinger.exceptions import HardwareError
from qpfinger.hardware.xela_mapping import XelaMapping
from qpfinger.hardware.xela_protocol import (
    SUPPORTED_VERSIONS,
    XelaParser,
    XelaSensorReading,
    XelaWelcome,
)
from qpfinger.types import FloatArray, TactileFrame

log = logging.getLogger(__name__)


def wall_clock_mapping(clock: Callable[[], float]) -> Callable[[float], float]:
    """Server Unix time -> controller clock, through this machine's wall clock."""

    def to_clock(t_server: float) -> float:
        return t_server - (time.time() - clock())

    return to_clock


class XelaClient:
    """The Xela server's client (see the module docstring).

    Args:
        url: the server, e.g. ``ws://127.0.0.1:5000``.
        mapping: which server taxel is which fingertip taxel.
        clock: the controller's clock [s].
        server_to_clock: server time [s] -> controller clock [s] (default: through the wall
            clock, :func:`wall_clock_mapping`).
        open_timeout: time allowed to connect and for the welcome and first frame [s].
        backoff_min, backoff_max: reconnect back-off, doubling from min to max [s].
    """

    def __init__(
        self, url: str, mapping: XelaMapping, clock: Callable[[], float] = time.monotonic,
        server_to_clock: Callable[[float], float] | None = None, open_timeout: float = 2.0,
        backoff_min: float = 0.05, backoff_max: float = 2.0,
    ) -> None:  # fmt: skip
        if not url.startswith(("ws://", "wss://")):
            raise HardwareError(f"Xela server URL must start with ws:// or wss://, got {url!r}")
        self.url = url
        self.mapping = mapping
        self.clock = clock
        self.server_to_clock = server_to_clock or wall_clock_mapping(clock)
        self.open_timeout = open_timeout
        self.backoff_min, self.backoff_max = backoff_min, backoff_max
        self.parser = XelaParser()
        self.welcome: XelaWelcome | None = None
        self.model = ""
        self.first_reading: XelaSensorReading | None = None
        self.counts: dict[str, int] = {"frames": 0, "reconnects": 0, "disconnects": 0,
                                       "other_sensors": 0, "unfit_frames": 0}  # fmt: skip
        self.connected = False
        self.last_message = -1
        self.last_received = -np.inf
        self._latest: dict[str, TactileFrame] = {}
        self._zero_sum: FloatArray | None = None
        self._zero_n = 0
        self._zero: FloatArray | None = None
        self._ws: Any = None
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- connection ---------------------------------------------------------------------------
    def _open(self) -> Any:
        from websockets.sync.client import connect

        return connect(self.url, open_timeout=self.open_timeout, close_timeout=0.2,
                       max_size=2**22, legacy=True)  # fmt: skip

    def _handshake(self, ws: Any) -> XelaWelcome:
        end = time.monotonic() + self.open_timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise HardwareError(
                    f"Xela server {self.url} sent no welcome within {self.open_timeout:g} s"
                )
            m = self.parser.parse(ws.recv(timeout=left))
            if isinstance(m, XelaWelcome):
                if m.family is None:
                    raise HardwareError(
                        f"Xela server {self.url} speaks version {m.version!r}; supported: "
                        f"{', '.join(SUPPORTED_VERSIONS)}"
                    )
                return m

    def connect(self) -> XelaWelcome:
        """Open the first connection; check the version and that the server's sensor fits
        the mapping (its first routine frame). Raises HardwareError / ConfigError."""
        try:
            ws = self._open()
        except (OSError, TimeoutError) as exc:
            raise HardwareError(f"Xela server {self.url} does not answer ({exc})") from None
        except Exception as exc:  # websockets' InvalidURI, InvalidHandshake, ...
            raise HardwareError(f"Xela server {self.url} cannot be used ({exc})") from None
        try:
            self.welcome = self._handshake(ws)
            end = time.monotonic() + self.open_timeout
            while True:
                left = end - time.monotonic()
                if left <= 0:
                    raise HardwareError(
                        f"Xela server {self.url} sent no frame of sensor {self.mapping.sensor} "
                        f"within {self.open_timeout:g} s"
                    )
                m = self.parser.parse(ws.recv(timeout=left))
                if isinstance(m, list):
                    r = self._ours(m)
                    if r is not None:
                        self.mapping.check_server(r.model, r.raw.shape[0])
                        self.model = r.model
                        self.first_reading = r  # checks the sensor; frames come from start()
                        self.last_message = r.message
                        break
        except BaseException as exc:
            ws.close()
            if isinstance(exc, TimeoutError):
                raise HardwareError(
                    f"Xela server {self.url} sent nothing within {self.open_timeout:g} s"
                ) from None
            if type(exc).__module__.startswith("websockets"):
                raise HardwareError(
                    f"Xela server {self.url} closed the connection ({exc})"
                ) from None
            raise
        self._ws = ws
        self.connected = True
        return self.welcome

    def start(self) -> None:
        """Read in a background thread (after :meth:`connect`)."""
        if self._ws is None:
            self.connect()
        self._thread = threading.Thread(target=self._run, name="xela-client", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the reader and close the connection."""
        self._stop.set()
        ws = self._ws
        if ws is not None:
            ws.close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.connected = False

    # -- reading --------------------------------------------------------------------------
    def _ours(self, readings: list[XelaSensorReading]) -> XelaSensorReading | None:
        for r in readings:
            if r.sensor == self.mapping.sensor:
                return r
        self.counts["other_sensors"] += 1
        return None

    def _accept(self, r: XelaSensorReading) -> None:
        if r.raw.shape[0] != self.mapping.server_taxels:
            self.counts["unfit_frames"] += 1
            return
        zero = None
        if self.mapping.tare_frames > 0:
            if self._zero is None:
                self._zero_sum = r.raw.copy() if self._zero_sum is None else self._zero_sum + r.raw
                self._zero_n += 1
                if self._zero_n >= self.mapping.tare_frames:
                    self._zero = self._zero_sum / self._zero_n
                with self._cond:
                    self.last_message = r.message
                    self._cond.notify_all()
                return
            zero = self._zero
        received = float(self.clock())
        ts = float(self.server_to_clock(r.time))
        frames = {
            f: TactileFrame(timestamp=ts, finger=f, counts=c, received=received)
            for f, c in self.mapping.counts(r.raw, zero).items()
        }
        with self._cond:
            self._latest.update(frames)
            self.counts["frames"] += 1
            self.last_message = r.message
            self.last_received = received
            self._cond.notify_all()

    def _handle(self, text: Any) -> None:
        m = self.parser.parse(text)
        if isinstance(m, list):
            r = self._ours(m)
            if r is not None:
                self._accept(r)

    def _run(self) -> None:
        backoff = self.backoff_min
        while not self._stop.is_set():
            ws = self._ws
            if ws is None:
                try:
                    ws = self._open()
                    w = self._handshake(ws)
                except Exception as exc:  # no server yet: try again later
                    log.debug("Xela: reconnect failed (%s)", exc)
                    self._stop.wait(backoff)
                    backoff = min(self.backoff_max, 2 * backoff)
                    continue
                self.welcome = w
                self._ws = ws
                self.connected = True
                self.counts["reconnects"] += 1
                backoff = self.backoff_min
                log.warning("Xela: reconnected to %s", self.url)
            try:
                text = ws.recv(timeout=0.1)
            except TimeoutError:
                continue
            except Exception as exc:  # ConnectionClosed, OSError
                if self._stop.is_set():
                    break
                log.warning("Xela: connection to %s lost (%s); reconnecting", self.url, exc)
                self.connected = False
                self.counts["disconnects"] += 1
                self._ws = None
                continue
            self._handle(text)

    def latest(self) -> dict[str, TactileFrame]:
        """The latest frame of every mapped fingertip (empty before the first)."""
        with self._cond:
            return dict(self._latest)

    def wait_for_message(self, number: int, timeout: float) -> bool:
        """Block until routine frame ``number`` (or a later one) has been read, at most
        ``timeout`` [s]; True when it has."""
        with self._cond:
            return self._cond.wait_for(lambda: self.last_message >= number, timeout)
