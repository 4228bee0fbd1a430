"""A real study database for the replay tests: a headless AGSA session on real MetaDrive, with takeovers."""

from __future__ import annotations

from pathlib import Path

REPLAY_PROTOCOL = """
[study]
name = "replaytest"
version = "1"
participant_id_pattern = "^P[0-9]{3,6}$"

[[conditions]]
name = "agsa"
label = "AGSA"
# A gate biased towards intervening, so a short block has many takeovers.
overrides = { options = { q_init_bias = 5.0 } }

[order]
scheme = "fixed"
fixed = ["agsa"]

[environment]
horizon = 300
control_hz = 10.0

[environment.train_maps]
start_seed = 100
num_scenarios = 3
traffic_density = 0.1

[environment.test_maps]
start_seed = 1000
num_scenarios = 2

[blocks]
env_steps = 320
practice_steps = 30
test_episodes = 0
checkpoint_every = 1000

[texts]
consent = "{root}/assets/consent_v1.md"
consent_version = "1"
instructions = "{root}/assets/instructions_v1.md"

[questionnaires]
after_block = ["agsa3item"]
"""


def record_study(folder: Path, block_steps: int = 320, profile: str = "expert-medium") -> Path:
    """Record one headless session of participant P001 into ``folder/study.sqlite``; returns its path."""
    import torch

    from agsa.participants import make_participant
    from agsa.sim.env import DrivingEnv
    from app.core.headless_session import HeadlessOptions, run_session
    from app.core.protocol import load_protocol
    from app.core.storage import StudyStore

    torch.set_num_threads(1)
    folder.mkdir(parents=True, exist_ok=True)
    proto_path = folder / "replaytest.toml"
    root = Path(__file__).resolve().parents[1].as_posix()
    proto_path.write_text(REPLAY_PROTOCOL.replace("{root}", root), encoding="utf-8")
    protocol = load_protocol(proto_path)
    db = folder / "study.sqlite"
    opts = HeadlessOptions(checkpoint_dir=folder / "ckpt", block_steps=block_steps, test_episodes=0)
    with StudyStore(db) as store:
        env = DrivingEnv(protocol.env_config(), split="train", seed=0)
        try:
            run_session(store, protocol, env, make_participant(profile, seed=0), opts, participant_id="P001")
        finally:
            env.close()
    return db
