"""Shared fixtures: the bundled hand, built once per test session; a session cache folder
for the calibrations the tests fit (the user's own cache is not touched)."""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

from qpfinger.hand import HandDescription, HandModel

# CI runs the property tests on a fixed sequence of examples (derandomised), so that a landing
# run is reproducible; local runs explore new examples each time.
settings.register_profile("ci", derandomize=True, deadline=None)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture(scope="session")
def hand_description() -> HandDescription:
    return HandDescription.load()


@pytest.fixture(scope="session")
def hand_model(hand_description: HandDescription) -> HandModel:
    return HandModel(hand_description)


@pytest.fixture(scope="session", autouse=True)
def calibration_cache(tmp_path_factory: pytest.TempPathFactory) -> object:
    """QPFINGER_CACHE_DIR set to a folder of this session: the calibration rig's recordings and
    the fitted calibrations are made once per session and shared by the tests."""
    folder = tmp_path_factory.mktemp("qpfinger_cache")
    old = os.environ.get("QPFINGER_CACHE_DIR")
    os.environ["QPFINGER_CACHE_DIR"] = str(folder)
    yield folder
    if old is None:
        os.environ.pop("QPFINGER_CACHE_DIR", None)
    else:
        os.environ["QPFINGER_CACHE_DIR"] = old
