"""Shared fixtures: the shipped experiment file."""

from pathlib import Path

import pytest

from perl_sumo import load_config

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def cfg():
    return load_config(ROOT / "scenarios.yaml")
