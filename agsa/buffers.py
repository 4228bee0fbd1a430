"""Replay buffers of Algorithm 1: D_l (learner), D_g (gate), D_p (preferences), D_h (human).

Numpy ring buffers that return typed NamedTuple batches (Stable-Baselines3 style).
``append`` and ``sample`` take a lock, so the loop may append on one thread while
the trainer samples on another. Random generators are passed in, never global.

What each buffer holds (paper §3.2-3.3, Algorithm 1):
- D_l: agent transitions only (s, a^pi, s', r_pi, done). r_pi = -1 on the transition
  before a takeover, which also ends the learner's trajectory there (done = 1); else 0.
- D_g: gating transitions (s_t, a_g, s', ...). a_g = 0: s' = s_{t+1}, one step, the
  executed (s_t, a_t) as a length-1 "segment" for lambda r_psi(s_t, a_t). a_g = 1:
  s' = s_{t+k} where control returns (k = T unless the episode ended first), the
  participant's segment for lambda sum r_psi, and I(s_t). The reward is rebuilt at
  training time from these parts (see GateLearner) so the current r_psi is used.
- D_p: preference triples (sigma, sigma', p_t) with segments padded to T and masked.
- D_h: participant transitions (s, a^h, a^pi, s', start). AGSA's learner never samples it;
  it exists for baselines that do train on human actions (PVP, RLIF, BC, ...).
- D_t: the participant's takeover decisions at agent steps (s, a^pi, label), only for
  conditions with ``labels_takeovers`` (failure prediction imitates them).
"""

from __future__ import annotations

import threading
from typing import Any, NamedTuple

import numpy as np


class LearnerBatch(NamedTuple):
    """A minibatch of D_l."""

    obs: np.ndarray
    """s, (B, obs_dim) float32."""
    actions: np.ndarray
    """a^pi, (B, act_dim) float32."""
    rewards: np.ndarray
    """r_pi in {-1, 0}, (B,) float32."""
    next_obs: np.ndarray
    """s', (B, obs_dim) float32."""
    dones: np.ndarray
    """1.0 where the learner's trajectory ends (takeover follows, or the env terminated), (B,)."""


class GateBatch(NamedTuple):
    """A minibatch of D_g."""

    obs: np.ndarray
    """s_t, (B, obs_dim)."""
    gate_actions: np.ndarray
    """a_g in {0, 1}, (B,) int64."""
    eval_feedback: np.ndarray
    """I(s_t) for a takeover (0 for a_g = 0), (B,) float32."""
    seg_obs: np.ndarray
    """States whose r_psi enters r_g, (B, T, obs_dim); row 0 is s_t."""
    seg_actions: np.ndarray
    """Executed actions of those states, (B, T, act_dim)."""
    seg_mask: np.ndarray
    """1.0 for the valid steps of the segment, (B, T)."""
    next_obs: np.ndarray
    """s_{t+k}, (B, obs_dim)."""
    dones: np.ndarray
    """1.0 where the episode terminated within the transition (no bootstrap), (B,)."""
    steps: np.ndarray
    """k: control steps from s_t to next_obs, (B,) float32 (bootstrap with gamma**k)."""
    failures: np.ndarray
    """1.0 where the learner's own step (a_g = 0) was a failure (a crash, leaving the road), (B,)."""


class PreferenceBatch(NamedTuple):
    """A minibatch of D_p: (sigma, sigma', p_t) with p_t = P[sigma > sigma']."""

    seg_obs: np.ndarray
    """sigma's states, (B, T, obs_dim)."""
    seg_actions: np.ndarray
    """sigma's actions, (B, T, act_dim)."""
    seg_mask: np.ndarray
    """(B, T)."""
    prev_obs: np.ndarray
    """sigma' states, (B, T, obs_dim)."""
    prev_actions: np.ndarray
    prev_mask: np.ndarray
    prefs: np.ndarray
    """p_t in {0, 0.5, 1}, (B,) float32."""


class HumanBatch(NamedTuple):
    """A minibatch of D_h (participant-controlled steps)."""

    obs: np.ndarray
    human_actions: np.ndarray
    agent_actions: np.ndarray
    """What the learner would have done at s (PVP trains Q(s, a_n) towards -1)."""
    next_obs: np.ndarray
    dones: np.ndarray
    starts: np.ndarray
    """1.0 on the first step of a takeover segment (PVP masks TD there), (B,)."""


class TakeoverLabelBatch(NamedTuple):
    """A minibatch of D_t: the participant's takeover decisions at agent steps (failure prediction)."""

    obs: np.ndarray
    """s, (B, obs_dim)."""
    actions: np.ndarray
    """The learner's proposed action the participant judged, (B, act_dim)."""
    labels: np.ndarray
    """1.0 where the participant wanted to take over, (B,)."""


class TransitionBatch(NamedTuple):
    """A minibatch of D_v: every executed step with the environment's own outcome (BCVA's value data)."""

    obs: np.ndarray
    """s, (B, obs_dim)."""
    next_obs: np.ndarray
    """s', (B, obs_dim)."""
    rewards: np.ndarray
    """The environment's reward of the step (not r_pi), (B,)."""
    terminated: np.ndarray
    """1.0 where the episode terminated at this step, (B,)."""
    truncated: np.ndarray
    """1.0 where the episode hit its time limit at this step, (B,)."""
    success: np.ndarray
    """1.0 where the step reached the episode's goal (MetaDrive: the destination), (B,)."""


class RingBuffer:
    """Fixed-capacity arrays of named fields; the oldest entries are overwritten first."""

    def __init__(self, spec: dict[str, tuple[tuple[int, ...], Any]], capacity: int, batch_type: type) -> None:
        if capacity < 1:
            raise ValueError(f"buffer capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.batch_type = batch_type
        # np.zeros is lazily committed by the OS: an unused capacity costs no resident memory.
        self._data = {k: np.zeros((self.capacity, *shape), dtype=dt) for k, (shape, dt) in spec.items()}
        self._ptr = 0
        self._size = 0
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return self._size

    def append(self, **values: Any) -> None:
        if set(values) != set(self._data):
            raise KeyError(f"expected fields {sorted(self._data)}, got {sorted(values)}")
        with self._lock:
            for k, v in values.items():
                self._data[k][self._ptr] = v
            self._ptr = (self._ptr + 1) % self.capacity
            self._size = min(self._size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int) -> Any:
        """A uniform minibatch (with replacement) as ``batch_type``; the arrays are copies."""
        with self._lock:
            if self._size == 0:
                raise ValueError("cannot sample from an empty buffer")
            idx = rng.integers(0, self._size, size=batch_size)
            return self.batch_type(**{k: v[idx] for k, v in self._data.items()})

    def sample_n_step(self, rng: np.random.Generator, batch_size: int, n: int, gamma: float) -> tuple[Any, np.ndarray]:
        """A uniform minibatch of n-step transitions of a transition buffer (D_l): (batch, discounts).

        From each sampled transition i the return sums gamma^k r_{i+k} over the following entries while
        they continue it (entry j+1 starts where j ended, ``obs[j+1] == next_obs[j]``, and j did not end
        the trajectory) for at most n entries; the batch's ``next_obs`` and ``dones`` are those of the
        last entry summed, and ``discounts`` is gamma^m for the m entries summed (the bootstrap factor).
        Contiguity is read from the states themselves, so a stretch cut by a takeover, an episode's end or
        the ring's overwrite point is never summed across. n = 1 is the one-step batch with gamma.
        """
        if n < 1:
            raise ValueError(f"n-step returns need n >= 1, got {n}")
        with self._lock:
            if self._size == 0:
                raise ValueError("cannot sample from an empty buffer")
            d = self._data
            idx = rng.integers(0, self._size, size=batch_size)
            rewards = d["rewards"][idx].astype(np.float32)
            next_obs = d["next_obs"][idx].copy()
            dones = d["dones"][idx].copy()
            discounts = np.full(batch_size, gamma, dtype=np.float32)
            cur = idx.copy()
            active = dones == 0.0
            for _ in range(n - 1):
                if not active.any():
                    break
                nxt = (cur + 1) % self.capacity
                # The newest entry has no successor: its (cur + 1) is the write pointer.
                go = active & (nxt != self._ptr)
                go[go] = np.all(d["obs"][nxt[go]] == next_obs[go], axis=1)
                j = nxt[go]
                rewards[go] += discounts[go] * d["rewards"][j]
                discounts[go] *= gamma
                next_obs[go] = d["next_obs"][j]
                dones[go] = d["dones"][j]
                cur[go] = j
                active = go & (dones == 0.0)
            fields = {k: v[idx] for k, v in d.items() if k not in ("rewards", "next_obs", "dones")}
            batch = self.batch_type(**fields, rewards=rewards, next_obs=next_obs, dones=dones)
            return batch, discounts

    def all(self) -> Any:
        """Every stored entry in insertion order (for tests and exports)."""
        with self._lock:
            if self._size < self.capacity:
                order = np.arange(self._size)
            else:
                order = (np.arange(self.capacity) + self._ptr) % self.capacity
            return self.batch_type(**{k: v[order].copy() for k, v in self._data.items()})

    # -- checkpoints -----------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        with self._lock:
            return {
                "ptr": self._ptr,
                "size": self._size,
                "data": {k: v[: self._size].copy() for k, v in self._data.items()},
            }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        with self._lock:
            size = int(state["size"])
            if size > self.capacity:
                raise ValueError(f"checkpoint buffer holds {size} entries, capacity is {self.capacity}")
            for k, v in self._data.items():
                # A field added after the checkpoint was written (D_g's 'failures') stays zero.
                v[:size] = state["data"][k] if k in state["data"] else 0
            self._ptr, self._size = int(state["ptr"]), size


def learner_buffer(obs_dim: int, act_dim: int, capacity: int) -> RingBuffer:
    f32 = np.float32
    spec = {
        "obs": ((obs_dim,), f32),
        "actions": ((act_dim,), f32),
        "rewards": ((), f32),
        "next_obs": ((obs_dim,), f32),
        "dones": ((), f32),
    }
    return RingBuffer(spec, capacity, LearnerBatch)


def gate_buffer(obs_dim: int, act_dim: int, seg_len: int, capacity: int, gate_obs_dim: int | None = None) -> RingBuffer:
    """D_g; ``obs``/``next_obs`` are the gate's input (``gate_obs_dim``: s with the learner's proposed action
    appended under option ``gate_sees_action``, else s), the segment fields the states and actions r_psi scores."""
    f32 = np.float32
    g_dim = obs_dim if gate_obs_dim is None else gate_obs_dim
    spec = {
        "obs": ((g_dim,), f32),
        "gate_actions": ((), np.int64),
        "eval_feedback": ((), f32),
        "seg_obs": ((seg_len, obs_dim), f32),
        "seg_actions": ((seg_len, act_dim), f32),
        "seg_mask": ((seg_len,), f32),
        "next_obs": ((g_dim,), f32),
        "dones": ((), f32),
        "steps": ((), f32),
        "failures": ((), f32),
    }
    return RingBuffer(spec, capacity, GateBatch)


def preference_buffer(obs_dim: int, act_dim: int, seg_len: int, capacity: int) -> RingBuffer:
    f32 = np.float32
    spec = {
        "seg_obs": ((seg_len, obs_dim), f32),
        "seg_actions": ((seg_len, act_dim), f32),
        "seg_mask": ((seg_len,), f32),
        "prev_obs": ((seg_len, obs_dim), f32),
        "prev_actions": ((seg_len, act_dim), f32),
        "prev_mask": ((seg_len,), f32),
        "prefs": ((), f32),
    }
    return RingBuffer(spec, capacity, PreferenceBatch)


def human_buffer(obs_dim: int, act_dim: int, capacity: int) -> RingBuffer:
    f32 = np.float32
    spec = {
        "obs": ((obs_dim,), f32),
        "human_actions": ((act_dim,), f32),
        "agent_actions": ((act_dim,), f32),
        "next_obs": ((obs_dim,), f32),
        "dones": ((), f32),
        "starts": ((), f32),
    }
    return RingBuffer(spec, capacity, HumanBatch)


def takeover_label_buffer(obs_dim: int, act_dim: int, capacity: int) -> RingBuffer:
    f32 = np.float32
    spec = {"obs": ((obs_dim,), f32), "actions": ((act_dim,), f32), "labels": ((), f32)}
    return RingBuffer(spec, capacity, TakeoverLabelBatch)


def transition_buffer(obs_dim: int, capacity: int) -> RingBuffer:
    f32 = np.float32
    spec = {
        "obs": ((obs_dim,), f32),
        "next_obs": ((obs_dim,), f32),
        "rewards": ((), f32),
        "terminated": ((), f32),
        "truncated": ((), f32),
        "success": ((), f32),
    }
    return RingBuffer(spec, capacity, TransitionBatch)


def pad_segment(obs: np.ndarray, actions: np.ndarray, seg_len: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pad a (k, .) segment to seg_len rows; returns (obs, actions, mask). k may be < seg_len."""
    k = len(obs)
    if k > seg_len:
        raise ValueError(f"segment of {k} steps is longer than T = {seg_len}")
    o = np.zeros((seg_len, obs.shape[-1]), dtype=np.float32)
    a = np.zeros((seg_len, actions.shape[-1]), dtype=np.float32)
    m = np.zeros(seg_len, dtype=np.float32)
    o[:k], a[:k], m[:k] = obs, actions, 1.0
    return o, a, m


class Buffers:
    """The four buffers of one run, built for the env's dimensions and the config's capacities."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        seg_len: int,
        learner_capacity: int,
        gate_capacity: int,
        pref_capacity: int,
        gate_obs_dim: int | None = None,
    ) -> None:
        self.obs_dim, self.act_dim, self.seg_len = obs_dim, act_dim, seg_len
        self.d_l = learner_buffer(obs_dim, act_dim, learner_capacity)
        self.d_g = gate_buffer(obs_dim, act_dim, seg_len, gate_capacity, gate_obs_dim)
        self.d_p = preference_buffer(obs_dim, act_dim, seg_len, pref_capacity)
        self.d_h = human_buffer(obs_dim, act_dim, learner_capacity)
        self.d_t = takeover_label_buffer(obs_dim, act_dim, learner_capacity)
        self.d_v = transition_buffer(obs_dim, learner_capacity)
        """Every executed step with the env's outcome, for conditions with ``records_transitions`` (BCVA)."""

    def named(self) -> dict[str, RingBuffer]:
        return {"d_l": self.d_l, "d_g": self.d_g, "d_p": self.d_p, "d_h": self.d_h, "d_t": self.d_t, "d_v": self.d_v}

    def state_dict(self) -> dict[str, Any]:
        return {k: b.state_dict() for k, b in self.named().items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for k, b in self.named().items():
            if k in state:  # a checkpoint from before D_v existed leaves it empty
                b.load_state_dict(state[k])
