"""Fixtures of the observe tests: the scenes of observe_helpers, built once a session."""

import pytest
from observe_helpers import make_room, make_two_storey

from simview.scene.types import Scene


@pytest.fixture(scope="session")
def room() -> Scene:
    return make_room()


@pytest.fixture(scope="session")
def two_storey() -> Scene:
    return make_two_storey()
