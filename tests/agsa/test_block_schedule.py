"""The block's schedule (agsa/block.py) on the real loop in the chain world: a checkpoint never skips an evaluation."""

from __future__ import annotations

from agsa.block import BlockHooks, BlockRunner, BlockSchedule
from agsa.loop import InteractionLoop
from tests.agsa.helpers import ScriptedGate, build, small_config
from tests.agsa.toy import ChainEnv, FixedPolicy


class Recorder(BlockHooks):
    """The env step of every evaluation and checkpoint the schedule asks for, in order."""

    def __init__(self, loop: InteractionLoop) -> None:
        self.loop = loop
        self.calls: list[tuple[str, int]] = []

    def evaluate(self) -> None:
        self.calls.append(("evaluate", self.loop.stats.env_steps))

    def checkpoint(self) -> None:
        self.calls.append(("checkpoint", self.loop.stats.env_steps))


def test_a_checkpoint_waits_for_an_evaluation_that_is_due() -> None:
    """Episodes last 9 env steps. The gate asks at env step 6, so the takeover (T = 4) runs into the episode's end at
    9 and the episode's boundary is reached by answering its questions, where no evaluation runs. A checkpoint taken
    there would carry a schedule with the evaluation due at 9 already passed: a run resumed from it never makes that
    evaluation (issue 22's literal AGSA seed 2 lost its 20K row so). The checkpoint waits for the next boundary an env
    step reaches, after the evaluation."""
    env = ChainEnv(length=10, danger=(), seed=0)
    trainer, loop, _ = build(env, small_config(), policy=FixedPolicy(0.5), gate=ScriptedGate({6}))
    hooks = Recorder(loop)
    schedule = BlockSchedule(env_steps=40, checkpoint_every=9, eval_every=9, answer_at_budget=False)
    BlockRunner.inline(loop, trainer, schedule, hooks).run()
    assert loop.stats.takeovers >= 1
    evaluations = [s for kind, s in hooks.calls if kind == "evaluate"]
    checkpoints = [s for kind, s in hooks.calls if kind == "checkpoint"]
    assert evaluations and checkpoints
    assert evaluations[0] == 18  # the boundary at 9 was reached by answering: the evaluation due waits for 18
    for i, (kind, step) in enumerate(hooks.calls):
        if kind == "checkpoint":
            last_eval = max((s for k, s in hooks.calls[:i] if k == "evaluate"), default=0)
            assert (last_eval // 9 + 1) * 9 > step, f"checkpoint at {step} with an evaluation owed: {hooks.calls}"
