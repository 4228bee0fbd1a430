"""Is it the gate's data or its training? A run's D_g read against the judge (issue 22, step 2).

    PYTHONPATH=. .venv/bin/python experiments/gate_data_probe.py /work/runs/hopper-ref-medium-agsa-action-gate-s0 \
        --protocol study_protocols/hopper_rlif.toml [--rows 6000] [--csv out.csv]

For an action-seeing gate (``options.gate_sees_action``) of a MuJoCo run with an ``rlif-reference`` participant.
A sample of D_g's rows (s_t with the learner's proposed action, the gate's action a_g, the answer I(s_t) on the
takeover rows) is labelled with the judge's chance p of calling the action needed (experiments/gate_vs_judge.py
``judge_chance``, 32 reference actions). Printed:

- Q_g(s, a, 1) and Q_g(s, a, 0) of the checkpoint's gate where p > 0.9 and where p < 0.1, and the share of the
  certain-needed rows where Eq. 1 asks (its advantage > 0), on the rows the gate took over and on the others;
- a plain classifier (MLP 256 x 256, inputs standardised, cross-entropy) fit on half of the takeover rows' own
  answers I — the labels the gate had, selective as they are — and tested on the other half of all rows: its
  recall where p > 0.9 and its false asks where p < 0.1.

If the classifier finds the needed actions from the gate's own labels where Q_g does not, the gate's data are
enough and its training is what loses them. Not in the paper; a reading, not a condition.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np
import torch

from agsa.participants import make_participant
from agsa.sim import make_env
from app.core.protocol import load_protocol

_spec = importlib.util.spec_from_file_location("gate_vs_judge", Path(__file__).with_name("gate_vs_judge.py"))
assert _spec is not None and _spec.loader is not None
gvj = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("gate_vs_judge", gvj)
_spec.loader.exec_module(gvj)


def fit_classifier(x: np.ndarray, y: np.ndarray, epochs: int, seed: int = 0):
    """An MLP (256, 256) on standardised inputs, Adam 1e-3, cross-entropy; returns x -> P(y = 1)."""
    torch.manual_seed(seed)
    mu, sd = x.mean(0), x.std(0) + 1e-6
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 256), torch.nn.ReLU(), torch.nn.Linear(256, 256),
                              torch.nn.ReLU(), torch.nn.Linear(256, 1))
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    xt = torch.as_tensor((x - mu) / sd, dtype=torch.float32)
    yt = torch.as_tensor(y, dtype=torch.float32)
    for _ in range(epochs):
        perm = torch.randperm(len(xt))
        for b in range(0, len(xt), 256):
            j = perm[b:b + 256]
            loss = torch.nn.functional.binary_cross_entropy_with_logits(net(xt[j]).squeeze(-1), yt[j])
            opt.zero_grad()
            loss.backward()
            opt.step()

    def predict(z: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return torch.sigmoid(net(torch.as_tensor((z - mu) / sd, dtype=torch.float32)).squeeze(-1)).numpy()

    return predict


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a run folder with run.json and checkpoint.pt (an action-seeing gate)")
    ap.add_argument("--protocol", type=Path, required=True)
    ap.add_argument("--rows", type=int, default=6000, help="D_g rows sampled (all if fewer)")
    ap.add_argument("--judge-samples", type=int, default=32)
    ap.add_argument("--epochs", type=int, default=200, help="classifier epochs over its training rows")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--csv", type=Path, default=None, help="append one summary row here")
    args = ap.parse_args()
    torch.set_num_threads(1)
    protocol = load_protocol(args.protocol)
    env = make_env(protocol.env_config(), split="train", seed=args.seed)
    run, trainer, agents, resolved = gvj._restore(args.run, protocol, env, args.seed)
    if not resolved.cfg.options.gate_sees_action or agents.gate is None:
        raise SystemExit(f"{args.run.name}: not an action-seeing gate (options.gate_sees_action)")
    participant = make_participant(run["participant"], seed=args.seed)
    rng = np.random.default_rng(args.seed)
    d = trainer.buffers.d_g.all()
    x_all = np.asarray(d.obs)
    idx = rng.permutation(len(x_all))[:args.rows]
    x, a_g, answer = x_all[idx], np.asarray(d.gate_actions)[idx], np.asarray(d.eval_feedback)[idx]
    n_obs = env.obs_dim
    p = np.array([gvj.judge_chance(participant.judgement, r[:n_obs], r[n_obs:], args.judge_samples, rng) for r in x])
    with torch.no_grad():
        q = agents.gate.q(torch.as_tensor(x)).numpy()
    if q.ndim == 3:  # bootstrapped heads: their mean
        q = q.mean(1)
    sure, clear = p > 0.9, p < 0.1
    took = a_g == 1
    half = np.arange(len(x)) % 2 == 0
    predict = fit_classifier(x[half & took], answer[half & took], args.epochs, args.seed)
    asks = predict(x[~half]) > 0.5

    def share(mask: np.ndarray, of: np.ndarray) -> float:
        return float(of[mask].mean()) if mask.any() else float("nan")

    adv = q[:, 1] - q[:, 0]
    row = {
        "run": args.run.name, "checkpoint_step": int(trainer.updates), "rows": len(x),
        "takeover_rows": int(took.sum()), "answers_agree_with_judge": share(took, (answer > 0.5) == (p > 0.5)),
        "certain_needed_share": float(sure.mean()),
        "q1_needed": share(sure, q[:, 1]), "q0_needed": share(sure, q[:, 0]),
        "q1_clear": share(clear, q[:, 1]), "q0_clear": share(clear, q[:, 0]),
        "gate_asks_needed_taken": share(sure & took, adv > 0), "gate_asks_needed_other": share(sure & ~took, adv > 0),
        "gate_asks_clear": share(clear, adv > 0),
        "classifier_train_rows": int((half & took).sum()),
        "classifier_recall_needed": share(sure[~half], asks), "classifier_asks_clear": share(clear[~half], asks),
        "classifier_recall_needed_other": share((sure & ~took)[~half], asks),
    }
    print("  ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))
    if args.csv is not None:
        gvj.append_row(args.csv, row)
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
