"""Shared fixtures: the default scenario and model are built once per session.

The whole session gets private rotorbus and FMU-cache directories, so a test run never meets a user's
runs or another test run on the same machine.
"""

from __future__ import annotations

import os
import shutil
import tempfile

import pytest

from plant.model import build_model
from plant.scenario import apply_overrides, load_scenario


@pytest.fixture(scope="session")
def default_scenario():
    return load_scenario()


@pytest.fixture(scope="session")
def default_model(default_scenario):
    return build_model(default_scenario)


@pytest.fixture(scope="session")
def model_for():
    """Factory: a model for a list of --set overrides (cached)."""
    cache = {}

    def make(*overrides: str):
        if overrides not in cache:
            cache[overrides] = build_model(apply_overrides(load_scenario(), list(overrides)))
        return cache[overrides]

    return make


def pytest_configure(config):
    """Isolate the session: its own rotorbus socket directory, removed at the end."""
    d = tempfile.mkdtemp(prefix="rotorbus-test-")  # mode 0700
    os.environ["ROTORBUS_DIR"] = d
    config._rotorbus_dir = d


def pytest_unconfigure(config):
    d = getattr(config, "_rotorbus_dir", None)
    if d:
        shutil.rmtree(d, ignore_errors=True)
