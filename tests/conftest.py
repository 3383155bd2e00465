"""Shared fixtures: the shipped problem file, loaded once, and its raw TOML data."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest

from camless.problem.parameters import load_problem

ROOT = Path(__file__).resolve().parents[1]
PROBLEM_FILE = ROOT / "problems" / "intake_4ws2em10.toml"
_RAW = tomllib.loads(PROBLEM_FILE.read_text(encoding="utf-8"))


@pytest.fixture(scope="session")
def problem_file() -> Path:
    return PROBLEM_FILE


@pytest.fixture(scope="session")
def problem():
    """The intake problem at its own operating point (3000 rpm, 6 MPa)."""
    return load_problem(PROBLEM_FILE)


@pytest.fixture
def problem_data() -> dict:
    """A fresh deep copy of the problem file's parsed TOML, free to modify."""
    return copy.deepcopy(_RAW)
