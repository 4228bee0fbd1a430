"""One block of a study, scheduled: the one place that says when training, publishing,
logging, checkpoints and evaluations happen.

``main.py simulate`` (agsa/runner.py), the headless session (app/core/headless_session.py)
and the app (app/ui/session_flow.py, driving_controller.py) all drive a ``BlockRunner``. The
loop's caller hands it the events of every loop call (``after``); the runner then

- owes ``updates_per_step`` gradient updates per env step (fractions carry over) and hands
  whole ones to ``Updates``, the executor that runs them: inline (``InlineUpdates``: headless,
  and the app's synchronous mode) or the app's worker thread (``TrainingWorker``);
- publishes the trainer's weights to the acting side every ``publish_every`` env steps, after
  the updates owed for those steps (the executor does it once they have run);
- logs the latest training stats every ``log_every`` env steps (``BlockHooks.log``);
- at an episode boundary, checkpoints every ``checkpoint_every`` env steps and (at a boundary
  an env step reached) evaluates every ``eval_every`` env steps, before the budget; the final
  evaluation is the caller's (``BlockHooks.checkpoint`` / ``evaluate``). A checkpoint due while an
  evaluation is owed waits for the boundary that makes it.

Where the updates run and when a tick happens is the caller's (the app: its worker thread
and its timer); what the schedule is, is this module's. ``run()`` drives a block headless,
the simulated participant answering each prompt through the loop, one call at a time as the
app's screens do. A resumed block (the loop loaded from a
checkpoint) continues the schedule from the loop's step count.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from agsa.config import RunConfig
from agsa.events import Event, StepRecord
from agsa.loop import InteractionLoop, LoopState

TRAIN_LOG_EVERY = 250
"""Env steps per training-log row (DIR/train_log.csv, the study database's training progress)."""


@dataclass(frozen=True)
class BlockSchedule:
    """A block's schedule; every interval in env steps, 0 = never."""

    env_steps: int
    """The block's budget: the loop's ``step_limit``; the block ends in AGENT at it."""
    updates_per_step: float = 1.0
    """Gradient updates owed per env step (AGSAConfig.schedule.updates_per_step)."""
    train: bool = True
    """False (practice): nothing is trained, published, logged or checkpointed."""
    publish_every: int = RunConfig.publish_every
    """Env steps between weight copies from the trainer to the acting side (RunConfig.publish_every,
    the one default; the app's worker thread publishes on the same count)."""
    log_every: int = TRAIN_LOG_EVERY
    """Env steps between training-log rows."""
    checkpoint_every: int = 0
    """Env steps between checkpoints, taken at the next episode boundary."""
    eval_every: int = 0
    """Env steps between evaluations of the learner alone, at the next episode boundary (simulate)."""
    answer_at_budget: bool = True
    """True (study blocks): the questions of a segment the budget cut are answered before the block ends.
    False (``simulate``): the run stops at the budget with them unanswered, as its recorded figures were made."""


class Updates(Protocol):
    """Where a block's gradient updates run (inline, or the app's worker thread)."""

    def submit(self, n_updates: int, publish: bool) -> None:
        """Run ``n_updates`` more updates; if ``publish``, publish the weights once they (and all before) ran."""
        ...


class BlockHooks:
    """What the caller does at the schedule's points; every hook is optional (override what you need)."""

    def events(self, events: list[Event]) -> None:
        """The events of one loop call (after its updates were submitted)."""

    def log(self, env_step: int, stats: dict[str, float]) -> None:
        """Every ``log_every`` env steps: the latest training stats (learner, gate, reward model merged)."""

    def evaluate(self) -> None:
        """An evaluation is due (at an episode boundary, before the budget)."""

    def checkpoint(self) -> None:
        """A checkpoint is due (at an episode boundary)."""


def merged_stats(stats: Any) -> dict[str, float]:
    """A TrainStats' learner, gate and reward-model means in one dict."""
    return {**stats.learner, **stats.gate, **stats.reward_model}


class InlineUpdates:
    """Updates on the caller's thread: ``trainer.train(n)`` at once, then the weights if asked."""

    def __init__(self, trainer: Any, loop: InteractionLoop, on_stats: Callable[[Any], None]) -> None:
        self.trainer, self.loop, self.on_stats = trainer, loop, on_stats

    def submit(self, n_updates: int, publish: bool) -> None:
        if n_updates:
            self.on_stats(self.trainer.train(n_updates))
        if publish:
            self.loop.load_weights(self.trainer.publish())


def next_multiple(step: int, every: int) -> int | None:
    """The first multiple of ``every`` after ``step`` (None when ``every`` is 0: never)."""
    return (step // every + 1) * every if every > 0 else None


class BlockRunner:
    """Owns one block's schedule over an InteractionLoop and its trainer."""

    def __init__(self, loop: InteractionLoop, schedule: BlockSchedule, updates: Updates | None,
                 hooks: BlockHooks | None = None) -> None:
        self.loop = loop
        self.schedule = schedule
        self.updates = updates
        """None: nothing is trained (practice, or the app with training switched off)."""
        self.hooks = hooks or BlockHooks()
        loop.step_limit = schedule.env_steps  # a takeover at the budget is cut there: the block ends on it
        start = loop.stats.env_steps
        self._next_eval = next_multiple(start, schedule.eval_every)
        self._next_ckpt = next_multiple(start, schedule.checkpoint_every) if schedule.train else None
        self._owed = 0.0
        self._since_publish = 0
        self._since_log = 0
        self.last_stats: dict[str, float] = {}
        """The latest non-empty training stats (merged), what the next log row carries."""

    @classmethod
    def inline(cls, loop: InteractionLoop, trainer: Any, schedule: BlockSchedule,
               hooks: BlockHooks | None = None) -> BlockRunner:
        """A runner whose updates run on the caller's thread (``InlineUpdates``)."""
        runner = cls(loop, schedule, None, hooks)
        runner.updates = InlineUpdates(trainer, loop, runner.note_stats)
        return runner

    @property
    def training(self) -> bool:
        return self.schedule.train and self.updates is not None

    @property
    def at_budget(self) -> bool:
        return self.loop.stats.env_steps >= self.schedule.env_steps

    @property
    def finished(self) -> bool:
        """The block is over: at its budget, and (study blocks) back in AGENT with nothing to answer."""
        if not self.at_budget:
            return False
        return not self.schedule.answer_at_budget or self.loop.state is LoopState.AGENT

    def note_stats(self, stats: Any) -> None:
        """A TrainStats from the executor (inline at once; the app's worker on its signal)."""
        merged = merged_stats(stats)
        if merged:
            self.last_stats = merged

    def after(self, events: list[Event]) -> None:
        """Apply the schedule to the events of one loop call (step, answer, alert step)."""
        n = sum(isinstance(e, StepRecord) for e in events)
        if n and self.training:
            assert self.updates is not None
            self._owed += n * self.schedule.updates_per_step
            k = int(self._owed)
            self._owed -= k
            self._since_publish += n
            publish = self._since_publish >= self.schedule.publish_every
            if publish:
                self._since_publish = 0
            self.updates.submit(k, publish)
        self.hooks.events(events)
        if n:
            self._since_log += n
            if self.schedule.train and self._since_log >= self.schedule.log_every:
                self._since_log = 0
                self.hooks.log(self.loop.stats.env_steps, self.last_stats)
        if not self.loop.at_episode_boundary:
            return
        step = self.loop.stats.env_steps
        # Evaluations only at a boundary an env step reached (not one reached by answering the
        # questions of a segment the episode's end cut), as simulate's recorded figures were made.
        if n and self._eval_owed(step):
            self.hooks.evaluate()
            self._next_eval = next_multiple(step, self.schedule.eval_every)
        # A checkpoint waits while an evaluation is owed: a resumed block schedules its evaluations from the loop's
        # step count, so one owed at the checkpoint would never be made (the literal AGSA's seed 2 lost its 20K row).
        if self._next_ckpt is not None and step >= self._next_ckpt and not self._eval_owed(step):
            self.hooks.checkpoint()
            self._next_ckpt = next_multiple(step, self.schedule.checkpoint_every)

    def _eval_owed(self, step: int) -> bool:
        """An evaluation is due by ``step`` and not made yet (none at or past the budget: the final one is the caller's)."""
        return self._next_eval is not None and self._next_eval <= step < self.schedule.env_steps

    def run(self) -> None:
        """Drive the block headless to its end; the participant answers (``loop.advance``)."""
        loop = self.loop
        while not self.finished:
            if loop.state not in (LoopState.AGENT, LoopState.HUMAN):
                # A prompt is pending (also of a segment the budget cut, via step_limit): the
                # participant answers, as on screen, one call at a time (``loop.advance`` unrolled).
                self.after(loop.answer_from_participant())
                continue
            self.after(loop.step())
