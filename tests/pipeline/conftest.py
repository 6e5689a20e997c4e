"""Fixtures for the pipeline tests (helpers live in pipeline_helpers.py)."""

import pytest
from pipeline_helpers import make_room

from simview.scene.types import Scene


@pytest.fixture(scope="module")
def room() -> Scene:
    return make_room()
