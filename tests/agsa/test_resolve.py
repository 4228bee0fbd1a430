"""One configuration step (agsa/resolve.py): defaults, the condition's switches, the protocol, then --set;
the last wins, every entry point resolves once, and the run records who set what."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from agsa.config import AGSAConfig, ConfigError, with_overrides
from agsa.gating import epsilon_at
from agsa.resolve import config_diff, resolve_config
from app.core.commands.simulate import parse_sets, resolve_configs
from app.core.protocol import load_protocol
from tests.agsa.helpers import build, small_config
from tests.agsa.toy import ChainEnv

ROOT = Path(__file__).resolve().parents[2]
BENCHMARK = ROOT / "study_protocols" / "benchmark.toml"
SETS = ["options.epsilon_start=0.1", "options.missed_takeover_penalty=0.5"]


def test_set_beats_the_conditions_switches():
    # agsa-selective's own switches are epsilon_start 0.3 and missed_takeover_penalty 1.0.
    r = resolve_config("agsa-selective", ("--set", parse_sets(SETS)))
    assert (r.cfg.options.epsilon_start, r.cfg.options.missed_takeover_penalty) == (0.1, 0.5)
    assert r.cfg.options.epsilon_end == 0.05  # the condition's other switches stay
    assert r.sources["options.epsilon_start"] == "--set"
    assert r.sources["options.epsilon_end"] == "condition agsa-selective"


def test_the_order_is_defaults_condition_protocol_set():
    r = resolve_config("agsa-selective", ("protocol", {"options": {"epsilon_start": 0.2, "epsilon_end": 0.01}}),
                       ("--set", {"options.epsilon_start": 0.1}))
    assert (r.cfg.options.epsilon_start, r.cfg.options.epsilon_end) == (0.1, 0.01)
    assert (r.sources["options.epsilon_start"], r.sources["options.epsilon_end"]) == ("--set", "protocol")
    # A field set back to its default is no longer a difference, so it has no source.
    back = resolve_config("agsa-selective", ("--set", {"options.epsilon_start": 0.0}))
    assert back.cfg.options.epsilon_start == 0.0 and "options.epsilon_start" not in back.sources
    assert set(back.sources) == set(config_diff(back.cfg))


def test_a_protocol_beats_the_conditions_switches_and_set_beats_the_protocol(tmp_path: Path):
    text = BENCHMARK.read_text().replace(
        'name = "agsa-selective"\n', 'name = "agsa-selective"\noverrides = { options = { epsilon_start = 0.2 } }\n', 1)
    proto = tmp_path / "p.toml"
    proto.write_text(text)
    method, r, _ = resolve_configs(proto, "agsa-selective")
    assert method == "agsa-selective" and r.cfg.options.epsilon_start == 0.2
    assert r.cfg.options.missed_takeover_penalty == 1.0
    _, r, _ = resolve_configs(proto, "agsa-selective", SETS)
    assert (r.cfg.options.epsilon_start, r.cfg.options.missed_takeover_penalty) == (0.1, 0.5)


def test_the_gate_explores_with_the_set_epsilon_at_step_0():
    # Today's code applied agsa-selective's switches again inside the loop and trainer: epsilon 0.3.
    env = ChainEnv()
    resolved = resolve_config("agsa-selective", ("test", small_config()), ("--set", parse_sets(SETS)))
    trainer, loop, _ = build(env, resolved, "agsa-selective")
    assert trainer.cfg.options.epsilon_start == 0.1 and loop.cfg.options.missed_takeover_penalty == 0.5
    gate = loop.agents.gate
    assert epsilon_at(gate.options, 0) == pytest.approx(0.1)
    # And in behaviour: over many decisions at step 0 the gate explores at rate epsilon(0).
    obs = np.zeros(env.obs_dim, np.float32)
    act = np.zeros(env.act_dim, np.float32)
    explored = [gate.decide(obs, act, 0).explored for _ in range(4000)]
    assert np.mean(explored) == pytest.approx(0.1, abs=0.02)


def test_a_plain_config_is_resolved_above_the_condition():
    cfg = with_overrides(small_config(), {"options": {"epsilon_start": 0.1}})
    trainer, loop, _ = build(ChainEnv(), cfg, "agsa-selective")
    assert trainer.cfg.options.epsilon_start == 0.1
    assert trainer.cfg.options.missed_takeover_penalty == 1.0  # left at its default: the condition's switch
    assert trainer.cfg.learner.batch_size == 32


def test_a_config_resolved_for_another_condition_is_refused():
    with pytest.raises(ValueError, match="resolved for condition 'agsa'"):
        build(ChainEnv(), resolve_config("agsa"), "agsa-selective")


def test_a_bad_set_names_its_layer():
    with pytest.raises(ConfigError, match="--set: 'options.eval_centred' must be bool"):
        resolve_config("agsa", ("--set", parse_sets(["options.eval_centred=maybe"])))


@pytest.mark.slow
def test_simulate_records_the_resolved_config_and_who_set_it(tmp_path: Path):
    import subprocess
    import sys

    out = tmp_path / "run"
    # A protocol condition of its own name run by agsa-selective: metrics.json names both.
    protocol = tmp_path / "hopper.toml"
    text = (ROOT / "study_protocols" / "hopper.toml").read_text().replace('"bcva"]', '"bcva", "sel-copy"]')
    protocol.write_text(text + '\n[[conditions]]\nname = "sel-copy"\nmethod = "agsa-selective"\nlearner = "sac"\n')
    cmd = [sys.executable, str(ROOT / "main.py"), "simulate", "--condition", "sel-copy", "--profile",
           "hopper-medium", "--protocol", str(protocol), "--env-steps", "40",
           "--test-episodes", "1", "--eval-every", "0", "--no-progress", "--db", "none", "--out", str(out),
           "--set", SETS[0], "--set", SETS[1], "--set", "learner.hidden=[16, 16]",
           "--set", "learner.learning_starts=16", "--set", "learner.batch_size=16"]
    subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True, timeout=300)
    m = json.loads((out / "metrics.json").read_text())
    assert (m["condition"], m["protocol_condition"]) == ("agsa-selective", "sel-copy")
    assert m["config"]["options"]["epsilon_start"] == 0.1 and m["config"]["options"]["missed_takeover_penalty"] == 0.5
    assert m["config_set_by"]["options.epsilon_start"] == "--set"
    assert m["config_set_by"]["options.epsilon_end"] == "condition agsa-selective"
    assert m["config_set_by"]["learner.algo"].startswith("protocol condition")  # hopper.toml: SAC
    run = json.loads((out / "run.json").read_text())
    assert run["settings"]["options.epsilon_start"] == 0.1 and run["config_set_by"] == m["config_set_by"]
    # Resuming the folder with other settings is another run, refused.
    cmd2 = [c if c != SETS[0] else "options.epsilon_start=0.2" for c in cmd]
    r = subprocess.run(cmd2, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "holds another run" in r.stderr


def test_benchmark_protocol_uses_no_old_keys():
    proto = load_protocol(BENCHMARK)
    assert proto.condition("agsa-budget").resolved().cfg.options.takeover_budget == 0.4
    assert AGSAConfig() != proto.condition("agsa-budget").resolved().cfg


def test_a_grid_is_resumed_from_another_worktree_with_the_same_protocol_file(tmp_path: Path):
    """grid.json pins the protocol by its contents: the same file at another path (a new worktree) resumes the
    grid; another file at either path is refused, naming the protocol. A grid.json from before the digest was kept
    compares with the file still at its path."""
    from agsa.errors import UserError
    from app.core.grid.cells import grid_settings, pin_settings

    text = (Path(__file__).parents[2] / "study_protocols" / "benchmark.toml").read_text()
    a, b = tmp_path / "wt-a" / "p.toml", tmp_path / "wt-b" / "p.toml"
    for f in (a, b):
        f.parent.mkdir()
        f.write_text(text)
    out = tmp_path / "grid"

    def settings(protocol: Path) -> dict:  # as `main.py benchmark` makes them
        return grid_settings(argparse.Namespace(protocol=protocol, env_steps=10, test_episodes=2, eval_every=5,
                                                eval_episodes=1, set=[], checkpoint_every=5),
                             load_protocol(protocol).sha256)

    pin_settings(out, settings(a))
    pin_settings(out, settings(b))  # the same contents elsewhere: the same grid
    b.write_text(text + "\n# edited\n")
    with pytest.raises(UserError, match="protocol: .*wt-a.* there, .*wt-b.* now, not the same file contents"):
        pin_settings(out, settings(b))
    legacy = {k: v for k, v in json.loads((out / "grid.json").read_text()).items() if k != "protocol_sha256"}
    (out / "grid.json").write_text(json.dumps(legacy))
    with pytest.raises(UserError, match="not the same file contents"):
        pin_settings(out, settings(b))
    b.write_text(text)
    pin_settings(out, settings(b))
    a.unlink()  # the old file gone and no digest kept: nothing to compare with, so refused
    with pytest.raises(UserError, match="not the same file contents"):
        pin_settings(out, settings(b))


def test_a_grid_made_before_the_grouped_keys_is_read_in_todays_keys(tmp_path: Path):
    from agsa.errors import UserError
    from app.core.grid.cells import pin_settings, stored_sets

    old = {"set": ["gating.eval_centred=true", "learner.lr=1e-3"]}  # no set_version: written before the rename
    assert stored_sets(old) == ["options.eval_centred=true", "learner.lr=1e-3"]
    with pytest.raises(UserError, match="was renamed to 'options.eval_centred'"):
        stored_sets({**old, "set_version": 2})
    # The same grid resumed with the new keys is the same grid, not "made with other settings".
    (tmp_path / "grid.json").write_text(json.dumps({"protocol": "p", "env_steps": 10, **old}))
    pin_settings(tmp_path, {"protocol": "p", "env_steps": 10, "set": ["options.eval_centred=true", "learner.lr=1e-3"],
                            "set_version": 2})
    with pytest.raises(UserError, match="other settings"):
        pin_settings(tmp_path, {"protocol": "p", "env_steps": 10, "set": ["options.eval_centred=false"],
                                "set_version": 2})
