"""Does a trained gate ask where the judge would? The gate of a MuJoCo run's checkpoint against its participant's
judge, on the states the run's own mixed control visits (issue 22, step 2: why the literal gate's takeovers
teach the learner nothing).

    PYTHONPATH=. .venv/bin/python experiments/gate_vs_judge.py /work/runs/hopper-ref-medium-agsa-s0 \
        --protocol study_protocols/hopper_rlif.toml --decisions 3000 [--csv out.csv]

The run's configuration is rebuilt from its run.json (the condition and every setting that differs from the
defaults), its trainer from checkpoint.pt. Then the checkpoint's learner (sampling, as in training) and gate
drive Hopper on the training reset seeds with the run's participant: at every agent step the gate decides by
Eq. 1 (greedy: no epsilon), and the participant's judge gives its verdict on the learner's proposed action
(``judge(ctx).needed``: before the 95/5 coin). A takeover by the gate hands control to the participant for T
steps, as in the run. Printed: the judge's base rate over the decision states, the gate's ask rate, its
precision P(needed | ask), its recall P(ask | needed), the recall counting a takeover at the next decision too
(``recall_or_next``: a needed action let pass and the very next one, a step later, taken over), a gate that asks
at random at the same rate for scale (its precision is the base rate), and the gate's mean advantage
Q_g(s,1) - Q_g(s,0) where the judge calls the action needed and where it does not. A human-gated run (RLIF) asks by the participant's own rule (the judge, then the
95/5 coin). And the learner's critic at the same states: its mean Q(s, a_learner), its mean Q(s, a_participant)
(a sample of the participant's policy) and the share of states where it prefers the participant's action, i.e.
whether what the learner was taught ranks the expert's action above its own, as the judge does.

``--learner-from OTHER_RUN`` puts another run's learner (and its critic) in the seat: the gate of RUN then
judges proposals it was not trained against. A gate whose recall is much lower on its own learner's actions than
on a foreign learner's of similar quality has been learned around: its learner found the actions it misses.

``--judge-samples K`` (rlif-reference judges only) also estimates, at every decision, the judge's chance p of
calling the proposed action needed: the share of K fresh reference actions a_ref ~ pi_J(.|s) with
Q_J(s, a_l) < 0.99 Q_J(s, a_ref) (its own stream, so the figures above are unchanged). Printed by bins of p:
how often the gate asked, beside the chance RLIF's participant takes over, 0.05 + 0.90 p (the 95/5 coin on
the judge's verdict) — whether the gate asks with the judge's odds or thresholds them.

``--action-probe K`` (rlif-reference judges only) asks, at every decision state, whether the gate and the learner's
critic rank *actions* as the judge does — the only part of a takeover signal a learner can follow, since its policy
moves along the action, not the state. K actions around the proposed one (a + N(0, ``--probe-noise``), clipped to
the action box, on their own stream so the figures above are unchanged) are scored by the judge's critic Q_J(s, a_k)
(the rule's reference action is the same for all K, so Q_J alone orders them), by the gate's advantage
Q_g(s, a_k, 1) - Q_g(s, a_k, 0) (an action gate; a gate that sees the state only scores every a_k alike; a
failure-prediction gate by its classifier's logit p(s, a_k) - logit(threshold)) and by the
learner's critic Q(s, a_k). Printed: the mean over states of the within-state Spearman correlation of the gate's
advantage with -Q_J (1: it would rather take over the actions the judge values less), of the learner's critic with
Q_J (1: what the learner was taught orders its actions as the judge does), and the share of states where the gate's
decision differs between the K actions (where a change of action alone changes whether it takes over).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np
import torch

from agsa.checkpoint import load_checkpoint
from agsa.conditions import get_condition
from agsa.gating import gate_input
from agsa.participants import DriveContext, make_participant
from agsa.resolve import resolve_config
from agsa.sim import make_env
from agsa.trainer import Trainer
from app.core.protocol import load_protocol


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a run folder with run.json and checkpoint.pt")
    ap.add_argument("--protocol", type=Path, required=True, help="the run's protocol (its environment)")
    ap.add_argument("--decisions", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=12345, help="reset seeds and the participant's stream")
    ap.add_argument("--csv", type=Path, default=None, help="append one summary row here")
    ap.add_argument("--judge-samples", type=int, default=0,
                    help="reference actions per decision to estimate the judge's chance of 'needed' (0: off)")
    ap.add_argument("--action-probe", type=int, default=0,
                    help="actions per decision around the proposed one to rank by gate, critic and judge (0: off)")
    ap.add_argument("--probe-noise", type=float, default=0.3, help="std of the probe's action noise")
    ap.add_argument("--learner-from", type=Path, default=None,
                    help="another run folder whose learner proposes the actions (RUN's gate still decides)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    protocol = load_protocol(args.protocol)
    env = make_env(protocol.env_config(), split="train", seed=args.seed)
    run, trainer, agents, resolved = _restore(args.run, protocol, env, args.seed)
    participant = make_participant(run["participant"], seed=args.seed)
    if (args.judge_samples or args.action_probe) and not hasattr(participant.judgement, "judge_expert"):
        ap.error(f"--judge-samples and --action-probe need a participant judged by a fixed expert (rlif-reference); "
                 f"{run['participant']!r} judges by {participant.judgement.name!r}")
    T = resolved.cfg.algorithm.takeover_steps
    learner_trainer = trainer
    if args.learner_from is not None:
        _, learner_trainer, learner_agents, _ = _restore(args.learner_from, protocol, env, args.seed)
        agents.policy = learner_agents.policy
    # An imitation learner (DAgger, failure prediction, ...) has no critic: its figures are left empty.
    critic = getattr(getattr(learner_trainer.learner, "rl", learner_trainer.learner), "qf", None)
    score_gate = None if agents.gate is None else gate_scorer(agents.gate)
    human_gated = agents.gate is None
    asks, needed, q_l, q_h, chance, advantage, episode = [], [], [], [], [], [], []
    probes: list[dict[str, float]] = []
    n_episode = 0
    p_rng = np.random.default_rng([args.seed, 7])
    probe_rng = np.random.default_rng([args.seed, 11])
    obs, step = env.reset(), 0
    while len(asks) < args.decisions:
        a = agents.policy.act(obs, explore=True)
        ctx = DriveContext(env=env, obs=obs, agent_action=a, env_step=step)
        if human_gated:
            intervene = bool(participant.wants_takeover(ctx))
        else:  # past any epsilon schedule: Eq. 1 alone
            decision = agents.gate.decide(obs, a, env_step=10**9)
            intervene = bool(decision.intervene)
            advantage.append(decision.q1 - decision.q0)
        asks.append(intervene)
        episode.append(n_episode)
        needed.append(bool(participant.judgement.judge(ctx).needed))
        if args.judge_samples > 0:
            chance.append(judge_chance(participant.judgement, obs, a, args.judge_samples, p_rng))
        if args.action_probe > 0:
            probes.append(action_probe(
                obs, a, args.action_probe, args.probe_noise, probe_rng, -1.0, 1.0,  # the MuJoCo tasks' action box
                judge_q=lambda o, acts: participant.judgement.judge_expert.q_value(o, acts),
                gate_adv=score_gate,
                critic_q=None if critic is None else lambda o, acts: critic_values(critic, o, acts)))
        a_h = np.asarray(participant.act(ctx), np.float32)
        q = critic_values(critic, obs, np.stack([a, a_h])) if critic is not None else (float("nan"),) * 2
        q_l.append(float(q[0]))
        q_h.append(float(q[1]))
        for k in range(T if intervene else 1):
            act = (a_h if k == 0 else participant.act(DriveContext(env=env, obs=obs, agent_action=a, env_step=step))) \
                if intervene else a
            res = env.step(np.asarray(act, np.float32))
            obs, step = res.obs, step + 1
            if res.done:
                obs, n_episode = env.reset(), n_episode + 1
                break
    ask, need, ep = np.array(asks), np.array(needed), np.array(episode)
    # A needed action the gate let pass, then asked at the very next decision of the episode (one step later):
    # the gate is late, not blind.
    late = np.zeros_like(ask)
    late[:-1] = ~ask[:-1] & need[:-1] & ask[1:] & (ep[1:] == ep[:-1])
    adv = np.array(advantage) if advantage else np.full(len(ask), np.nan)
    row = {
        "run": args.run.name, "checkpoint_step": int(trainer.updates),
        "learner_from": (args.learner_from or args.run).name, "learner_step": int(learner_trainer.updates),
        "decisions": len(ask),
        "judge_base_rate": need.mean(), "gate_ask_rate": ask.mean(),
        "precision": need[ask].mean() if ask.any() else float("nan"),
        "recall": ask[need].mean() if need.any() else float("nan"),
        "recall_or_next": (ask | late)[need].mean() if need.any() else float("nan"),
        "random_gate_precision": need.mean(),
        "gate_advantage_needed": float(np.mean(adv[need])) if need.any() else float("nan"),
        "gate_advantage_unneeded": float(np.mean(adv[~need])) if (~need).any() else float("nan"),
        "critic_q_learner": float(np.mean(q_l)), "critic_q_participant": float(np.mean(q_h)),
        "critic_prefers_participant": float(np.mean(np.array(q_h) > np.array(q_l))) if critic is not None else float("nan"),
    }
    if probes:
        row.update(summarise_probes(probes))
    print("  ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))
    if chance:
        print_chance_bins(np.array(chance), ask)
    if args.csv is not None:
        append_row(args.csv, row)
    env.close()
    return 0


def append_row(path: Path, row: dict) -> None:
    """One summary row appended to a CSV (its header written first when the file is new), floats to 4 decimals.
    A row whose columns are not the file's (another reading's, e.g. with ``--action-probe``) is refused: appended,
    its values would sit under the wrong headers."""
    new = not path.exists() or path.stat().st_size == 0
    if not new:
        with path.open(newline="") as fh:
            header = next(csv.reader(fh), [])
        if header != list(row):
            raise SystemExit(f"{path} has the columns of another reading ({len(header)} columns, this row "
                             f"{len(row)}): give --csv a new file")
    with path.open("a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(row))
        if new:
            w.writeheader()
        w.writerow({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()})


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation of two samples without ties (continuous scores); nan if either is constant."""
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    rx, ry = np.argsort(np.argsort(x)), np.argsort(np.argsort(y))
    return float(np.corrcoef(rx, ry)[0, 1])


def action_probe(obs, action, k, noise, rng, low, high, judge_q, gate_adv, critic_q) -> dict[str, float]:
    """At one state: k actions around ``action`` ranked by the judge's critic, the gate's advantage (None: a
    human-gated run, or a gate the probe cannot score) and the learner's critic (None: an imitation learner).
    Returns the within-state rank correlations (the gate's advantage with -Q_J, the critic with Q_J) and whether
    the gate's decision (advantage > 0) differs among the k actions."""
    acts = np.clip(np.asarray(action, np.float32)[None] + noise * rng.standard_normal((k, len(action))), low, high)
    acts = acts.astype(np.float32)
    j = np.asarray(judge_q(obs, acts), np.float64)
    out = {} if critic_q is None else {"critic_rho": spearman(np.asarray(critic_q(obs, acts), np.float64), j)}
    if gate_adv is not None:
        g = np.asarray(gate_adv(obs, acts), np.float64)
        out["gate_rho"] = spearman(g, -j)
        out["gate_flips"] = float(bool((g > 0).any() and (g <= 0).any()))
    return out


def summarise_probes(probes: list[dict[str, float]]) -> dict[str, float]:
    """Means over the probed states (nan correlations, from constant scores, left out; their share reported)."""
    row = {}
    for key in ("gate_rho", "critic_rho", "gate_flips"):
        vals = np.array([p[key] for p in probes if key in p], np.float64)
        if vals.size:
            row[f"probe_{key}"] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")
            if key != "gate_flips":
                row[f"probe_{key}_undefined"] = float(np.mean(~np.isfinite(vals)))
    return row


def gate_scorer(gate):
    """The gate's score for K actions at one state, positive iff it would take over: AGSA's value gate
    Q_g(s, a_k, 1) - Q_g(s, a_k, 0) with the head it decides by, a failure-prediction gate (a classifier of the
    participant's decisions) logit p(s, a_k) - logit(threshold); None for a gate it cannot score (e.g.
    EnsembleDAgger's variance gate)."""
    if hasattr(gate, "q_batch"):
        def value_gate(obs, actions):
            q = gate.q_batch(np.stack([gate_input(obs, a, gate.options) for a in actions]))
            return q[:, 1] - q[:, 0]
        return value_gate
    if hasattr(gate, "logits"):
        return lambda obs, actions: gate.logits(obs, actions) - float(np.log(gate.threshold / (1.0 - gate.threshold)))
    return None


def critic_values(critic, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """The learner's critic Q(s, a_k) for each row of ``actions`` (the mean of its ensemble)."""
    x = torch.as_tensor(np.repeat(np.asarray(obs, np.float32)[None], len(actions), 0))
    with torch.no_grad():
        q = critic(x, torch.as_tensor(actions, dtype=torch.float32))  # (members, batch, 1)
    return q.reshape(-1, len(actions)).mean(0).numpy()


CHANCE_BINS = (0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0001)
"""Bins of the judge's chance p of calling an action needed."""


def judge_chance(judgement, obs: np.ndarray, action: np.ndarray, k: int, rng: np.random.Generator) -> float:
    """The share of k reference actions a_ref ~ pi_J(.|s) against which the rlif-reference judge calls `action`
    needed: Q_J(s, a) < threshold * Q_J(s, a_ref)."""
    expert = judgement.judge_expert
    with torch.no_grad():
        mean, log_std = expert.actor(torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1))
    eps = rng.standard_normal((k, mean.shape[1]))
    a_ref = np.tanh(mean.numpy() + np.exp(log_std.numpy()) * eps).astype(np.float32)
    q_ref = expert.q_value(obs, a_ref)
    q_l = expert.q_value(obs, np.asarray(action, np.float32)[None])[0]
    return float(np.mean(q_l < judgement.threshold * q_ref))


def chance_bins(chance: np.ndarray, ask: np.ndarray) -> list[dict[str, float]]:
    """Per bin of the judge's chance p: decisions, mean p, the gate's ask rate, RLIF's 0.05 + 0.90 p."""
    rows = []
    for lo, hi in zip(CHANCE_BINS[:-1], CHANCE_BINS[1:], strict=True):
        m = (chance >= lo) & (chance < hi)
        if m.any():
            p = float(chance[m].mean())
            rows.append({"lo": lo, "hi": min(hi, 1.0), "decisions": int(m.sum()), "mean_chance": p,
                         "gate_asks": float(ask[m].mean()), "rlif_takes_over": 0.05 + 0.90 * p})
    return rows


def print_chance_bins(chance: np.ndarray, ask: np.ndarray) -> None:
    print("judge's chance p    decisions  mean p  gate asks  RLIF's participant (0.05 + 0.90 p)")
    for r in chance_bins(chance, ask):
        print(f"[{r['lo']:.1f}, {r['hi']:.1f}]{'':10}{r['decisions']:>9}  {r['mean_chance']:.3f}   {r['gate_asks']:.3f}"
              f"      {r['rlif_takes_over']:.3f}")


def _restore(folder: Path, protocol, env, seed: int):
    """A run's trainer from its checkpoint and the agents it publishes (policy, and gate if it has one)."""
    run = json.loads((folder / "run.json").read_text())
    # A protocol's own condition (e.g. agsa-prior) names its registry method; run.json holds the protocol's name.
    names = {c.name for c in protocol.model.conditions}
    method = protocol.condition(run["condition"]).method_name if run["condition"] in names else run["condition"]
    resolved = resolve_config(method, ("run.json", run["settings"]))
    trainer = Trainer(env.obs_dim, env.act_dim, resolved, get_condition(method), run["seed"])
    load_checkpoint(folder / "checkpoint.pt", trainer)
    agents = trainer.make_agents(seed)
    weights = trainer.publish()
    agents.policy.load_weights(weights.policy)
    if agents.gate is not None:
        agents.gate.load_weights(weights.gate)
    return run, trainer, agents, resolved


if __name__ == "__main__":
    raise SystemExit(main())
