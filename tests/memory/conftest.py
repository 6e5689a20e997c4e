"""Fixtures for the memory tests (helpers live in memory_helpers.py)."""

from memory_helpers import fake_models, tiny_obs  # noqa: F401
