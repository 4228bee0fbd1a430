"""Test-wide settings: no screen, no sound, one torch thread per test process."""

import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("OMP_NUM_THREADS", "1")

try:
    import torch

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover - torch is a pinned dependency
    pass


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def recorded_study(tmp_path_factory):
    """A real study database recorded headless on MetaDrive (about 20 s, once per test run): P001, one
    AGSA block of 320 steps with a gate biased to take over often (tests/replay_helpers.py)."""
    from tests.replay_helpers import record_study

    return record_study(tmp_path_factory.mktemp("recorded"))
