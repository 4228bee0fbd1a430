"""experiments/gate_vs_judge.py on real (tiny) Hopper runs of the reference protocol: a trained action gate
against its participant's judge, on its own learner's proposals and on another run's learner's."""

from __future__ import annotations

import csv
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("gate_vs_judge", ROOT / "experiments" / "gate_vs_judge.py")
assert _spec is not None and _spec.loader is not None
gvj = importlib.util.module_from_spec(_spec)
sys.modules["gate_vs_judge"] = gvj
_spec.loader.exec_module(gvj)

PROTOCOL = ROOT / "study_protocols" / "hopper_rlif.toml"
SMALL = ["learner.hidden=[32,32]", "learner.critic_ensemble_size=2", "learner.batch_size=32", "learner.learning_starts=32",
         "gating.hidden=[32,32]", "gating.batch_size=32", "options.prior_expert_episodes=1"]
"""The reference protocol's settings shrunk so a run of a few hundred steps takes seconds."""


def _simulate(out: Path, seed: int) -> Path:
    sets = [a for s in SMALL for a in ("--set", s)]
    subprocess.run([sys.executable, str(ROOT / "main.py"), "simulate", "--protocol", str(PROTOCOL),
                    "--condition", "agsa-action-gate", "--participant", "hopper-medium-rlif", "--env-steps", "200",
                    "--seed", str(seed), "--out", str(out), "--db", "none", "--no-progress", "--eval-every", "0",
                    "--test-episodes", "1", *sets], check=True, cwd=ROOT, capture_output=True)
    assert (out / "checkpoint.pt").exists()
    return out


def _rows(monkeypatch, csv_path: Path, run: Path, *extra: str) -> dict[str, str]:
    monkeypatch.setattr(sys, "argv", ["gate_vs_judge.py", str(run), "--protocol", str(PROTOCOL), "--decisions", "40",
                                      "--csv", str(csv_path), *extra])
    assert gvj.main() == 0
    return list(csv.DictReader(csv_path.open()))[-1]


def test_the_gate_is_read_against_the_judge_on_its_own_and_on_another_learners_proposals(tmp_path, monkeypatch):
    a, b = _simulate(tmp_path / "a", seed=0), _simulate(tmp_path / "b", seed=1)
    out = tmp_path / "rows.csv"
    own = _rows(monkeypatch, out, a)
    same = _rows(monkeypatch, out, a, "--learner-from", str(a))
    other = _rows(monkeypatch, out, a, "--learner-from", str(b))
    # Putting the run's own learner in the seat explicitly changes nothing: the same seeds, the same decisions.
    assert {k: v for k, v in own.items()} == {k: v for k, v in same.items()}
    assert own["learner_from"] == "a" and other["learner_from"] == "b" and other["run"] == "a"
    # Another learner proposes other actions, so the decision states and the judge's verdicts differ.
    assert (other["judge_base_rate"], other["critic_q_learner"]) != (own["judge_base_rate"], own["critic_q_learner"])
    for r in (own, other):
        base, ask, prec, rec = (float(r[k]) for k in ("judge_base_rate", "gate_ask_rate", "precision", "recall"))
        assert 0 <= base <= 1 and 0 <= ask <= 1
        # Both sides count the decisions that were asked for and needed: P(ask) P(needed | ask) = P(needed) P(ask | needed).
        if ask > 0 and base > 0:
            assert ask * prec == pytest.approx(base * rec, abs=2e-4)
