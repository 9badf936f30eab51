"""Shared fixtures: the bundled hand, built once per test session."""

from __future__ import annotations

import pytest

from qpfinger.hand import HandDescription, HandModel


@pytest.fixture(scope="session")
def hand_description() -> HandDescription:
    return HandDescription.load()


@pytest.fixture(scope="session")
def hand_model(hand_description: HandDescription) -> HandModel:
    return HandModel(hand_description)
