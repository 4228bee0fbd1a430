"""The MuJoCo judge on its own, before any learning run (issue 22 item 6): the share of actions each
profile's judgement calls "takeover needed", for actions of known quality.

    PYTHONPATH=. .venv/bin/python experiments/mujoco_judge_table.py --states 3000 --out docs/results/judge-mujoco
    PYTHONPATH=. .venv/bin/python experiments/mujoco_judge_table.py --env walker2d --states 3000 --out docs/results/judge-walker2d

States: those the top expert (Hopper's high one; Walker2d's fixed judge, the best snapshot reached) visits by its mean action on the training reset seeds (every 2nd step).
Actions judged at each state:
- ``untrained``: a sample of a freshly initialised SAC actor (the learner at step 0);
- ``near-expert 0.1`` / ``0.3``: the top expert's mean action + N(0, sigma), clipped to [-1, 1];
- ``expert samples``: a sample of the profile's own expert's policy (what the participant does).
The share is the judgement's verdict before any coin or profile error (``judge(ctx).needed``). A judge
that separates calls many untrained actions needed and few near-expert ones.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
import torch

from agsa.config import EnvConfig, MapBlock
from agsa.nets import GaussianActor
from agsa.participants import DriveContext, make_participant
from agsa.sim.mujoco_env import MujocoEnv

FAMILIES = {
    "hopper": ("Hopper-v5", "hopper-high",
               ["hopper-low", "hopper-medium", "hopper-high", "hopper-low-rlif", "hopper-medium-rlif", "hopper-high-rlif"]),
    "walker2d": ("Walker2d-v5", "walker2d-judge",
                 ["walker2d-low", "walker2d-medium", "walker2d-judge", "walker2d-low-rlif", "walker2d-medium-rlif"]),
}
"""Per task: Gymnasium id, the top expert's profile (whose visited states are judged), the profiles in the table."""
KINDS = ["untrained", "near-expert 0.1", "near-expert 0.3", "expert samples"]


def visited_states(n: int, seed: int, env_name: str = "hopper") -> list[np.ndarray]:
    gym_id, top, _ = FAMILIES[env_name]
    high = make_participant(top, seed=seed)
    env = MujocoEnv(EnvConfig(kind="mujoco", gym_id=gym_id, train_maps=MapBlock(0, 100_000),
                              test_maps=MapBlock(1_000_000, 50)), seed=seed)
    out: list[np.ndarray] = []
    obs, t, ep = env.reset(seed), 0, 0
    while len(out) < n:
        if t % 2 == 0:
            out.append(obs)
        res = env.step(high.expert.action(obs))
        obs, t = res.obs, t + 1
        if res.done:
            ep += 1
            obs = env.reset(seed + ep)
    env.close()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", choices=sorted(FAMILIES), default="hopper")
    ap.add_argument("--states", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    _, top, profiles = FAMILIES[args.env]
    states = visited_states(args.states, args.seed, args.env)
    high = make_participant(top, seed=args.seed).expert
    act_dim = high.action(states[0]).shape[0]
    torch.manual_seed(args.seed)
    untrained = GaussianActor(states[0].shape[0], act_dim, (256, 256))
    rng = np.random.default_rng(args.seed)
    rows = []
    for name in profiles:
        p = make_participant(name, seed=args.seed)
        shares = {}
        for kind in KINDS:
            needed = 0
            for i, s in enumerate(states):
                if kind == "untrained":
                    with torch.no_grad():
                        a = untrained.sample(torch.as_tensor(s, dtype=torch.float32)[None])[0][0].numpy()
                elif kind.startswith("near-expert"):
                    sigma = float(kind.split()[1])
                    a = np.clip(high.action(s) + rng.normal(0, sigma, act_dim), -1, 1).astype(np.float32)
                else:
                    a = p.expert.sample_action(s, rng)
                ctx = DriveContext(env=None, obs=s, agent_action=a, env_step=i)  # type: ignore[arg-type]
                needed += int(p.judgement.judge(ctx).needed)
            shares[kind] = needed / len(states)
        rows.append({"profile": name, "judgement": p.judgement.name, **shares})
        print(f"{name:22s} {p.judgement.name:15s} " + "  ".join(f"{k} {v:.3f}" for k, v in shares.items()), flush=True)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        with (args.out / "table.csv").open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=["profile", "judgement", *KINDS])
            w.writeheader()
            w.writerows(rows)
        lines = ["| profile | judgement | " + " | ".join(KINDS) + " |", "|---|---|" + "---|" * len(KINDS)]
        lines += [f"| `{r['profile']}` | {r['judgement']} | " + " | ".join(f"{r[k]:.2f}" for k in KINDS) + " |"
                  for r in rows]
        (args.out / "table.md").write_text(
            f"Share of actions judged 'takeover needed' on {len(states)} states `{top}` visits "
            f"(seed {args.seed}; `experiments/mujoco_judge_table.py`).\n\n" + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
