"""Fixtures of the study-data tests: a real sqlite file per test, the shipped pilot protocol."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.core.protocol import PROTOCOL_DIR, Protocol, load_protocol
from app.core.storage import StudyStore


@pytest.fixture
def pilot() -> Protocol:
    return load_protocol(PROTOCOL_DIR / "pilot.toml")


@pytest.fixture
def paper() -> Protocol:
    return load_protocol(PROTOCOL_DIR / "agsa_paper.toml")


@pytest.fixture
def study_store(tmp_path: Path):
    store = StudyStore(tmp_path / "study.sqlite")
    yield store
    store.close()
