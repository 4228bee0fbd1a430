"""Gating strategies: who drives at the next control step (paper §3.2, Eq. 1).

A gate has an acting side (``Gate``: decides at each agent step, runs on the loop's
thread with its own weight copy) and, if it learns, a training side owned by the
trainer (``GateLearner``). AGSA's gate is value-based:

    pi_g(s) = 1  iff  Q_g(s, 1) > Q_g(s, 0)                                   (Eq. 1)

Q_g is trained by double-DQN on D_g with a Polyak target (tau = 0.005) and

    r_g = I(s_t) + lambda * sum_{n<k} r_psi(s_{t+n}, a^h_{t+n})   for a takeover,
    r_g = lambda * r_psi(s_t, a^pi_t)                               otherwise   (§3.2, Alg. 1 l.7, 10)

How the takeover transition (s_t, 1, s_{t+k}) is discounted: as an option of an SMDP.
The reward is the undiscounted segment sum, as the paper writes it, and the bootstrap
is gamma**k * Q_targ(s_{t+k}, 0), with k = T (or fewer if the episode ended during the
takeover). The action at s_{t+k} is 0, not the argmax, because Algorithm 1 forbids a
new takeover on the step right after one ends (``previous_intervene``).

r_psi keeps changing while it trains, so r_g is rebuilt on every minibatch from the
stored segment and the current r_psi (as PEBBLE relabels), instead of being frozen
at append time.

Baseline gates (ensemble, failure prediction) implement ``Gate`` in agsa/baselines/.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
import torch.nn.functional as F

from agsa.buffers import GateBatch, RingBuffer
from agsa.config import AGSAConfig, GateConfig, OptionsConfig
from agsa.nets import BootstrappedQ, DiscreteQ, adamw, clone_state, soft_update
from agsa.reward_model import RewardModel

BUDGET_MIN_HISTORY = 20
"""Decisions seen before the takeover budget applies (until then Eq. 1 alone decides)."""


@dataclass(frozen=True)
class GateDecision:
    """What a gate decided at one agent step, and why (for the view and the logs)."""

    intervene: bool
    tendency: float
    """Intervention tendency in [0, 1]; for the value gate sigmoid(Q_g(s,1) - Q_g(s,0))."""
    q0: float = math.nan
    q1: float = math.nan
    explored: bool = False
    """True when epsilon-greedy exploration, not Eq. 1, chose the action."""


@runtime_checkable
class Gate(Protocol):
    """The acting side of a gating strategy (one instance per loop, on the loop's thread)."""

    name: str

    def decide(self, obs: np.ndarray, agent_action: np.ndarray, env_step: int) -> GateDecision:
        """Decide at state `obs` (the learner proposes `agent_action`) whether to hand over."""
        ...

    def load_weights(self, weights: dict[str, Any]) -> None:
        """Load the trainer's published weights (``GateLearner.publish()``)."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """RNG and schedule state for checkpoints."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@runtime_checkable
class GateLearner(Protocol):
    """The training side of a gating strategy (owned by the trainer)."""

    def update(self, buffers: Any, reward_model: RewardModel, rng: np.random.Generator) -> dict[str, float]:
        """One gradient step; returns scalar stats (empty while there is too little data)."""
        ...

    def publish(self) -> dict[str, Any]:
        """Weight copies for the acting side."""
        ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


def _expand_like(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """(B,) per-transition values broadcast over the heads' axis of a (B, K) tensor (no-op for (B,))."""
    return x[:, None].expand_as(like) if like.dim() == 2 else x


def gate_input_dim(obs_dim: int, act_dim: int, cfg: AGSAConfig) -> int:
    """Q_g's input width: s, or s and the learner's proposed action (option ``gate_sees_action``)."""
    return obs_dim + act_dim if cfg.options.gate_sees_action else obs_dim


def gate_input(obs: np.ndarray, agent_action: np.ndarray, options: OptionsConfig) -> np.ndarray:
    """What Q_g sees at a decision: s_t, or s_t with a_t^pi appended (option ``gate_sees_action``)."""
    if not options.gate_sees_action:
        return obs
    return np.concatenate([np.asarray(obs, np.float32).reshape(-1), np.asarray(agent_action, np.float32).reshape(-1)])


def gate_network(obs_dim: int, net: GateConfig, options: OptionsConfig) -> torch.nn.Module:
    """Q_g: one network (paper), or K bootstrapped heads with priors (option ``bootstrap_heads``)."""
    if options.bootstrap_heads >= 2:
        return BootstrappedQ(obs_dim, net.hidden, options.bootstrap_heads, options.bootstrap_prior_scale,
                             options.q_init_bias)
    return DiscreteQ(obs_dim, net.hidden, options.q_init_bias)


def epsilon_at(cfg: OptionsConfig, env_step: int) -> float:
    """Linear decay from epsilon_start to epsilon_end over epsilon_decay_steps (0 = paper: none)."""
    if cfg.epsilon_start <= 0.0 and cfg.epsilon_end <= 0.0:
        return 0.0
    frac = min(1.0, env_step / max(1, cfg.epsilon_decay_steps))
    return cfg.epsilon_start + frac * (cfg.epsilon_end - cfg.epsilon_start)


class ValueGate:
    """AGSA's gate, acting side: Eq. 1 on a local copy of Q_g (+ optional epsilon-greedy)."""

    name = "value"

    def __init__(self, obs_dim: int, net: GateConfig, options: OptionsConfig, rng: np.random.Generator) -> None:
        self.options = options
        self.q = gate_network(obs_dim, net, options)
        self.q.eval()
        self.rng = rng
        self.head = 0
        """The bootstrapped head Eq. 1 is applied to (option ``bootstrap_heads``)."""
        self._decisions = 0
        self._recent: deque[float] = deque(maxlen=options.budget_window)
        """Recent Q_g(s,1) - Q_g(s,0), for the takeover budget option."""

    def budget_threshold(self) -> float:
        """Advantage a takeover must exceed: 0 (Eq. 1), or the budget's running quantile if higher."""
        b = self.options.takeover_budget
        if b <= 0.0 or len(self._recent) < BUDGET_MIN_HISTORY:
            return 0.0
        return max(0.0, float(np.quantile(np.fromiter(self._recent, float), 1.0 - b)))

    @torch.no_grad()
    def q_batch(self, inputs: np.ndarray) -> np.ndarray:
        """(Q_g(x, 0), Q_g(x, 1)) for each row of ``inputs`` (gate inputs, ``gate_input``), shape (n, 2)."""
        q = self.q(torch.as_tensor(np.asarray(inputs, np.float32).reshape(len(inputs), -1)))
        if q.dim() == 3:  # bootstrapped heads (n, K, 2): the drawn head decides
            q = q[:, self.head]
        return q.numpy()

    def q_values(self, obs: np.ndarray) -> tuple[float, float]:
        q = self.q_batch(np.asarray(obs, np.float32).reshape(1, -1))[0]
        return float(q[0]), float(q[1])

    def _draw_head(self) -> None:
        """Thompson sampling over the heads: a new head every ``bootstrap_switch_every`` decisions."""
        k = self.options.bootstrap_heads
        if k >= 2 and self._decisions % max(1, self.options.bootstrap_switch_every) == 0:
            self.head = int(self.rng.integers(k))
        self._decisions += 1

    def decide(self, obs: np.ndarray, agent_action: np.ndarray, env_step: int) -> GateDecision:
        self._draw_head()
        q0, q1 = self.q_values(gate_input(obs, agent_action, self.options))
        tendency = 1.0 / (1.0 + math.exp(-(q1 - q0)))
        threshold = self.budget_threshold()
        if self.options.takeover_budget > 0.0:
            self._recent.append(q1 - q0)
        eps = epsilon_at(self.options, env_step)
        # Draw every step (even at eps = 0) so the RNG stream does not depend on the schedule.
        u, coin = self.rng.random(), self.rng.random()
        if u < eps:
            return GateDecision(bool(coin < 0.5), tendency, q0, q1, explored=True)
        tau = self.options.gate_temperature
        if tau > 0.0:  # option: take over with the gate's odds instead of by their sign (drawn only when on)
            z = (q1 - q0 - threshold) / tau
            p_ask = 1.0 / (1.0 + math.exp(-z)) if z > -700 else 0.0
            return GateDecision(bool(self.rng.random() < p_ask), tendency, q0, q1)
        return GateDecision(q1 - q0 > threshold, tendency, q0, q1)  # Eq. 1 (strict) when threshold = 0

    def load_weights(self, weights: dict[str, Any]) -> None:
        self.q.load_state_dict(weights["q"])

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state, "q": clone_state(self.q), "recent": list(self._recent),
                "head": self.head, "decisions": self._decisions}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.q.load_state_dict(state["q"])
        self._recent = deque(state.get("recent", []), maxlen=self.options.budget_window)
        self.head, self._decisions = int(state.get("head", 0)), int(state.get("decisions", 0))


class ValueGateLearner:
    """AGSA's gate, training side: double-DQN on D_g with the SMDP takeover transition."""

    def __init__(self, obs_dim: int, cfg: AGSAConfig) -> None:
        self.cfg = cfg
        g = cfg.gating
        self.q = gate_network(obs_dim, g, cfg.options)
        self.q_target = copy.deepcopy(self.q)
        self.optimizer = adamw(self.q, g.lr, g.weight_decay)

    def gate_rewards(self, batch: GateBatch, reward_model: RewardModel) -> torch.Tensor:
        """r_g for each transition, rebuilt with the current r_psi and the ablation switches."""
        cfg = self.cfg
        is_takeover = torch.as_tensor(batch.gate_actions == 1, dtype=torch.float32)
        r = torch.zeros(len(batch.gate_actions))
        if cfg.ablations.use_eval_feedback:
            i_t = torch.as_tensor(batch.eval_feedback)
            cost = 1.0 if cfg.options.eval_centred else cfg.options.unneeded_cost
            if cost:
                i_t = i_t - cost * (1.0 - i_t)  # option: an unneeded takeover costs -cost instead of 0
            r = r + is_takeover * i_t
        if cfg.options.missed_takeover_penalty:
            # option: the learner failed on a step the gate left to it (a needed takeover missed)
            r = r - cfg.options.missed_takeover_penalty * (1.0 - is_takeover) * torch.as_tensor(batch.failures)
        if cfg.ablations.use_pref_feedback:
            r_psi_sum = reward_model.segment_sum(
                torch.as_tensor(batch.seg_obs), torch.as_tensor(batch.seg_actions), torch.as_tensor(batch.seg_mask)
            )
            r = r + cfg.algorithm.pref_reward_ratio * r_psi_sum
        return r

    @torch.no_grad()
    def td_target(self, batch: GateBatch, reward_model: RewardModel) -> torch.Tensor:
        """y = r_g + gamma**k (1 - done) Q_targ(s', a'), shape (B,)."""
        next_obs = torch.as_tensor(batch.next_obs)
        a_g = torch.as_tensor(batch.gate_actions)
        r_g = self.gate_rewards(batch, reward_model)
        # Double DQN: the online net picks a', the target net values it. After a takeover
        # a' = 0 is forced (no new takeover right after one ends).
        q_online, q_targ = self.q(next_obs), self.q_target(next_obs)  # (B, 2), or (B, K, 2) with heads
        a_next = q_online.argmax(dim=-1)
        a_next = torch.where(_expand_like(a_g == 1, a_next), torch.zeros_like(a_next), a_next)
        q_next = q_targ.gather(-1, a_next.unsqueeze(-1)).squeeze(-1)
        discount = torch.as_tensor(self.cfg.gating.gamma) ** torch.as_tensor(batch.steps)  # SMDP: gamma**k
        not_done = 1.0 - torch.as_tensor(batch.dones)
        return _expand_like(r_g, q_next) + _expand_like(discount * not_done, q_next) * q_next

    def update(self, buffers: Any, reward_model: RewardModel, rng: np.random.Generator) -> dict[str, float]:
        d_g: RingBuffer = buffers.d_g
        g = self.cfg.gating
        if len(d_g) < g.learning_starts:
            return {}
        batch: GateBatch = d_g.sample(rng, g.batch_size)
        a_g = torch.as_tensor(batch.gate_actions)
        target = self.td_target(batch, reward_model)
        q_all = self.q(torch.as_tensor(batch.obs))
        if q_all.dim() == 3:  # bootstrapped heads: each learns from its own random half of the batch
            idx = a_g[:, None, None].expand(-1, q_all.shape[1], 1)
            q_taken = q_all.gather(-1, idx).squeeze(-1)
            mask = torch.as_tensor(rng.random(q_taken.shape) < self.cfg.options.bootstrap_mask_p, dtype=torch.float32)
            loss = ((q_taken - target) ** 2 * mask).sum() / mask.sum().clamp(min=1.0)
        else:
            q_taken = q_all.gather(1, a_g[:, None]).squeeze(1)
            loss = F.mse_loss(q_taken, target)
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        soft_update(self.q_target, self.q, g.tau)
        return {"gate_loss": float(loss.item()), "gate_q": float(q_taken.mean().item())}

    def publish(self) -> dict[str, Any]:
        return {"q": clone_state(self.q)}

    def state_dict(self) -> dict[str, Any]:
        return {
            "q": self.q.state_dict(),
            "q_target": self.q_target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.q.load_state_dict(state["q"])
        self.q_target.load_state_dict(state["q_target"])
        self.optimizer.load_state_dict(state["optimizer"])
