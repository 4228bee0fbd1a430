"""The headless runner's learning curve on the chain world: one row per evaluation, no duplicates."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from agsa.config import RunConfig
from agsa.errors import UserError
from agsa.runner import SimulationSpec, run_simulation
from tests.agsa.helpers import small_config
from tests.agsa.toy import ChainEnv, ChainParticipant

LENGTH = 10
"""Cells of the chain: with no danger cell every episode lasts exactly LENGTH - 1 env steps."""


class EvalChainEnv(ChainEnv):
    """The chain world with the bits of DrivingEnv the runner's evaluation uses."""

    cfg = SimpleNamespace(test_maps=SimpleNamespace(start_seed=1000, num_scenarios=2))

    def __init__(self) -> None:
        super().__init__(length=LENGTH, danger=(), seed=0)
        self.split = "train"

    def use_split(self, split: str) -> None:
        self.split = split

    def close(self) -> None:
        pass


def _run(out: Path, env_steps: int, resume: Path | None = None) -> list[dict[str, str]]:
    env = EvalChainEnv()
    run = RunConfig(eval_every=10, eval_episodes=2, final_eval_episodes=3, participant_episodes=1)
    spec = SimulationSpec(condition="agsa", participant="toy", env_steps=env_steps, seed=0, out_dir=out,
                          cfg=small_config(), run=run, progress=False, resume=resume)
    m = run_simulation(spec, env=env, participant_factory=lambda seed: ChainParticipant(env, seed=seed))
    assert m["env_steps"] == env_steps
    return list(csv.DictReader((out / "learning_curve.csv").open()))


def test_budget_ending_at_an_episode_boundary_gives_one_final_row(tmp_path: Path) -> None:
    # Episodes end at 9, 18, 27: the evaluation due since step 20 falls on the budget's last
    # boundary (27), where the final evaluation runs too. It must be written once, as the final one.
    rows = _run(tmp_path / "run", 3 * (LENGTH - 1))
    steps = [int(r["env_step"]) for r in rows]
    assert steps == [18, 27], steps
    assert [int(r["test_episodes"]) for r in rows] == [2, 3]  # periodic, then final (final_eval_episodes)


def test_resuming_a_finished_run_does_not_repeat_its_final_row(tmp_path: Path) -> None:
    out = tmp_path / "run"
    first = _run(out, 3 * (LENGTH - 1))
    again = _run(out, 3 * (LENGTH - 1), resume=out / "checkpoint.pt")  # e.g. a benchmark cell rerun
    steps = [int(r["env_step"]) for r in again]
    assert steps == [int(r["env_step"]) for r in first] == [18, 27], steps
    assert len({r["env_step"] for r in again}) == len(again)


def test_every_test_episode_is_on_disk_with_its_map_and_the_curve_is_their_mean(tmp_path: Path) -> None:
    """test_episodes.csv: each evaluation's episodes on the first N test maps in order, whose means are the curve's
    row; a finished run rerun from its checkpoint does not repeat them."""
    out = tmp_path / "run"
    curve = _run(out, 3 * (LENGTH - 1))
    episodes = list(csv.DictReader((out / "test_episodes.csv").open()))
    assert [(int(e["env_step"]), int(e["map_seed"])) for e in episodes] == [
        (18, 1000), (18, 1001), (27, 1000), (27, 1001), (27, 1000)]  # 2 per evaluation, 3 at the end; 2 test maps
    for row in curve:
        mine = [e for e in episodes if e["env_step"] == row["env_step"]]
        assert len(mine) == int(row["test_episodes"])
        assert sum(float(e["episodic_return"]) for e in mine) / len(mine) == pytest.approx(
            float(row["test_episodic_return"]))
        assert sum(int(e["success"]) for e in mine) / len(mine) == pytest.approx(float(row["test_success_rate"]))
        assert all(int(e["length"]) > 0 for e in mine)
    _run(out, 3 * (LENGTH - 1), resume=out / "checkpoint.pt")
    assert list(csv.DictReader((out / "test_episodes.csv").open())) == episodes


def test_a_resumed_run_still_reports_the_prior_data_its_buffer_started_with(tmp_path: Path, monkeypatch) -> None:
    """metrics.json's prior_data comes from the run's first process (the buffer in the checkpoint holds the data;
    the resumed process does not collect it again), not None."""
    import agsa.runner as runner

    record = {"episodes": 1, "transitions": 0, "mean_return": 1.5}
    calls = []
    # The chain world has no reference expert to collect with; the collection itself is tested on Hopper
    # (tests/agsa/test_reference_protocol.py). Here only what the runner keeps of its record.
    monkeypatch.setattr(runner, "fill_prior_data", lambda env, p, d_l, episodes: calls.append(episodes) or record)

    def run(out: Path, env_steps: int, resume: Path | None = None) -> dict:
        env = EvalChainEnv()
        spec = SimulationSpec(condition="agsa", participant="toy", env_steps=env_steps, seed=0, out_dir=out,
                              cfg=small_config(options={"prior_expert_episodes": 1}), progress=False, resume=resume,
                              run=RunConfig(eval_every=0, final_eval_episodes=1, participant_episodes=1))
        return run_simulation(spec, env=env, participant_factory=lambda seed: ChainParticipant(env, seed=seed))

    first = run(tmp_path / "a", 2 * (LENGTH - 1))  # ends at an episode boundary: its checkpoint can be extended
    assert first["prior_data"] == record and calls == [1]
    resumed = run(tmp_path / "b", 3 * (LENGTH - 1), resume=tmp_path / "a" / "checkpoint.pt")
    assert calls == [1]  # not collected again
    assert resumed["env_steps"] == 3 * (LENGTH - 1) and resumed["prior_data"] == record
    # The throughput counts both processes' seconds against all the run's steps: the checkpoints carry the
    # training clock (unrounded there; metrics.json rounds it to 0.01 s).
    import torch

    def clock(run: str) -> float:
        return torch.load(tmp_path / run / "checkpoint.pt", weights_only=False)["extra"]["clock"]["train"]

    assert clock("b") > clock("a") > 0
    t2 = resumed["throughput"]
    assert t2["timed_from_env_step"] == 0 and t2["train_wall_seconds"] == round(clock("b"), 2)
    sps, secs = t2["env_steps_per_second"], t2["train_wall_seconds"]
    assert abs(sps * secs - 3 * (LENGTH - 1)) <= sps * 0.005


def test_participant_alone_scores_are_reused_only_under_the_same_settings(tmp_path: Path) -> None:
    cache = tmp_path / "alone" / "toy__s0.json"

    def run(out: Path, episodes: int) -> dict:
        env = EvalChainEnv()
        spec = SimulationSpec(condition="agsa", participant="toy", env_steps=LENGTH - 1, seed=0, out_dir=out,
                              cfg=small_config(), progress=False, participant_alone_cache=cache,
                              run=RunConfig(eval_every=100, final_eval_episodes=1, participant_episodes=episodes))
        return run_simulation(spec, env=env, participant_factory=lambda seed: ChainParticipant(env, seed=seed))

    first = run(tmp_path / "a", 1)
    stored = json.loads(cache.read_text())
    assert stored["summary"] == first["participant_alone"]
    stored["summary"]["episodic_return"] = -12345.0  # a marker the toy world can never score
    cache.write_text(json.dumps(stored))
    assert run(tmp_path / "b", 1)["participant_alone"]["episodic_return"] == -12345.0
    assert run(tmp_path / "c", 2)["participant_alone"]["episodic_return"] != -12345.0  # other settings: rescored
    assert json.loads(cache.read_text())["key"]["episodes"] == 2


def test_every_run_writes_its_dynamics_instruments(tmp_path: Path) -> None:
    """train_log.csv carries the window figures, takeovers.csv every takeover with its truth, and a figure."""
    import agsa.runner as runner

    env = ChainEnv(length=12, danger=(5, 6, 7), seed=0)
    env.cfg = EvalChainEnv.cfg
    env.use_split = lambda split: None
    env.close = lambda: None
    old = runner.TRAIN_LOG_EVERY
    runner.TRAIN_LOG_EVERY = 50
    try:
        spec = SimulationSpec(condition="agsa", participant="toy", env_steps=300, seed=0, out_dir=tmp_path,
                              cfg=small_config(), run=RunConfig(eval_every=0, final_eval_episodes=1,
                                                                participant_episodes=1), progress=False)
        m = run_simulation(spec, env=env, participant_factory=lambda seed: ChainParticipant(env, seed=seed))
    finally:
        runner.TRAIN_LOG_EVERY = old
    log = list(csv.DictReader((tmp_path / "train_log.csv").open()))
    assert len(log) >= 5
    for field in ("window_takeovers", "window_truly_needed", "window_penalised_share", "mean_stretch",
                  "gate_gap_mean", "gate_gap_positive", "learner_progress"):
        assert field in log[0]
    assert sum(int(r["window_takeovers"]) for r in log) <= m["train"]["takeovers"]
    takeovers = list(csv.DictReader((tmp_path / "takeovers.csv").open()))
    assert len(takeovers) >= m["train"]["takeovers"] - 1  # the last one may still be open at the budget
    # The toy participant's truth is its danger cells; its answers are exact (eval_flip = 0).
    assert all(r["evaluation"] == r["evaluation_truth"] for r in takeovers)
    assert (tmp_path / "diagnostics.png").stat().st_size > 10_000
    assert m["train"]["truly_needed_rate"] == m["train"]["judged_needed_rate"]
    json.dumps(m)  # metrics stay JSON


def test_a_final_checkpoint_written_mid_episode_cannot_be_extended(tmp_path: Path) -> None:
    # The budget (31) ends 4 steps into the fourth episode: the last checkpoint has no loop state.
    # Extending from it would restart the step count with trained networks; it must be refused.
    out = tmp_path / "run"
    _run(out, 3 * (LENGTH - 1) + 4)
    with pytest.raises(UserError, match="final checkpoint of a finished run"):
        _run(tmp_path / "longer", 6 * (LENGTH - 1), resume=out / "checkpoint.pt")


def test_a_resumed_run_keeps_its_train_log_columns(tmp_path: Path, monkeypatch) -> None:
    """A run resumed by a version that logs more figures appends rows under the file's own header."""
    import agsa.runner as runner

    monkeypatch.setattr(runner, "TRAIN_LOG_EVERY", 5)
    out = tmp_path / "run"
    _run(out, 3 * (LENGTH - 1))
    path = out / "train_log.csv"
    rows = list(csv.reader(path.open(newline="")))
    keep = [i for i, f in enumerate(rows[0]) if not f.startswith("window_decision")]  # as an older version wrote it
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows([[r[i] for i in keep] for r in rows])
    _run(out, 6 * (LENGTH - 1), resume=out / "checkpoint.pt")
    again = list(csv.reader(path.open(newline="")))
    assert again[0] == [rows[0][i] for i in keep] and len(again) > len(rows)
    assert all(len(r) == len(keep) for r in again)
