"""One condition or practice block on the study database, built once for the headless session
and the app.

``open_block`` builds the block from the AGSA core (``Trainer`` -> ``make_agents`` ->
``InteractionLoop``, seed ``session seed * 1000 + block index``), loads the plan's checkpoint
into the trainer *and* the loop (the step count continues from it), and puts the block's
``BlockRunner`` (agsa/block.py: the schedule) over it with ``StoreHooks``: the runner's
training-log rows go to ``training_progress``, its checkpoints to ``checkpoint_dir`` and the
``checkpoints`` table (name, sha256). ``evaluation_summary`` is the one form of a held-out
evaluation stored in ``evaluations``.

The headless session runs the block with ``runner.run()`` and updates inline; the app ticks
the loop from its timer, hands the runner each tick's events, and runs the updates on its
worker thread (``runner.updates``).
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agsa.block import BlockHooks, BlockRunner, BlockSchedule
from agsa.conditions import Condition, get_condition
from agsa.config import AGSAConfig
from agsa.evaluation import EvalSummary
from agsa.loop import InteractionLoop
from agsa.trainer import Trainer
from app.core.protocol import Protocol
from app.core.recorder import Recorder
from app.core.session import BlockPlan
from app.core.storage import StudyStore

log = logging.getLogger("app.core.study_block")


def evaluation_summary(s: EvalSummary) -> dict[str, Any]:
    """A held-out evaluation as the ``evaluations`` table stores it (Table 4 'Testing')."""
    return {"episodes": s.episodes, "return_mean": s.episodic_return, "return_std": s.episodic_return_std,
            "cost_mean": s.episodic_cost, "cost_std": s.episodic_cost_std, "success_rate": s.success_rate,
            "route_completion_mean": s.route_completion}


class StoreHooks(BlockHooks):
    """The block runner's log rows and checkpoints, into the study database."""

    def __init__(self, store: StudyStore, session_id: int, participant_id: str, plan: BlockPlan,
                 trainer: Trainer, loop: InteractionLoop, checkpoint_dir: Path) -> None:
        self.store, self.session_id, self.participant_id, self.plan = store, session_id, participant_id, plan
        self.trainer, self.loop, self.checkpoint_dir = trainer, loop, Path(checkpoint_dir)
        self.on_events: Callable[[list[Any]], None] | None = None
        """Optional: called with each loop call's events (the headless crash hook)."""

    def events(self, events: list[Any]) -> None:
        if self.on_events is not None:
            self.on_events(events)

    def log(self, env_step: int, stats: dict[str, float]) -> None:
        if stats:
            assert self.plan.block_id is not None
            self.store.add_training_progress(self.plan.block_id, env_step, stats)

    def checkpoint(self) -> None:
        self.save_checkpoint()

    def save_checkpoint(self) -> int:
        """Checkpoint the block (at an episode boundary) and register it; returns the checkpoint id."""
        from agsa.checkpoint import save_checkpoint

        plan, step = self.plan, self.loop.stats.env_steps
        assert plan.block_id is not None
        name = f"{self.participant_id}_ses{self.session_id}_b{plan.index}_a{plan.attempt}_{step}.pt"
        path = save_checkpoint(self.checkpoint_dir / name, self.trainer, self.loop)
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        return self.store.add_checkpoint(plan.block_id, step, path, [self.session_id], sha256=digest)


@dataclass
class StudyBlock:
    """What runs one block: the core objects, the plan (with its database id) and the schedule."""

    plan: BlockPlan
    condition: Condition
    cfg: AGSAConfig
    trainer: Trainer
    loop: InteractionLoop
    recorder: Recorder
    runner: BlockRunner
    hooks: StoreHooks

    @property
    def train(self) -> bool:
        """False for practice: its data is never trained on."""
        return self.runner.schedule.train

    @property
    def human_gated(self) -> bool:
        return self.condition.human_gated

    def final_checkpoint(self) -> int | None:
        """The block-end checkpoint before the held-out evaluation (only at an episode boundary)."""
        return self.hooks.save_checkpoint() if self.train and self.loop.at_episode_boundary else None


def open_block(store: StudyStore, protocol: Protocol, session_id: int, participant_id: str, plan: BlockPlan,
               env: Any, participant: Any, seed: int, checkpoint_dir: Path, checkpoint_every: int, *,
               inline: bool, on_bad_checkpoint: Callable[[dict[str, Any], Exception], None] | None = None,
               ) -> StudyBlock:
    """Build a started block (``plan.block_id`` set). ``inline``: updates on the caller's thread; else
    the caller sets ``block.runner.updates`` (the app's worker) or leaves it None (no training).

    A checkpoint that cannot be loaded raises, unless ``on_bad_checkpoint(row, exc)`` is given: then it
    is called and the block restarts from scratch (the app: loudly, with a note).
    """
    assert plan.block_id is not None
    cond = get_condition(protocol.condition(plan.condition).method_name)
    cfg = cond.config(protocol.agsa_config(plan.condition))
    block_seed = seed * 1000 + plan.index
    trainer = Trainer(env.obs_dim, env.act_dim, cfg, cond, block_seed)
    loop = InteractionLoop(env, trainer.make_agents(block_seed), trainer.buffers, cfg, participant, cond)
    if plan.checkpoint:
        from agsa.checkpoint import load_checkpoint

        try:
            load_checkpoint(plan.checkpoint["path"], trainer, loop)
        except Exception as exc:
            if on_bad_checkpoint is None:
                raise
            on_bad_checkpoint(plan.checkpoint, exc)
    train = plan.kind == "condition"
    schedule = BlockSchedule(env_steps=plan.env_steps, updates_per_step=cfg.schedule.updates_per_step, train=train,
                             checkpoint_every=checkpoint_every)
    hooks = StoreHooks(store, session_id, participant_id, plan, trainer, loop, checkpoint_dir)
    runner = BlockRunner.inline(loop, trainer, schedule, hooks) if inline else BlockRunner(loop, schedule, None, hooks)
    recorder = Recorder(store, plan.block_id)
    return StudyBlock(plan, cond, cfg, trainer, loop, recorder, runner, hooks)
