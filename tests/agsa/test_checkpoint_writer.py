"""A checkpoint is the state at its snapshot, however long its write takes (issue 12).

The app takes the snapshot on the interface thread and writes it on the checkpoint writer's
thread while the training thread keeps updating the networks and the loop keeps stepping. The
write is held here until both have moved on, so a snapshot that still shared tensors or the
loop's statistics with the run would be written with their later values.
"""

from __future__ import annotations

import copy
import threading
import time
from typing import Any

import numpy as np
import pytest
import torch

from agsa.checkpoint import CheckpointWriter, load_checkpoint, snapshot
from tests.agsa.helpers import ChainEnv, ChainParticipant, build, run_steps, small_config


def _run_to_boundary():
    env = ChainEnv(length=12, danger=(5, 6, 7), seed=3)
    cfg = small_config(learner={"learning_starts": 16, "batch_size": 16})
    trainer, loop, _ = build(env, cfg, seed=7, participant=ChainParticipant(env, seed=7))
    run_steps(trainer, loop, 100)
    while not loop.at_episode_boundary:
        run_steps(trainer, loop, 1)
    return trainer, loop


def _equal(a: Any, b: Any, where: str = "") -> bool:
    """Deep equality over the nested dicts, lists, tensors and arrays of a checkpoint."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k], f"{where}.{k}") for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return bool(a == b)


def test_a_checkpoint_written_while_training_goes_on_is_the_snapshot(tmp_path, monkeypatch):
    trainer, loop = _run_to_boundary()
    # The state at the boundary, copied by hand while nothing else runs: what the file must hold.
    expected_trainer = copy.deepcopy(trainer.state_dict())
    expected_stats = (loop.stats.env_steps, loop.stats.takeovers, loop.episode)
    expected_policy = {k: v.clone() for k, v in loop.agents.policy.state_dict()["actor"].items()}

    moved_on = threading.Event()
    real_save = torch.save

    def held_save(obj, f, *a, **kw):  # the write starts only after the run has changed everything
        assert moved_on.wait(30), "the run did not move on"
        real_save(obj, f, *a, **kw)

    monkeypatch.setattr(torch, "save", held_save)
    writer = CheckpointWriter(background=True)
    written: list[Any] = []
    ticket = writer.submit(tmp_path / "c.pt", snapshot(trainer, loop), written.append)

    stop = threading.Event()

    def train() -> None:  # the app's training thread: updates under the trainer's lock, flat out
        while not stop.is_set():
            trainer.train(1)

    trainer_thread = threading.Thread(target=train)
    trainer_thread.start()
    try:
        run_steps(trainer, loop, 30, train=False)  # the interface thread goes on stepping
        loop.load_weights(trainer.publish())
        while trainer.updates < expected_trainer["updates"] + 20:
            time.sleep(0.01)
    finally:
        stop.set()
        trainer_thread.join()
    live = trainer.state_dict()
    assert not _equal(live["learner"], expected_trainer["learner"])  # the networks did change meanwhile
    assert loop.stats.env_steps > expected_stats[0]
    writer.poll()
    assert not written  # not handed back before it is written
    moved_on.set()
    writer.wait(ticket)
    writer.close()

    (w,) = written
    assert w.path == tmp_path / "c.pt" and w.thread.startswith("agsa-checkpoint")
    assert not (tmp_path / "c.pt.tmp").exists()
    payload = torch.load(w.path, map_location="cpu", weights_only=False)  # noqa: S614 - our own test file
    assert _equal(payload["trainer"], expected_trainer)
    assert (payload["loop"]["stats"].env_steps, payload["loop"]["stats"].takeovers,
            payload["loop"]["episode"]) == expected_stats
    assert _equal(payload["loop"]["policy"]["actor"], expected_policy)
    # And it loads into a fresh run as the state at the boundary.
    fresh, fresh_loop = build(ChainEnv(length=12, danger=(5, 6, 7), seed=3), small_config(
        learner={"learning_starts": 16, "batch_size": 16}), seed=7)[:2]
    load_checkpoint(w.path, fresh, fresh_loop)
    assert fresh_loop.stats.env_steps == expected_stats[0] and fresh.updates == expected_trainer["updates"]


def test_the_synchronous_writer_writes_at_once_on_the_callers_thread(tmp_path):
    trainer, loop = _run_to_boundary()
    writer = CheckpointWriter(background=False)
    written: list[Any] = []
    writer.submit(tmp_path / "c.pt", snapshot(trainer, loop), written.append)
    assert (tmp_path / "c.pt").is_file() and writer.pending == 1  # written; handed back at the next poll
    writer.poll()
    assert [w.thread for w in written] == [threading.current_thread().name]
    writer.close()
    with pytest.raises(RuntimeError, match="closed"):
        writer.submit(tmp_path / "d.pt", snapshot(trainer, loop), written.append)


def test_a_failed_write_leaves_no_file_and_raises_on_the_callers_thread(tmp_path, monkeypatch):
    """Without ``on_error`` (the study block passes one: tests/app/test_checkpoint_store.py)."""
    trainer, loop = _run_to_boundary()
    real_save = torch.save

    def torn_save(obj, f, *a, **kw):  # a full disk: part of the file, then an error
        f.write(b"PK\x03\x04 half a checkpoint")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", torn_save)
    writer = CheckpointWriter(background=True)
    written: list[Any] = []
    ticket = writer.submit(tmp_path / "c.pt", snapshot(trainer, loop), written.append)
    with pytest.raises(OSError, match="No space"):
        writer.wait(ticket)
    assert not written and list(tmp_path.iterdir()) == []
    monkeypatch.setattr(torch, "save", real_save)
    writer.submit(tmp_path / "c.pt", snapshot(trainer, loop), written.append)  # the next one works
    writer.close()
    assert [w.path.name for w in written] == ["c.pt"] and [p.name for p in tmp_path.iterdir()] == ["c.pt"]
