"""`main.py simulate` end to end on real MetaDrive, for a few hundred steps (CLI, files, fields)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_simulate_writes_metrics_curve_and_checkpoint(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "main.py", "simulate", "--condition", "agsa", "--participant", "expert-medium",
           "--env-steps", "300", "--seed", "0", "--out", str(out), "--eval-every", "0",
           "--test-episodes", "1", "--no-progress",
           # small networks keep the smoke test cheap; the algorithm is unchanged
           "--set", "learner.hidden=[64, 64]", "--set", "gating.hidden=[64, 64]", "--set", "reward_model.hidden=[64, 64]",
           "--set", "learner.learning_starts=64", "--set", "gating.learning_starts=64"]
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)
    assert res.returncode == 0, res.stderr[-2000:]
    m = json.loads((out / "metrics.json").read_text())
    assert (m["condition"], m["participant"], m["seed"], m["env_steps"]) == ("agsa", "expert-medium", 0, 300)
    t = m["train"]
    for key in ("human_involvement_steps", "human_attention_rate", "takeovers", "total_safety_cost"):
        assert key in t
    assert 0 <= t["human_attention_rate"] <= 1 and t["human_involvement_steps"] == t["human_control_steps"]
    assert t["human_attention_rate"] == pytest.approx(t["human_involvement_steps"] / 300)
    assert t["updates"] == 300 and t["buffer_sizes"]["d_l"] + t["buffer_sizes"]["d_h"] <= 300
    for block in ("test", "participant_alone"):
        b = m[block]
        assert b["episodes"] == 1
        for key in ("episodic_return", "episodic_cost", "success_rate"):
            assert key in b and key + "_std" in b
    assert m["config"]["learner"]["hidden"] == [64, 64]
    rows = list(csv.DictReader((out / "learning_curve.csv").open()))
    assert rows and int(rows[-1]["env_step"]) == 300
    # The final evaluation's one episode, on the protocol's first test map, as the summary counts it.
    (episode,) = list(csv.DictReader((out / "test_episodes.csv").open()))
    assert int(episode["env_step"]) == 300 and int(episode["map_seed"]) == m["env_config"]["test_maps"]["start_seed"]
    assert float(episode["episodic_return"]) == pytest.approx(m["test"]["episodic_return"])
    assert (out / "checkpoint.pt").stat().st_size > 10_000
    assert "results in" in res.stdout
    # The run is recorded in the study database too (OUT/study.sqlite by default).
    from app.core.storage import StudyStore

    store = StudyStore(out / "study.sqlite")
    try:
        block = store.blocks(m["database"]["session_id"])[0]
        assert block["status"] == "completed" and len(store.steps(block["block_id"])) == 300
        assert len(store.takeovers(block["block_id"])) == t["takeovers"]
    finally:
        store.close()


def test_simulate_rejects_bad_input(tmp_path, capsys):
    from main import main

    base = ["simulate", "--env-steps", "10", "--out", str(tmp_path / "x")]
    for extra, needle in ((["--condition", "nope"], "unknown condition"),
                          (["--participant", "nobody"], "unknown participant profile"),
                          (["--set", "learner.nope=1"], "learner.nope"),
                          (["--protocol", str(tmp_path / "missing.toml")], "file not found")):
        assert main(base + extra) == 2
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err, err
    assert not (tmp_path / "x").exists()  # nothing written for a refused run
