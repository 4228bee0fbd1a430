"""experiments/gate_vs_judge.py on real (tiny) Hopper runs of the reference protocol: a trained action gate
against its participant's judge, on its own learner's proposals and on another run's learner's."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agsa.config import EnvConfig, MapBlock
from agsa.participants.simulated import make_participant
from agsa.sim.mujoco_env import MujocoEnv

pytest.importorskip("mujoco")

from tests.scripts import load_script

ROOT = Path(__file__).resolve().parents[2]
gvj = load_script("experiments/gate_vs_judge.py")

PROTOCOL = ROOT / "study_protocols" / "hopper_rlif.toml"
SMALL = ["learner.hidden=[32,32]", "learner.critic_ensemble_size=2", "learner.batch_size=32", "learner.learning_starts=32",
         "gating.hidden=[32,32]", "gating.batch_size=32", "options.prior_expert_episodes=1"]
"""The reference protocol's settings shrunk so a run of a few hundred steps takes seconds."""


def _simulate(out: Path, seed: int, participant: str = "hopper-medium-rlif", condition: str = "agsa-action-gate") -> Path:
    sets = [a for s in SMALL for a in ("--set", s)]
    subprocess.run([sys.executable, str(ROOT / "main.py"), "simulate", "--protocol", str(PROTOCOL),
                    "--condition", condition, "--participant", participant, "--env-steps", "200",
                    "--seed", str(seed), "--out", str(out), "--db", "none", "--no-progress", "--eval-every", "0",
                    "--test-episodes", "1", *sets], check=True, cwd=ROOT, capture_output=True)
    assert (out / "checkpoint.pt").exists()
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> tuple[Path, Path]:
    """Two tiny agsa-action-gate runs (seeds 0 and 1), shared by the tests of this file."""
    root = tmp_path_factory.mktemp("gvj")
    return _simulate(root / "a", seed=0), _simulate(root / "b", seed=1)


def _rows(monkeypatch, csv_path: Path, run: Path, *extra: str) -> dict[str, str]:
    monkeypatch.setattr(sys, "argv", ["gate_vs_judge.py", str(run), "--protocol", str(PROTOCOL), "--decisions", "40",
                                      "--csv", str(csv_path), *extra])
    assert gvj.main() == 0
    return list(csv.DictReader(csv_path.open()))[-1]


def test_the_gate_is_read_against_the_judge_on_its_own_and_on_another_learners_proposals(runs, tmp_path, monkeypatch):
    a, b = runs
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
        assert float(r["recall_or_next"]) >= rec  # a takeover at the decision itself counts in both
        # Both sides count the decisions that were asked for and needed: P(ask) P(needed | ask) = P(needed) P(ask | needed).
        if ask > 0 and base > 0:
            assert ask * prec == pytest.approx(base * rec, abs=2e-4)


def test_the_judges_chance_leaves_the_figures_alone_and_is_binned(runs, tmp_path, monkeypatch, capsys):
    a, _ = runs
    out = tmp_path / "rows.csv"
    plain = _rows(monkeypatch, out, a)
    capsys.readouterr()
    with_chance = _rows(monkeypatch, out, a, "--judge-samples", "8")
    # The chance is estimated on its own stream: the decisions and verdicts are those of the plain run.
    assert plain == with_chance
    printed = capsys.readouterr().out
    assert "judge's chance p" in printed and "0.05 + 0.90 p" in printed
    counts = [int(line.split()[2]) for line in printed.splitlines() if line.startswith("[")]
    assert sum(counts) == 40  # every decision falls in one bin


def test_chance_bins_by_hand():
    chance = np.array([0.0, 0.05, 0.2, 0.95, 1.0, 1.0])
    ask = np.array([False, True, False, True, True, False])
    rows = gvj.chance_bins(chance, ask)
    assert [(r["lo"], r["decisions"]) for r in rows] == [(0.0, 2), (0.1, 1), (0.9, 3)]
    assert rows[0]["gate_asks"] == 0.5 and rows[0]["mean_chance"] == pytest.approx(0.025)
    assert rows[2]["gate_asks"] == pytest.approx(2 / 3) and rows[2]["rlif_takes_over"] == pytest.approx(0.05 + 0.9 * (2.95 / 3))


def test_the_judges_chance_follows_its_rule():
    judgement = make_participant("hopper-medium-rlif", seed=0).judgement
    env = MujocoEnv(EnvConfig(kind="mujoco", gym_id="Hopper-v5", train_maps=MapBlock(0, 10), test_maps=MapBlock(50, 1)),
                    seed=0)
    obs = env.reset(0)
    env.close()
    rng = np.random.default_rng(0)
    a = np.zeros(3, np.float32)
    q_l = judgement.judge_expert.q_value(obs, a[None])[0]
    assert q_l > 0  # Hopper's alive bonus: the judge's values at the start are positive
    # Q_J(s, a) < c Q_J(s, a_ref): never for a tiny c, always for a huge one (Q_J(s, a_ref) > 0 there too).
    for c, expected in ((1e-9, 0.0), (1e9, 1.0)):
        judgement.threshold = c
        assert gvj.judge_chance(judgement, obs, a, 16, rng) == expected


probe = load_script("experiments/gate_data_probe.py")


def test_the_probes_classifier_learns_a_separable_rule():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2000, 4)).astype(np.float32) * np.array([1.0, 10.0, 0.1, 1.0], np.float32)
    y = ((x[:, 0] + x[:, 1] / 10) > 0).astype(np.float32)  # features of different scales: standardised inside
    predict = probe.fit_classifier(x[:1000], y[:1000], epochs=20)
    assert np.mean((predict(x[1000:]) > 0.5) == (y[1000:] > 0.5)) > 0.95


def test_the_probe_reads_a_runs_d_g_against_the_judge(runs, tmp_path, monkeypatch):
    a, _ = runs
    out = tmp_path / "probe.csv"
    monkeypatch.setattr(sys, "argv", ["gate_data_probe.py", str(a), "--protocol", str(PROTOCOL), "--rows", "100",
                                      "--judge-samples", "8", "--epochs", "5", "--csv", str(out)])
    assert probe.main() == 0
    row = list(csv.DictReader(out.open()))[-1]
    assert int(row["rows"]) == 100 and 0 < int(row["takeover_rows"]) < 100
    assert int(row["classifier_train_rows"]) <= int(row["takeover_rows"])
    for k in ("answers_agree_with_judge", "certain_needed_share", "gate_asks_clear"):
        assert 0.0 <= float(row[k]) <= 1.0, k
    # The takeover rows' answers are the participant's own verdicts on the same (s, a): the judge agrees with them
    # wherever its chance is not a coin (the reference rule draws its verdict once per step).
    assert float(row["answers_agree_with_judge"]) > 0.8


def test_spearman_and_the_action_probe_by_hand():
    x = np.array([0.1, 0.5, 0.3, 0.9])
    assert gvj.spearman(x, 2 * x + 1) == pytest.approx(1.0) and gvj.spearman(x, -x) == pytest.approx(-1.0)
    assert np.isnan(gvj.spearman(x, np.ones(4)))  # a score that does not depend on the action: no ranking
    rng = np.random.default_rng(0)
    obs, a = np.zeros(5, np.float32), np.zeros(3, np.float32)
    judge = lambda o, acts: -np.sum(acts ** 2, axis=1)  # noqa: E731 - the judge prefers small actions
    # A gate that would rather take over the actions the judge values less, and a critic that agrees with the judge.
    p = gvj.action_probe(obs, a, 16, 0.3, rng, -1.0, 1.0, judge_q=judge, gate_adv=lambda o, acts: -judge(o, acts) - 0.05,
                         critic_q=judge)
    assert p["gate_rho"] == pytest.approx(1.0) and p["critic_rho"] == pytest.approx(1.0)
    assert p["gate_flips"] == 1.0  # some of the 16 actions are above the gate's 0.05, some below
    # A state-only gate scores all actions alike (undefined rank correlation, never a flip); an inverted critic.
    p = gvj.action_probe(obs, a, 16, 0.3, rng, -1.0, 1.0, judge_q=judge, gate_adv=lambda o, acts: np.full(len(acts), 0.2),
                         critic_q=lambda o, acts: -judge(o, acts))
    assert np.isnan(p["gate_rho"]) and p["gate_flips"] == 0.0 and p["critic_rho"] == pytest.approx(-1.0)
    row = gvj.summarise_probes([{"gate_rho": 1.0, "critic_rho": 0.5, "gate_flips": 1.0},
                                {"gate_rho": float("nan"), "critic_rho": -0.5, "gate_flips": 0.0}])
    assert row["probe_gate_rho"] == 1.0 and row["probe_gate_rho_undefined"] == 0.5
    assert row["probe_critic_rho"] == 0.0 and row["probe_gate_flips"] == 0.5


def test_the_action_probe_leaves_the_figures_alone(runs, tmp_path, monkeypatch):
    a, _ = runs
    out = tmp_path / "rows.csv"
    plain = _rows(monkeypatch, out, a)
    probed = _rows(monkeypatch, tmp_path / "probed.csv", a, "--action-probe", "8")
    # Its actions come from their own stream: the decisions and verdicts are the plain run's.
    assert {k: probed[k] for k in plain} == plain
    for k in ("probe_gate_rho", "probe_critic_rho"):
        assert -1.0 <= float(probed[k]) <= 1.0, k
    assert 0.0 <= float(probed["probe_gate_flips"]) <= 1.0


def test_the_judges_readings_need_a_fixed_judge(tmp_path, monkeypatch, capsys):
    run = _simulate(tmp_path / "paper-text", seed=0, participant="hopper-medium")  # the paper text's value rule
    for flag in ("--action-probe", "--judge-samples"):
        monkeypatch.setattr(sys, "argv", ["gate_vs_judge.py", str(run), "--protocol", str(PROTOCOL), "--decisions", "5",
                                          flag, "4"])
        with pytest.raises(SystemExit) as exc:
            gvj.main()
        assert exc.value.code == 2 and "need a participant judged by a fixed expert" in capsys.readouterr().err


def test_a_row_of_other_columns_is_not_appended_under_the_wrong_headers(tmp_path):
    out = tmp_path / "rows.csv"
    gvj.append_row(out, {"run": "a", "recall": 0.5})
    gvj.append_row(out, {"run": "b", "recall": 0.25})
    with pytest.raises(SystemExit, match="columns of another reading"):
        gvj.append_row(out, {"run": "c", "recall": 0.1, "probe_gate_rho": 0.2})
    assert list(csv.DictReader(out.open())) == [{"run": "a", "recall": "0.5"}, {"run": "b", "recall": "0.25"}]


def test_a_failure_prediction_gates_score_decides_as_it_does():
    from agsa.baselines.failure_prediction import FailurePredictionGate
    gate = FailurePredictionGate(5, 3, (16, 16), threshold=0.3)
    rng = np.random.default_rng(0)
    obs, acts = rng.normal(size=5).astype(np.float32), rng.uniform(-1, 1, (64, 3)).astype(np.float32)
    score = gvj.gate_scorer(gate)(obs, acts)
    assert [s > 0 for s in score] == [gate.decide(obs, a, 0).intervene for a in acts]
    assert np.ptp(score) > 0  # it sees the action


def test_an_imitation_learners_run_is_read_without_a_critic(tmp_path, monkeypatch):
    run = _simulate(tmp_path / "fp", seed=0, condition="failure-prediction")
    row = _rows(monkeypatch, tmp_path / "rows.csv", run, "--action-probe", "8")
    assert row["critic_q_learner"] == row["critic_prefers_participant"] == "nan"  # failure prediction imitates
    assert "probe_critic_rho" not in row
    assert -1.0 <= float(row["probe_gate_rho"]) <= 1.0  # its classifier is scored against the judge
    assert 0.0 <= float(row["gate_ask_rate"]) <= 1.0
