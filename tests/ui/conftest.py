"""Qt tests run on the offscreen platform (tests/conftest.py sets it); shared fixtures here."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.ui.training_worker import LIVE_THREADS

PILOT = Path(__file__).resolve().parents[2] / "study_protocols" / "pilot.toml"

TEST_PROTOCOL = """
[study]
name = "uitest"
version = "1"
participant_id_pattern = "^P[0-9]{3,6}$"

[[conditions]]
name = "agsa"
label = "AGSA"
# A gate biased towards intervening, so a short block has several takeovers.
overrides = { options = { q_init_bias = 5.0 } }

[[conditions]]
name = "pvp"
label = "PVP"

[order]
scheme = "fixed"
fixed = ["agsa", "pvp"]

[environment]
horizon = 300
control_hz = 40.0

[latency]
# A small constant delay, so the step rows' latency columns are checked with a known value.
distribution = "constant"
mean_ms = 25.0

[environment.train_maps]
start_seed = 100
num_scenarios = 3

[environment.test_maps]
start_seed = 1000
num_scenarios = 2

[blocks]
env_steps = 50
practice_steps = 10
test_episodes = 1
break_between_blocks_s = 1.0
checkpoint_every = 30

[texts]
consent = "assets/consent_v1.md"
consent_version = "1"
instructions = "assets/instructions_v1.md"

[questionnaires]
after_block = ["agsa3item"]
"""


@pytest.fixture(autouse=True)
def no_thread_left_running():
    """Fail any test that leaves a training QThread running (napari's fixture idea)."""
    yield
    running = [t for t in list(LIVE_THREADS) if t.running]
    for t in running:
        t.stop()
    assert not running, f"{len(running)} training thread(s) left running"


@pytest.fixture
def protocol_file(tmp_path: Path) -> Path:
    p = tmp_path / "uitest.toml"
    p.write_text(TEST_PROTOCOL, encoding="utf-8")
    return p


@pytest.fixture
def store(tmp_path: Path):
    from app.core.storage import StudyStore

    s = StudyStore(tmp_path / "study.sqlite")
    yield s
    s.close()


@pytest.fixture
def themed(qapp):
    from app.ui import theme

    theme.apply(qapp)
    return qapp
