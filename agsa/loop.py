"""Algorithm 1 as a step-wise state machine: one call advances one control step.

The same object runs headless (agsa/runner.py) and in the app. It asks the gate,
routes control to the learner or the participant, writes the buffers exactly as
Algorithm 1 says, and emits events. Training is not in here: the trainer owns the
networks and the loop only loads published weight copies (``load_weights``).

States: AGENT -> (gate says 1) ALERT -> HUMAN (T steps) -> ASK_EVALUATION
-> ASK_PREFERENCE -> AGENT. ``step()`` is valid in AGENT and HUMAN; the other
states wait for an answer (``acknowledge_takeover``, ``answer_evaluation``,
``answer_preference``), or ``answer_from_participant()`` headless.

Algorithm 1, line by line, and where each line is done:

======  ==========================================================  ==========================================
line    what                                                        where
======  ==========================================================  ==========================================
3       for each control step                                       ``InteractionLoop.step`` (one per call)
4       Q_g(s_t,1) > Q_g(s_t,0) and not previous_intervene           ``_agent_step`` (gate: agsa/gating.py
                                                                    ``ValueGate.decide``; ``_cooling_down``)
5       D_l <- (s_{t-1}, a_{t-1}, s_t, r_pi = -1)                   ``LearnerTransitions.takeover_starts``
                                                                    (agsa/learner_writes.py)
6       the participant drives T steps; I(s_t), p_t asked           ``_human_step`` (a segment ends at k = T,
                                                                    ``finished``), ``answer_evaluation``,
                                                                    ``answer_preference``
7       D_g <- (s_t, 1, s_{t+T}, I + lambda sum r_psi); D_p         ``_finish_segment`` writes the transition;
                                                                    r_g is computed when Q_g trains
                                                                    (agsa/gating.py ``ValueGateLearner``)
10      D_l <- (s_{t-1}, a_{t-1}, s_t, 0); D_g <- (s_t, 0, ...)     ``_agent_step`` (D_l: ``complete(0.0)``)
11      the learner acts one step; previous_intervene = False       ``_agent_step``
12      train pi_l, r_psi, Q_g                                      not here: agsa/trainer.py ``Trainer.train``,
                                                                    paced by agsa/block.py
======  ==========================================================  ==========================================

Every option not in the paper that changes what D_l receives is in agsa/learner_writes.py; human-gated
takeover lengths (extend, fixed, minimum, cooldown) are ``cfg.intervention`` (agsa/config.py).

Buffers, with s_t the state at which the gate is asked (Algorithm 1):
- line 5  (takeover at s_t):  D_l <- (s_{t-1}, a_{t-1}, s_t, r_pi = -1, done = 1)
- line 7  (segment done):     D_g <- (s_t, 1, s_{t+k}, I(s_t) + lambda sum r_psi(sigma)); D_p <- (sigma, sigma', p_t)
- line 10 (agent acts):       D_l <- (s_{t-1}, a_{t-1}, s_t, 0); D_g <- (s_t, 0, s_{t+1}, lambda r_psi(s_t, a_t))
The D_l transition of an agent step is completed one step later, when the gate's
answer at the next state is known. An episode that ends during a takeover resets the
environment (§3.3); the learner's trajectory already ended at the takeover.

Slowed alert (protocol ``freeze_during_prompts = false``): while the alert waits for the
participant, the app may call ``alert_step()``, which moves the car on with the learner's
deterministic proposal, throttle released (brake kept). Such a step is recorded as a
StepRecord with controller 'alert' and written to no buffer: the learner's trajectory
ended at s_t (line 5), the participant is not yet driving (no D_h), and it is not an
agent decision (no D_g 0-transition). It is part of the gate's 'intervene' option from s_t:
the D_g 1-transition still starts at s_t and ends at s_{t+j+k}, bootstrapped over j + k
steps (j alert steps, k driven by the participant); its reward is unchanged (I(s_t) and
r_psi of the participant's segment). An episode that ends during the alert withdraws the
takeover: no segment, no D_g entry, no questions (nobody drove); the alert's
TakeoverRequested stays in the record and is counted.
"""

from __future__ import annotations

import math
import pickle
from dataclasses import dataclass, field, fields, replace
from enum import Enum
from typing import Any, Protocol

import numpy as np
from psygnal import Signal

from agsa.buffers import Buffers, pad_segment
from agsa.conditions import Condition, get_condition
from agsa.config import AGSAConfig
from agsa.events import (
    DecisionJudged,
    EpisodeEnded,
    EpisodeStarted,
    Event,
    SegmentFinished,
    StepRecord,
    TakeoverRequested,
    TakeoverWithdrawn,
)
from agsa.gating import Gate, GateDecision, gate_input
from agsa.learner_writes import LearnerTransitions
from agsa.learners.base import ActingPolicy
from agsa.participants.base import DriveContext, GroundTruth, Participant, Segment
from agsa.resolve import ResolvedConfig, as_resolved


class EnvLike(Protocol):
    """What the loop needs of an environment (DrivingEnv, or a toy env in tests)."""

    obs_dim: int
    act_dim: int
    map_seed: int | None

    def reset(self, map_seed: int | None = None) -> np.ndarray: ...

    def step(self, action: np.ndarray) -> Any:
        """A StepResult-like object: obs, reward, cost, terminated, truncated, success,
        route_completion, done."""
        ...


class LoopState(Enum):
    AGENT = "agent"
    ALERT = "alert"
    HUMAN = "human"
    ASK_EVALUATION = "ask_evaluation"
    ASK_PREFERENCE = "ask_preference"


@dataclass
class Agents:
    """The acting side of a condition: the learner's policy copy and the gate (None if human-gated)."""

    policy: ActingPolicy
    gate: Gate | None

    def load_weights(self, weights: Any) -> None:
        """Load an ``ActingWeights`` published by the trainer."""
        self.policy.load_weights(weights.policy)
        if self.gate is not None and weights.gate:
            self.gate.load_weights(weights.gate)


@dataclass
class _Takeover:
    start_obs: np.ndarray
    start_step: int
    agent_action: np.ndarray
    segment: Segment = field(default_factory=Segment)
    prejudged_eval: int | None = None
    truth: GroundTruth | None = None
    end_obs: np.ndarray | None = None
    terminated: bool = False
    evaluation: int | None = None
    evaluation_rt: float | None = None
    alert_steps: int = 0
    """Coasting steps taken while the alert waited (slowed alert); 0 when the scene froze."""
    learner_pending: tuple[np.ndarray, np.ndarray] | None = None
    """(s_{t-1}, a_{t-1}) whose r_pi = -1 transition waits for s_{t+k} (option
    ``learner_continues_through_takeover``)."""


@dataclass
class LoopStats:
    env_steps: int = 0
    agent_steps: int = 0
    human_steps: int = 0
    takeovers: int = 0
    episodes_done: int = 0
    total_cost: float = 0.0
    successes: int = 0
    learner_transitions: int = 0
    """D_l transitions written."""
    learner_penalised: int = 0
    """D_l transitions written with r_pi = -1 (before a takeover, or a failure with failure_as_takeover)."""
    agent_failures: int = 0
    """Agent-controlled steps that were failures (``is_failure``, or a stagnation with that option)."""
    stagnations: int = 0
    """Stagnation failures (option ``stagnation_as_failure``)."""
    evaluations: int = 0
    evaluations_yes: int = 0
    """I(s_t) answers of 1 (takeover needed)."""
    truths: int = 0
    truths_yes: int = 0
    """Ground-truth 'needed' at the takeovers whose truth is known (simulated participants)."""


def is_failure(res: Any) -> bool:
    """A step that went wrong: a safety cost (a crash or leaving the road; SafeMetaDriveEnv does not end
    the episode on a crash) or an episode that terminated without arriving. A timeout is not a failure."""
    return float(res.cost) > 0.0 or (bool(res.terminated) and not bool(res.success))


class InteractionLoop:
    """Algorithm 1, lines 3-11, one control step per ``step()``."""

    sig_event = Signal(object)
    """Every event, as it happens: (event: EpisodeStarted | StepRecord | TakeoverRequested |
    SegmentFinished | EpisodeEnded)."""

    def __init__(
        self,
        env: EnvLike,
        agents: Agents,
        buffers: Buffers,
        cfg: AGSAConfig | ResolvedConfig,
        participant: Participant,
        condition: Condition | str = "agsa",
    ) -> None:
        self.env = env
        self.agents = agents
        self.buffers = buffers
        self.condition = get_condition(condition) if isinstance(condition, str) else condition
        # A ResolvedConfig is used as it is; a plain AGSAConfig is resolved here, once (agsa/resolve.py).
        cfg = as_resolved(cfg, self.condition).cfg
        self.cfg = cfg
        self.participant = participant
        self.T = cfg.algorithm.takeover_steps
        self.ask_eval = self.condition.asks_evaluation(cfg)
        self.ask_pref = self.condition.asks_preference(cfg)
        # An on-screen participant answers after driving; a simulated one judges I(s_t) at s_t,
        # while the simulator is still at that state (its judgement reads the vehicle).
        self.interactive = bool(getattr(participant, "interactive", False))
        self.state = LoopState.AGENT
        self.stats = LoopStats()
        self.episode = -1
        self.obs: np.ndarray | None = None
        self.previous_intervene = False
        self.needs_reset = True
        self.d_l_writes = LearnerTransitions(
            buffers.d_l, cfg.options, self.stats, takeover_done=self.condition.takeover_ends_learner_trajectory)
        """D_l's writes (lines 5 and 10 and the options that change them; agsa/learner_writes.py)."""
        self._slow_steps = 0
        """Consecutive slow agent steps (option ``stagnation_as_failure``)."""
        self._takeover: _Takeover | None = None
        self._previous_segment: Segment | None = None
        self._segments = 0
        self._ep = _EpisodeTally()
        self.last_decision = GateDecision(False, float("nan"))
        self.step_limit: int | None = None
        """The env step at which the block ends (its budget), or None. A takeover segment still running
        there ends early, as at an episode's end (k < T steps, then the questions), so a block never
        runs past its budget; the caller stops stepping once the loop is back in AGENT."""

    # -- public API ---------------------------------------------------------------------------
    @property
    def at_episode_boundary(self) -> bool:
        """True between episodes with nothing pending: the place to switch maps or checkpoint."""
        return self.needs_reset and self.state is LoopState.AGENT

    def load_weights(self, weights: Any) -> None:
        self.agents.load_weights(weights)

    def ensure_started(self) -> list[Event]:
        """Reset the environment if an episode must begin (done lazily by ``step``)."""
        events: list[Event] = []
        if self.needs_reset:
            self._reset(events)
        return self._emit(events)

    def step(self) -> list[Event]:
        """Advance one control step (states AGENT or HUMAN); returns what happened."""
        if self.state not in (LoopState.AGENT, LoopState.HUMAN):
            raise RuntimeError(f"step() called in state {self.state.name}; answer the pending prompt first")
        events: list[Event] = []
        if self.needs_reset:
            self._reset(events)
        if self.state is LoopState.AGENT:
            self._agent_step(events)
        else:
            self._human_step(events)
        return self._emit(events)

    def alert_step(self) -> list[Event]:
        """One coasting step while the alert waits (slowed alert; state ALERT). See the module doc.

        The car follows the learner's deterministic proposal with the throttle released (a
        brake it proposes is kept). Nothing enters D_l, D_g or D_h; the step is recorded with
        controller 'alert'. If the episode ends, the takeover is withdrawn and the state is AGENT.
        """
        self._require(LoopState.ALERT)
        tk, s = self._takeover, self.obs
        assert tk is not None and s is not None
        a_pi = np.asarray(self.agents.policy.act(s, explore=False), np.float32)
        coast = a_pi.copy()
        if coast.shape[0] > 1:
            coast[1] = min(float(coast[1]), 0.0)  # [steer, throttle/brake]: release the throttle only
        res = self.env.step(coast)
        tk.alert_steps += 1
        events: list[Event] = []
        self._record(events, "alert", a_pi, coast, self.last_decision, res)
        if res.done:
            self.d_l_writes.control_returns(tk.learner_pending, tk.start_obs, terminated=True)
            self._end_episode(events, res, in_takeover=True)
            events.append(TakeoverWithdrawn(self.stats.takeovers - 1, tk.alert_steps))
            self._takeover = None
            self.previous_intervene = False
            self.state = LoopState.AGENT
        return self._emit(events)

    def acknowledge_takeover(self) -> list[Event]:
        """ALERT -> HUMAN: the participant has taken the controls."""
        self._require(LoopState.ALERT)
        self.state = LoopState.HUMAN
        return []

    def answer_evaluation(self, evaluation: int, rt_s: float | None = None) -> list[Event]:
        """ASK_EVALUATION -> ASK_PREFERENCE (if there is a previous segment) or AGENT."""
        self._require(LoopState.ASK_EVALUATION)
        if evaluation not in (0, 1):
            raise ValueError(f"evaluation must be 0 or 1, got {evaluation!r}")
        tk = self._takeover
        assert tk is not None
        tk.evaluation, tk.evaluation_rt = int(evaluation), rt_s
        self.stats.evaluations += 1
        self.stats.evaluations_yes += int(evaluation)
        if tk.truth is not None:
            self.stats.truths += 1
            self.stats.truths_yes += int(tk.truth.needed)
        if self.ask_pref and self._previous_segment is not None:
            self.state = LoopState.ASK_PREFERENCE
            return []
        return self._emit(self._finish_segment(None, None))

    def answer_preference(self, preference: float, rt_s: float | None = None) -> list[Event]:
        """ASK_PREFERENCE -> AGENT, p_t in {0, 0.5, 1}."""
        self._require(LoopState.ASK_PREFERENCE)
        if preference not in (0.0, 0.5, 1.0):
            raise ValueError(f"preference must be 0, 0.5 or 1, got {preference!r}")
        return self._emit(self._finish_segment(float(preference), rt_s))

    def answer_from_participant(self) -> list[Event]:
        """Headless: let ``self.participant`` answer whatever is pending."""
        if self.state is LoopState.ALERT:
            return self.acknowledge_takeover()
        tk = self._takeover
        if self.state is LoopState.ASK_EVALUATION:
            assert tk is not None
            if tk.prejudged_eval is None:
                ctx = DriveContext(self.env, tk.start_obs, tk.agent_action, tk.start_step)  # type: ignore[arg-type]
                tk.prejudged_eval = int(self.participant.evaluate(ctx))
                tk.truth = self.participant.true_evaluation(ctx)
            return self.answer_evaluation(tk.prejudged_eval, None)
        if self.state is LoopState.ASK_PREFERENCE:
            assert tk is not None and self._previous_segment is not None
            return self.answer_preference(self.participant.prefer(tk.segment, self._previous_segment), None)
        return []

    def advance(self) -> list[Event]:
        """Headless convenience: answer anything pending from the participant, then ``step()``."""
        events: list[Event] = []
        while self.state not in (LoopState.AGENT, LoopState.HUMAN):
            events += self.answer_from_participant()
        return events + self.step()

    # -- Algorithm 1 --------------------------------------------------------------------------
    def _agent_step(self, events: list[Event]) -> None:
        s_t = self.obs
        assert s_t is not None
        a_pi = self.agents.policy.act(s_t, explore=True)
        ctx = DriveContext(self.env, s_t, a_pi, self.stats.env_steps)  # type: ignore[arg-type]
        if self.condition.human_gated:
            wants = not self._cooling_down() and self._participant_takes_over(ctx)
            decision = GateDecision(wants, float(wants))
        else:
            assert self.agents.gate is not None
            if self.condition.labels_takeovers:
                # Failure prediction imitates the participant's own takeover decisions (Liu et al. 2023a).
                label = float(self.participant.wants_takeover(ctx))
                self.buffers.d_t.append(obs=s_t, actions=a_pi, labels=label)
            decision = self.agents.gate.decide(s_t, a_pi, self.stats.env_steps)
            if self._oracle_decides():  # diagnostic option: the participant decides, the gate is logged
                wants = not self._cooling_down() and bool(self.participant.wants_takeover(ctx))
                decision = GateDecision(wants, decision.tendency, decision.q0, decision.q1)
        self.last_decision = decision
        if self.cfg.options.log_decision_truth and not self._cooling_down():
            truth = self.participant.true_evaluation(ctx)  # diagnostic (options.log_decision_truth)
            if truth is not None:
                events.append(DecisionJudged(self.stats.env_steps, bool(decision.intervene), bool(truth.needed)))
        # Line 4: Q_g(s_t,1) > Q_g(s_t,0) and not previous_intervene
        if decision.intervene and not self._cooling_down():
            tk = _Takeover(start_obs=s_t, start_step=self.stats.env_steps, agent_action=a_pi)
            self._slow_steps = 0  # stagnation counts the learner's own consecutive steps
            tk.learner_pending = self.d_l_writes.takeover_starts(decision.explored)  # line 5
            if self.ask_eval and not self.interactive:
                tk.prejudged_eval = int(self.participant.evaluate(ctx))
                tk.truth = self.participant.true_evaluation(ctx)
            self._takeover = tk
            self.stats.takeovers += 1
            self._ep.takeovers += 1
            # Human-gated: the participant already has the controls; no alert.
            self.state = LoopState.HUMAN if self.condition.human_gated else LoopState.ALERT
            events.append(TakeoverRequested(self.stats.env_steps, decision.tendency, self.stats.takeovers - 1))
            return
        # Lines 10-11: complete the learner's previous transition with r_pi = 0, then act.
        self.d_l_writes.complete(r_pi=0.0)
        res = self.env.step(a_pi)
        failed = is_failure(res) or self._stagnated(res)
        self.buffers.d_g.append(  # (s_t, 0, s_{t+1}, lambda r_psi(s_t, a_t))
            obs=gate_input(s_t, a_pi, self.cfg.options),
            gate_actions=0,
            eval_feedback=0.0,
            **_segment_fields(s_t[None], a_pi[None], self.T),
            next_obs=self._gate_next(res.obs),
            dones=float(res.terminated),
            steps=1.0,
            failures=float(failed),  # option options.missed_takeover_penalty reads it
        )
        self.d_l_writes.agent_stepped(s_t, a_pi, res.obs, bool(res.terminated), failed)
        self.previous_intervene = False
        self.stats.agent_steps += 1
        self.stats.agent_failures += int(failed)
        self._record(events, "agent", a_pi, a_pi, decision, res)
        if res.done:
            self.d_l_writes.episode_ends()
            self._end_episode(events, res, in_takeover=False)

    def _gate_next(self, obs: np.ndarray) -> np.ndarray:
        """D_g's next state as Q_g sees it: s', or s' with the learner's mean action there (option
        ``gate_sees_action``; the mean, so the learner's exploration stream is not drawn from)."""
        if not self.cfg.options.gate_sees_action:
            return obs
        return gate_input(obs, self.agents.policy.act(obs, explore=False), self.cfg.options)

    def _stagnated(self, res: Any) -> bool:
        """Option ``stagnation_as_failure``: the learner's ``stagnation_window_steps``-th slow step in a row."""
        if not self.cfg.options.stagnation_as_failure:
            return False
        self._slow_steps = self._slow_steps + 1 if float(res.speed) < self.cfg.options.stagnation_speed else 0
        if self._slow_steps >= self.cfg.options.stagnation_window_steps:
            self._slow_steps = 0
            self.stats.stagnations += 1
            return True
        return False

    def _human_step(self, events: list[Event]) -> None:
        tk = self._takeover
        s = self.obs
        assert tk is not None and s is not None
        a_pi = self.agents.policy.act(s, explore=False)  # the learner's proposal, for D_h and the view
        a_h = np.asarray(self.participant.act(DriveContext(self.env, s, a_pi, self.stats.env_steps)), np.float32)  # type: ignore[arg-type]
        res = self.env.step(a_h)
        tk.segment.append(s, a_h, res.reward, res.cost)
        self.buffers.d_h.append(
            obs=s,
            human_actions=a_h,
            agent_actions=a_pi,
            next_obs=res.obs,
            dones=float(res.terminated),
            starts=float(len(tk.segment) == 1),
        )
        self.stats.human_steps += 1
        self._ep.human_steps += 1
        self._record(events, "human", a_pi, a_h, self.last_decision, res)
        k = len(tk.segment)
        at_limit = self.step_limit is not None and self.stats.env_steps >= self.step_limit
        iv = self.cfg.intervention
        extend = self.condition.human_gated and iv.mode == "extend"
        length = (iv.min_steps or self.T) if extend else self.T
        finished = res.done or k >= length or at_limit
        if finished and extend and not res.done and not at_limit:
            # Human-gated, extend mode: control stays with the participant while they still want it.
            a_next = self.agents.policy.act(res.obs, explore=False)
            ctx = DriveContext(self.env, res.obs, a_next, self.stats.env_steps)  # type: ignore[arg-type]
            finished = not self._participant_takes_over(ctx)
        if not finished:
            return
        tk.end_obs, tk.terminated = res.obs, bool(res.terminated)
        self.d_l_writes.control_returns(tk.learner_pending, res.obs, terminated=bool(res.terminated))
        self.previous_intervene = True
        if res.done:
            self._end_episode(events, res, in_takeover=True)  # the env resets on the next step()
        if self.ask_eval:
            self.state = LoopState.ASK_EVALUATION
        elif self.ask_pref and self._previous_segment is not None:
            self.state = LoopState.ASK_PREFERENCE
        else:
            events += self._finish_segment(None, None)

    def _cooling_down(self) -> bool:
        """No takeover on the step right after one (``previous_intervene``, Algorithm 1 line 4); a human-gated
        condition with ``intervention.cooldown = False`` may take over again at once (PVP's fake human)."""
        if not self.previous_intervene:
            return False
        return self.cfg.intervention.cooldown or not self.condition.human_gated

    def _oracle_decides(self) -> bool:
        """Diagnostic options ``gate_oracle`` (always) and ``gate_oracle_until`` (before that env step): the
        participant's own takeover decision stands in for the gate's Eq. 1."""
        opts = self.cfg.options
        return opts.gate_oracle or self.stats.env_steps < opts.gate_oracle_until

    def _participant_takes_over(self, ctx: DriveContext) -> bool:
        """Human-gated: the participant's own decision, or the condition's rule (BC: always)."""
        rule = self.condition.takeover_rule_for(self.cfg)
        return bool(rule(self.participant, ctx) if rule is not None else self.participant.wants_takeover(ctx))

    def _finish_segment(self, preference: float | None, pref_rt: float | None) -> list[Event]:
        """Line 7: D_g <- (s_t, 1, s_{t+k}, ...), D_p <- (sigma, sigma', p_t); sigma' <- sigma."""
        tk = self._takeover
        assert tk is not None and tk.end_obs is not None
        seg = tk.segment
        # Human-gated segments last as long as the participant wants (often > T) and no gate learns from them.
        if not self.condition.human_gated:
            row = dict(
                gate_actions=1,
                **_segment_fields(seg.obs_array(), seg.act_array(), self.T),
                next_obs=self._gate_next(tk.end_obs),
                dones=float(tk.terminated),
                # bootstrap with gamma**(j+k) (see agsa/gating.py); j = 0 unless the alert was slowed
                steps=float(tk.alert_steps + len(seg)),
                failures=0.0,
            )
            self.buffers.d_g.append(obs=gate_input(tk.start_obs, tk.agent_action, self.cfg.options),
                                    eval_feedback=float(tk.evaluation or 0), **row)
            if self.cfg.options.gate_contrast_participant_action and tk.alert_steps == 0 and len(seg):
                # Option: the participant's own first action at s_t, taken over and "not needed" (config.py says why).
                self.buffers.d_g.append(obs=gate_input(tk.start_obs, seg.act_array()[0], self.cfg.options),
                                        eval_feedback=0.0, **row)
        if preference is not None and self._previous_segment is not None:
            prev = self._previous_segment
            o, a, m = pad_segment(seg.obs_array(), seg.act_array(), self.T)
            po, pa, pm = pad_segment(prev.obs_array(), prev.act_array(), self.T)
            self.buffers.d_p.append(
                seg_obs=o, seg_actions=a, seg_mask=m, prev_obs=po, prev_actions=pa, prev_mask=pm, prefs=preference
            )
        start = tk.start_step + tk.alert_steps  # the participant's first step
        event = SegmentFinished(
            segment=self._segments,
            start_step=start,
            end_step=start + len(seg),
            length=len(seg),
            evaluation=tk.evaluation if self.ask_eval else None,
            preference=preference,
            evaluation_rt_s=tk.evaluation_rt,
            preference_rt_s=pref_rt,
            evaluation_truth=None if tk.truth is None or not self.ask_eval else int(tk.truth.needed),
            truth_reasons=() if tk.truth is None or not self.ask_eval else tk.truth.reasons,
        )
        self._segments += 1
        self._previous_segment = seg
        self._takeover = None
        self.state = LoopState.AGENT
        return [event]

    # -- episodes and events ------------------------------------------------------------------
    def _reset(self, events: list[Event]) -> None:
        self.obs = np.asarray(self.env.reset(), dtype=np.float32)
        self.participant.begin_episode()
        self.episode += 1
        self.previous_intervene = False
        self.d_l_writes.drop()
        self._slow_steps = 0
        self.needs_reset = False
        self._ep = _EpisodeTally()
        events.append(EpisodeStarted(self.episode, self.env.map_seed, self.stats.env_steps))

    def _end_episode(self, events: list[Event], res: Any, in_takeover: bool) -> None:
        self.stats.episodes_done += 1
        self.stats.successes += int(res.success)
        events.append(
            EpisodeEnded(
                episode=self.episode,
                map_seed=self.env.map_seed,
                episodic_return=self._ep.ret,
                episodic_cost=self._ep.cost,
                success=bool(res.success),
                route_completion=float(res.route_completion),
                length=self._ep.length,
                ended_in_takeover=in_takeover,
                human_steps=self._ep.human_steps,
                takeovers=self._ep.takeovers,
            )
        )
        self.needs_reset = True

    def _record(
        self, events: list[Event], who: str, a_pi: np.ndarray, a_exec: np.ndarray, d: GateDecision, res: Any
    ) -> None:
        self._ep.ret += float(res.reward)
        self._ep.cost += float(res.cost)
        self._ep.length += 1
        self.stats.total_cost += float(res.cost)
        events.append(
            StepRecord(
                env_step=self.stats.env_steps,
                episode=self.episode,
                map_seed=self.env.map_seed,
                controller=who,
                agent_action=a_pi,
                executed_action=a_exec,
                gate_tendency=d.tendency,
                gate_q0=d.q0,
                gate_q1=d.q1,
                cost=float(res.cost),
                reward=float(res.reward),
                success=bool(res.success),
                route_completion=float(res.route_completion),
                done=bool(res.done),
                speed=float(getattr(res, "speed", math.nan)),
                failure=is_failure(res),
                x=float(getattr(res, "x", math.nan)),
                y=float(getattr(res, "y", math.nan)),
                heading=float(getattr(res, "heading", math.nan)),
            )
        )
        if self.condition.records_transitions:  # BCVA's value data: every executed step, whoever drove
            self.buffers.d_v.append(obs=self.obs, next_obs=res.obs, rewards=float(res.reward),
                                    terminated=float(res.terminated), truncated=float(res.truncated),
                                    success=float(res.success))
        self.stats.env_steps += 1
        self.obs = np.asarray(res.obs, dtype=np.float32)

    def _emit(self, events: list[Event]) -> list[Event]:
        for e in events:
            self.sig_event.emit(e)
        return events

    def _require(self, state: LoopState) -> None:
        if self.state is not state:
            raise RuntimeError(f"expected state {state.name}, loop is in {self.state.name}")

    # -- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue bit-for-bit; only at an episode boundary."""
        if not self.at_episode_boundary:
            raise RuntimeError("the loop can be checkpointed only between episodes")
        return {
            "stats": self.stats,
            "episode": self.episode,
            "segments": self._segments,
            "previous_segment": self._previous_segment,
            "policy": self.agents.policy.state_dict(),
            "gate": self.agents.gate.state_dict() if self.agents.gate is not None else None,
            "env": _env_state(self.env),
            "participant": _participant_state(self.participant, self.interactive),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        # A checkpoint of an older version lacks stats fields added since: they start at their defaults.
        self.stats = replace(LoopStats(), **{f.name: getattr(state["stats"], f.name)
                                             for f in fields(LoopStats) if hasattr(state["stats"], f.name)})
        self.episode = int(state["episode"])
        self._segments = int(state["segments"])
        self._previous_segment = state["previous_segment"]
        self.agents.policy.load_state_dict(state["policy"])
        if self.agents.gate is not None and state["gate"] is not None:
            self.agents.gate.load_state_dict(state["gate"])
        _load_env_state(self.env, state["env"])
        if state["participant"] is not None and not self.interactive:
            _load_participant_state(self.participant, state["participant"])
        self.state, self.needs_reset, self._takeover = LoopState.AGENT, True, None
        self.d_l_writes.drop()
        self.d_l_writes.stats = self.stats


@dataclass
class _EpisodeTally:
    ret: float = 0.0
    cost: float = 0.0
    length: int = 0
    human_steps: int = 0
    takeovers: int = 0


def _segment_fields(obs: np.ndarray, actions: np.ndarray, seg_len: int) -> dict[str, np.ndarray]:
    o, a, m = pad_segment(obs, actions, seg_len)
    return {"seg_obs": o, "seg_actions": a, "seg_mask": m}


def _participant_state(participant: Any, interactive: bool) -> Any:
    """A simulated participant's RNGs and queues (a person's state is not ours to save)."""
    if interactive:
        return None
    if hasattr(participant, "state_dict"):
        return {"state_dict": participant.state_dict()}
    return {"pickled": pickle.dumps(participant.__dict__)}


def _load_participant_state(participant: Any, state: dict[str, Any]) -> None:
    if "state_dict" in state:
        participant.load_state_dict(state["state_dict"])
    elif hasattr(participant, "load_state_dict"):
        # A checkpoint from before the driving participant had state_dict() pickled its whole __dict__,
        # whose judgement's bound methods unpickle onto an empty copy of it: take only the streams.
        old = pickle.loads(state["pickled"])  # noqa: S301 - our own checkpoint file
        participant.load_state_dict({"rngs": [old[n].bit_generator.state for n in participant.RNG_NAMES if n in old]})
    else:
        participant.__dict__.update(pickle.loads(state["pickled"]))  # noqa: S301 - our own checkpoint file


def _env_state(env: Any) -> Any:
    """The env's own RNG state (which map comes next); envs may offer state_dict() instead."""
    if hasattr(env, "state_dict"):
        return env.state_dict()
    rng = getattr(env, "_rng", None)  # DrivingEnv draws training map seeds from _rng
    return {"rng": rng.bit_generator.state} if rng is not None else None


def _load_env_state(env: Any, state: Any) -> None:
    if state is None:
        return
    if hasattr(env, "load_state_dict"):
        env.load_state_dict(state)
    elif getattr(env, "_rng", None) is not None:
        env._rng.bit_generator.state = state["rng"]
