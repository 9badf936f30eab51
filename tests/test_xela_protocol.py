"""The Xela server's JSON: the parser on samples of each server version's format, the mapping
file's validation, and the client against a server on 127.0.0.1."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from qpfinger.exceptions import ConfigError, HardwareError
from qpfinger.hardware import XelaClient, XelaMapping, XelaParser
from qpfinger.hardware.xela_protocol import (
    XelaWelcome,
    routine_message,
    version_family,
    welcome_message,
)
from qpfinger.simulation.devices import FakeXelaServer
from qpfinger.types import TactileFrame

# samples in each version's format: one sensor of 2 taxels (x, y, z each), as public clients
# of the server read them (1.7.6: comma-separated hex; 1.7.7: a list; 1.8: hex + "integer")
SAMPLE_176 = (
    '{"message": 17, "time": 1700000000.25, "type": "routine", "sensors": 1, "1": '
    '{"time": 1700000000.24, "sensor": "1", "model": "uSPa46", "taxels": 2, '
    '"data": "7FF0,8004,7A10,8000,7FFF,7B00", "temp": [30.5, 31.5]}}'
)
SAMPLE_177 = (
    '{"message": 18, "time": 1700000000.26, "type": "routine", "sensors": 1, "1": '
    '{"time": 1700000000.25, "sensor": "1", "model": "uSPa46", "taxels": 2, '
    '"data": [32752, 32772, 31248, 32768, 32767, 31488], '
    '"calibrated": [0.01, -0.02, 0.5, 0.0, 0.0, 0.25]}}'
)
SAMPLE_18 = (
    '{"message": 19, "time": 1700000000.27, "type": "routine", "sensors": 1, "1": '
    '{"time": 1700000000.26, "sensor": "1", "model": "uSPa46", "taxels": 2, '
    '"data": "7FF0,8004,7A10,8000,7FFF,7B00", '
    '"integer": [32752, 32772, 31248, 32768, 32767, 31488], "temp": 29.0}}'
)
RAW = np.array([[0x7FF0, 0x8004, 0x7A10], [0x8000, 0x7FFF, 0x7B00]], dtype=float)


@pytest.mark.parametrize(
    ("text", "number", "cal", "temp"),
    [(SAMPLE_176, 17, False, 31.0), (SAMPLE_177, 18, True, np.nan), (SAMPLE_18, 19, False, 29.0)],
)
def test_parser_reads_each_server_version(text, number, cal, temp):
    p = XelaParser()
    out = p.parse(text)
    assert isinstance(out, list) and len(out) == 1
    r = out[0]
    assert (r.sensor, r.model, r.message) == (1, "uSPa46", number)
    np.testing.assert_array_equal(r.raw, RAW)
    assert (r.calibrated is not None) == cal
    if cal:
        np.testing.assert_array_equal(r.calibrated, [[0.01, -0.02, 0.5], [0.0, 0.0, 0.25]])
    np.testing.assert_equal(r.temperature, temp)


def test_parser_welcome_and_versions():
    p = XelaParser()
    w = p.parse('{"message": "Welcome", "type": "welcome", "version": "1.7.6_137302"}')
    assert w == XelaWelcome("1.7.6_137302", "1.7.6")
    assert version_family("1.8.0") == "1.8" and version_family("1.7.7") == "1.7.7"
    assert version_family("2.0.1") is None and version_family("1.7") is None


def test_parser_counts_and_skips_malformed_messages():
    p = XelaParser()
    assert p.parse("{not json") is None
    assert p.parse("[1, 2]") is None
    bad_count = json.loads(SAMPLE_177)
    bad_count["1"]["data"] = bad_count["1"]["data"][:-1]  # 5 values for 2 taxels
    assert p.parse(json.dumps(bad_count)) == []
    bad_hex = SAMPLE_176.replace("7FF0", "ZZZZ")
    assert p.parse(bad_hex) == []
    nan = json.loads(SAMPLE_177)
    nan["1"]["taxels"] = "two"
    assert p.parse(json.dumps(nan)) == []
    assert p.counts["malformed_json"] == 2 and p.counts["malformed_sensor"] == 3


@pytest.mark.parametrize("version", ["1.7.6", "1.7.7", "1.8.0"])
def test_encoder_round_trips_through_the_parser(version):
    raw = np.arange(12).reshape(4, 3) + 32760
    cal = np.linspace(-1, 1, 12).reshape(4, 3)
    text = routine_message(5, 12.5, [{"sensor": 2, "model": "M", "raw": raw,
                                      "calibrated": cal, "temp": 25.0}], version)  # fmt: skip
    (r,) = XelaParser().parse(text)  # type: ignore[misc]
    np.testing.assert_array_equal(r.raw, raw)
    np.testing.assert_allclose(r.calibrated, cal, rtol=1e-15)
    assert (r.sensor, r.time, r.message, r.temperature) == (2, 12.5, 5, 25.0)
    assert XelaParser().parse(welcome_message(version)) == XelaWelcome(
        version, version_family(version)
    )


# -- the mapping file -----------------------------------------------------------------------
def _mapping(**over):
    d = {"format": "qpfinger-xela-mapping", "format_version": 1, "server_taxels": 368,
         "fingers": {"index": {"first": 0}, "thumb": {"first": 90}}}  # fmt: skip
    d.update(over)
    return d


def test_the_shipped_mapping_loads():
    m = XelaMapping.load()
    assert m.server_taxels == 368 and set(m.fingers) == {"index", "middle", "ring", "thumb"}
    assert all(len(v) == 30 for v in m.fingers.values())
    raw = np.full((368, 3), 32768.0)
    raw[95] = [32769, 32760, 33768]
    np.testing.assert_array_equal(m.counts(raw)["thumb"][5], [1, -8, 1000])


@pytest.mark.parametrize(
    ("over", "match"),
    [
        ({"fingers": {"index": {"first": 350}}}, "outside 0..367"),
        ({"fingers": {"index": {"first": 0}, "middle": {"first": 10}}}, "mapped twice"),
        (
            {"fingers": {"index": {"taxels": [0, 1, 2]}}},
            "maps 3 taxels, the fingertip layout has 30",
        ),
        ({"fingers": {"pinky": {"first": 0}}}, "unknown finger 'pinky'; valid: index"),
        ({"format_version": 2}, "format_version = 1"),
        ({"axis_sign": [1, 2, 1]}, "axis_sign"),
        ({"colour": "red"}, "unknown keys"),
    ],
)
def test_the_mapping_is_validated_on_load(over, match):
    with pytest.raises(ConfigError, match=match):
        XelaMapping.from_dict(_mapping(**over), "m.toml")


def test_the_mapping_checks_the_servers_sensor():
    m = XelaMapping.from_dict(_mapping(models=["XR23AHRCPP"]))
    m.check_server("XR23AHRCPP", 368)
    with pytest.raises(ConfigError, match="is for 368 taxels, the server's sensor 1 reports 120"):
        m.check_server("XR23AHRCPP", 120)
    with pytest.raises(ConfigError, match="fits sensor models XR23AHRCPP"):
        m.check_server("XR23AHLCPP", 368)


# -- the client against a server on 127.0.0.1 -------------------------------------------------
def _frame(value: float) -> TactileFrame:
    return TactileFrame(0.0, "index", np.full((30, 3), value))


@pytest.mark.parametrize("version", ["1.7.6", "1.7.7", "1.8"])
def test_client_streams_frames_and_reconnects(version):
    m = XelaMapping.load()
    srv = FakeXelaServer(m, version=version)
    url = srv.start()
    client = XelaClient(url, m, server_to_clock=lambda s: s, backoff_min=0.02, backoff_max=0.1)
    try:
        assert client.connect().family == version
        client.start()
        n = srv.publish({"index": _frame(7.0)}, 1.25)
        assert client.wait_for_message(n, 2.0)
        f = client.latest()["index"]
        assert f.timestamp == 1.25 and f.finger == "index"
        np.testing.assert_array_equal(f.counts, np.full((30, 3), 7.0))
        np.testing.assert_array_equal(client.latest()["thumb"].counts, np.zeros((30, 3)))
        srv.send_raw("{this is not json")  # counted and skipped
        srv.drop_clients()  # a disconnect: the client reconnects by itself
        end = time.monotonic() + 5.0
        while client.counts["reconnects"] < 1 and time.monotonic() < end:
            time.sleep(0.01)
        assert client.counts["reconnects"] == 1 and client.counts["disconnects"] == 1
        n = srv.publish({"index": _frame(-3.0)}, 2.5)
        assert client.wait_for_message(n, 2.0)
        assert client.latest()["index"].counts[0, 0] == -3.0
        assert client.parser.counts["malformed_json"] == 1
    finally:
        client.close()
        srv.stop()


def test_client_refuses_another_version_a_silent_server_and_a_wrong_taxel_count():
    m = XelaMapping.load()
    srv = FakeXelaServer(m, version="2.0.0")
    url = srv.start()
    try:
        with pytest.raises(HardwareError, match=r"speaks version '2\.0\.0'; supported: 1\.7\.6"):
            XelaClient(url, m).connect()
    finally:
        srv.stop()
    srv = FakeXelaServer(m, taxels=120)
    url = srv.start()
    try:
        with pytest.raises(
            ConfigError, match="is for 368 taxels, the server's sensor 1 reports 120"
        ):
            XelaClient(url, m).connect()
    finally:
        srv.stop()
    with pytest.raises(HardwareError, match="does not answer"):
        XelaClient("ws://127.0.0.1:9", m, open_timeout=0.5).connect()
    with pytest.raises(HardwareError, match="must start with ws://"):
        XelaClient("http://127.0.0.1:5000", m)
