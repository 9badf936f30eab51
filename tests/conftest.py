"""Shared fixtures: the bundled hand, built once per test session."""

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
