"""D_l's writes, in one place: Algorithm 1's lines 5 and 10 and every option not in the paper that changes
them (issue 24 item 4), so the state machine in agsa/loop.py reads as the algorithm.

The learner's transition (s_{t-1}, a_{t-1}, s_t) is known only at the next decision: line 10 completes it
with r_pi = 0, line 5 with r_pi = -1 and the learner's trajectory ended there (done = 1; RLIF: bootstrapped,
``Condition.takeover_ends_learner_trajectory``). The loop calls:

=================================  ===============================================================
``agent_stepped``                  the learner acted: its transition waits for the next decision
``complete(0.0)``                  line 10: the next step is the learner's again
``takeover_starts(decision)``      line 5: a takeover at s_t
``control_returns(...)``           a takeover ended at s_{t+k} (option ``learner_continues_through_takeover``)
``episode_ends()``                 the learner's step ended the episode
=================================  ===============================================================

Options (agsa/config.py OptionsConfig; the paper's AGSA has all of them off):
- ``failure_as_takeover``: a failing step (a crash, leaving the road, a fall) gets r_pi = -1;
- ``fall_handling``: ``reference`` never stores an episode's last transition (RLIF's reference),
  ``failure-as-takeover`` gives a terminal failure r_pi = -1;
- ``learner_continues_through_takeover``: line 5's -1 leads to s_{t+k} and bootstraps there;
- ``explored_takeover_penalises_learner`` (with the gate's epsilon): False writes a random takeover's
  transition with r_pi = 0, cut, not ended.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agsa.config import OptionsConfig

Pending = tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool]
"""(s, a, s', terminated, failed) of the learner's last step."""


class LearnerTransitions:
    """Writes D_l for one interaction loop; counts into the loop's stats (learner_transitions, learner_penalised)."""

    def __init__(self, d_l: Any, options: OptionsConfig, stats: Any, takeover_done: bool = True) -> None:
        self.d_l, self.options, self.stats = d_l, options, stats
        self.takeover_done = takeover_done
        """Line 5's done flag (Condition.takeover_ends_learner_trajectory; RLIF: False, bootstrapped)."""
        self.pending: Pending | None = None

    def agent_stepped(self, s: np.ndarray, a: np.ndarray, s_next: np.ndarray, terminated: bool, failed: bool) -> None:
        """Line 10's transition of the step just taken; completed at the next decision."""
        self.pending = (s, a, s_next, terminated, failed)

    def complete(self, r_pi: float, done: bool | None = None) -> None:
        """Write the pending transition with its r_pi (``done`` None: whether the env terminated)."""
        if self.pending is None:
            return
        s, a, s_next, terminated, failed = self.pending
        if failed and self.options.failure_as_takeover:
            r_pi = -1.0
        elif failed and terminated and self.options.fall_handling == "failure-as-takeover":
            r_pi = -1.0  # a fall costs what a takeover costs, and ends the trajectory
        self._write(s, a, r_pi, s_next, terminated if done is None else done)
        self.pending = None

    def takeover_starts(self, explored: bool) -> tuple[np.ndarray, np.ndarray] | None:
        """Line 5 at a takeover; returns (s_{t-1}, a_{t-1}) when its -1 waits for ``control_returns``."""
        if explored and not self.options.explored_takeover_penalises_learner:
            self.complete(r_pi=0.0, done=False)  # a coin flip, not a verdict on the learner
        elif self.options.learner_continues_through_takeover and self.pending is not None:
            waiting = self.pending[:2]  # written when control returns (s_{t+k})
            self.pending = None
            return waiting
        else:
            self.complete(r_pi=-1.0, done=self.takeover_done)  # line 5
        return None

    def control_returns(self, waiting: tuple[np.ndarray, np.ndarray] | None, next_obs: np.ndarray,
                        terminated: bool) -> None:
        """Option ``learner_continues_through_takeover``: D_l <- (s_{t-1}, a_{t-1}, s_{t+k}, -1)."""
        if waiting is not None:
            self._write(waiting[0], waiting[1], -1.0, next_obs, terminated)

    def episode_ends(self) -> None:
        """The learner's step ended the episode: its transition is written, or dropped (``reference``)."""
        if self.options.fall_handling == "reference":
            self.pending = None  # RLIF's reference never stores an episode's last transition
        self.complete(r_pi=0.0)

    def drop(self) -> None:
        """A new episode or a restored checkpoint: nothing is pending."""
        self.pending = None

    def _write(self, s: np.ndarray, a: np.ndarray, r_pi: float, s_next: np.ndarray, done: bool) -> None:
        self.d_l.append(obs=s, actions=a, rewards=r_pi, next_obs=s_next, dones=float(done))
        self.stats.learner_transitions += 1
        self.stats.learner_penalised += int(r_pi < 0)
