"""The training side of Algorithm 1 (line 12): pi_l on D_l, r_psi on D_p, Q_g on D_g.

The trainer owns every network, optimizer and buffer of a run. ``train(n)`` may run
on a worker thread while the loop runs on another: the loop only appends to the
buffers (thread-safe) and loads ``publish()``ed weight copies; no module is shared.
Each loss is computed right before its own optimizer step.
"""

from __future__ import annotations

import copy
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from agsa.buffers import Buffers, LearnerBatch
from agsa.conditions import Condition
from agsa.config import AGSAConfig
from agsa.errors import ConfigError
from agsa.gating import gate_input_dim
from agsa.learners.base import BehaviourCloningLearner, BufferLearner, LearnerBoundGate
from agsa.loop import Agents
from agsa.resolve import ResolvedConfig, as_resolved
from agsa.reward_model import RewardModel


@dataclass(frozen=True)
class ActingWeights:
    """Weight copies for the acting side (``InteractionLoop.load_weights``)."""

    version: int
    """Number of train() updates behind these weights."""
    policy: dict[str, Any]
    gate: dict[str, Any]


@dataclass(frozen=True)
class TrainStats:
    """Means over one ``train(n)`` call; empty dicts for parts that did not update yet."""

    updates: int
    learner: dict[str, float] = field(default_factory=dict)
    gate: dict[str, float] = field(default_factory=dict)
    reward_model: dict[str, float] = field(default_factory=dict)


def _mean_stats(rows: list[dict[str, float]]) -> dict[str, float]:
    keys = {k for r in rows for k in r}
    out = {}
    for k in sorted(keys):
        vals = [r[k] for r in rows if k in r and not np.isnan(r[k])]
        out[k] = float(np.mean(vals)) if vals else float("nan")
    return out


class Trainer:
    """Networks, optimizers and buffers of one run, for one condition."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: AGSAConfig | ResolvedConfig, condition: Condition,
                 seed: int) -> None:
        # A ResolvedConfig is used as it is; a plain AGSAConfig is resolved here, once (agsa/resolve.py).
        self.resolved = as_resolved(cfg, condition)
        cfg = self.resolved.cfg
        self.cfg, self.condition = cfg, condition
        self.obs_dim, self.act_dim = obs_dim, act_dim
        ss = np.random.SeedSequence([seed, 3])  # distinct from the loop's streams
        sample_ss, torch_ss, init_ss = ss.spawn(3)
        self.rng = np.random.default_rng(sample_ss)
        self.generator = torch.Generator().manual_seed(int(torch_ss.generate_state(1)[0]))
        self.buffers = Buffers(
            obs_dim,
            act_dim,
            cfg.algorithm.takeover_steps,
            cfg.learner.buffer_size,
            cfg.gating.buffer_size,
            cfg.reward_model.buffer_size,
            gate_obs_dim=gate_input_dim(obs_dim, act_dim, cfg),
        )
        # Network initialisation draws from torch's global RNG: fork it so the run's seed alone
        # decides the initial weights and the caller's RNG is untouched.
        with torch.random.fork_rng():
            torch.manual_seed(int(init_ss.generate_state(1)[0]))
            self.learner = condition.make_learner(obs_dim, act_dim, cfg, self.generator)
            self.gate_learner = condition.make_gate_learner(obs_dim, act_dim, cfg)
            self.reward_model = RewardModel(obs_dim, act_dim, cfg.reward_model)
        self.reward_source = condition.make_reward_source(cfg)
        opts = cfg.options
        if opts.learner_n_step < 1 or opts.learner_updates_per_step < 1:
            raise ConfigError(
                f"options.learner_n_step and options.learner_updates_per_step must be >= 1, got "
                f"{opts.learner_n_step} and {opts.learner_updates_per_step}"
            )
        if opts.learner_n_step > 1 and self.reward_source.name != "r_pi":
            raise ConfigError(
                f"options.learner_n_step > 1 sums the stored r_pi; the learner's reward source "
                f"'{self.reward_source.name}' relabels each minibatch and cannot be summed (use learner_n_step = 1)"
            )
        if isinstance(self.gate_learner, LearnerBoundGate):
            self.gate_learner.bind_learner(self.learner)  # gates built on the learner (ensemble)
        self.buffer_learner: BufferLearner | None = self.learner if isinstance(self.learner, BufferLearner) else None
        """The baselines' learners sample the buffers themselves (D_h as well: PVP, RLIF, imitation)."""
        self.train_reward_model = cfg.ablations.use_pref_feedback or cfg.ablations.rpsi_as_rpi
        self.updates = 0
        self._lock = threading.Lock()

    # -- acting side --------------------------------------------------------------------------
    def make_agents(self, seed: int) -> Agents:
        """A fresh acting side (policy copy + gate) loaded with the current weights."""
        ss = np.random.SeedSequence([seed, 5])
        pol_ss, gate_ss = ss.spawn(2)
        with torch.random.fork_rng():
            pol_rng = np.random.default_rng(pol_ss)
            policy = self.condition.make_policy(self.obs_dim, self.act_dim, self.cfg, pol_rng)
            gate = None
            if self.condition.make_gate is not None and not self.condition.human_gated:
                gate = self.condition.make_gate(self.obs_dim, self.act_dim, self.cfg, np.random.default_rng(gate_ss))
        agents = Agents(policy, gate)
        agents.load_weights(self.publish())
        return agents

    def publish(self) -> ActingWeights:
        with self._lock:
            gate = self.gate_learner.publish() if self.gate_learner is not None else {}
            return ActingWeights(self.updates, self.learner.publish(), gate)

    # -- training -----------------------------------------------------------------------------
    def train(self, n_updates: int) -> TrainStats:
        """n gradient steps of each network that has enough data (Algorithm 1, line 12)."""
        rows_l: list[dict[str, float]] = []
        rows_g: list[dict[str, float]] = []
        rows_r: list[dict[str, float]] = []
        for _ in range(n_updates):
            # The lock per update, not per call: a checkpoint's snapshot on the app's interface thread
            # waits for one update at most, not for the worker's whole chunk (issue 12).
            with self._lock:
                if self.train_reward_model:
                    st = self.reward_model.update(self.buffers.d_p, self.rng)
                    if st is not None:
                        rows_r.append({"rm_loss": st.loss, "rm_accuracy": st.accuracy})
                if self.gate_learner is not None:
                    g = self.gate_learner.update(self.buffers, self.reward_model, self.rng)
                    if g:
                        rows_g.append(g)
                if self.buffer_learner is not None:
                    st = self.buffer_learner.update_from_buffers(self.buffers, self.reward_model, self.rng)
                    if st:
                        rows_l.append(st)
                elif len(self.buffers.d_l) >= self.cfg.learner.learning_starts:
                    for _ in range(self.cfg.options.learner_updates_per_step):
                        rows_l.append(self._update_learner())
                if self.cfg.options.learner_bc_weight > 0.0 and len(self.buffers.d_h) >= self.cfg.learner.batch_size:
                    rows_l.append(self._bc_update())
                self.updates += 1
        return TrainStats(n_updates, _mean_stats(rows_l), _mean_stats(rows_g), _mean_stats(rows_r))

    def _update_learner(self) -> dict[str, float]:
        t = torch.as_tensor
        n = self.cfg.options.learner_n_step
        if n == 1:
            batch: LearnerBatch = self.buffers.d_l.sample(self.rng, self.cfg.learner.batch_size)
            rewards = self.reward_source.rewards(batch, self.reward_model)
            return self.learner.update(t(batch.obs), t(batch.actions), rewards, t(batch.next_obs), t(batch.dones))
        # n-step returns sum the stored r_pi (checked in __init__: no relabelling source).
        batch, discounts = self.buffers.d_l.sample_n_step(self.rng, self.cfg.learner.batch_size, n, self.cfg.learner.gamma)
        return self.learner.update(
            t(batch.obs), t(batch.actions), t(batch.rewards), t(batch.next_obs), t(batch.dones), t(discounts)
        )

    def _bc_update(self) -> dict[str, float]:
        """Option (not in the paper): one behaviour-cloning actor step on a D_h minibatch."""
        if not isinstance(self.learner, BehaviourCloningLearner):
            raise ConfigError(f"options.learner_bc_weight: learner '{self.cfg.learner.algo}' has no behaviour-cloning step")
        batch = self.buffers.d_h.sample(self.rng, self.cfg.learner.batch_size)
        t = torch.as_tensor
        return self.learner.bc_update(t(batch.obs), t(batch.human_actions), self.cfg.options.learner_bc_weight)

    # -- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """A copy of the whole training state that the training thread cannot change once returned.

        A module's ``state_dict()`` holds its live tensors, and an optimizer's its live moment
        estimates; they are cloned here, under the lock ``train`` holds, so a checkpoint written
        later on another thread (agsa/checkpoint.py) is the state at this call. The buffers'
        ``state_dict`` already returns copies.
        """
        with self._lock:
            nets = copy.deepcopy({
                "learner": self.learner.state_dict(),
                "gate_learner": self.gate_learner.state_dict() if self.gate_learner is not None else None,
                "reward_model": {
                    "net": self.reward_model.net.state_dict(),
                    "optimizer": self.reward_model.optimizer.state_dict(),
                },
            })
            return {
                **nets,
                "buffers": self.buffers.state_dict(),
                "rng": self.rng.bit_generator.state,
                "generator": self.generator.get_state(),
                "updates": self.updates,
            }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        with self._lock:
            self.learner.load_state_dict(state["learner"])
            if self.gate_learner is not None and state["gate_learner"] is not None:
                self.gate_learner.load_state_dict(state["gate_learner"])
            self.reward_model.net.load_state_dict(state["reward_model"]["net"])
            self.reward_model.optimizer.load_state_dict(state["reward_model"]["optimizer"])
            self.buffers.load_state_dict(state["buffers"])
            self.rng.bit_generator.state = state["rng"]
            self.generator.set_state(state["generator"])
            self.updates = int(state["updates"])
