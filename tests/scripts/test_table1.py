"""experiments/table1.py: runs of several MuJoCo domains land in their own Table 1 rows, beside the paper's
values for that domain (hand-checked figures; the run folders are written as main.py simulate writes them)."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from tests.scripts import load_script

ROOT = Path(__file__).resolve().parents[2]
t1 = load_script("experiments/table1.py")


def _run(root: Path, name: str, gym_id: str, participant: str, condition: str, seed: int, score: float) -> Path:
    d = root / name
    d.mkdir()
    metrics = {
        "condition": condition, "protocol_condition": condition, "participant": participant, "seed": seed,
        "env_steps": 50000, "env_config": {"kind": "mujoco", "gym_id": gym_id},
        "test": {"episodes": 50, "normalized_return": score, "normalized_return_std": 1.5},
        "participant_alone": {"normalized_return": 70.0, "normalized_return_std": 2.0},
        "train": {"human_control_steps": 20000, "human_attention_rate": 1.0, "takeovers": 5000},
    }
    (d / "metrics.json").write_text(json.dumps(metrics))
    (d / "learning_curve.csv").write_text("env_step,human_steps,test_normalized_return\n10000,4000,20.0\n")
    return d


def test_each_domain_gets_its_rows_and_its_own_paper_values(tmp_path: Path, monkeypatch) -> None:
    runs = [
        _run(tmp_path, "hopper-ref-medium-rlif-s0", "Hopper-v5", "hopper-medium-rlif", "rlif", 0, 90.0),
        _run(tmp_path, "hopper-ref-medium-rlif-s1", "Hopper-v5", "hopper-medium-rlif", "rlif", 1, 94.0),
        _run(tmp_path, "walker2d-ref-medium-dagger-s0", "Walker2d-v5", "walker2d-medium-rlif", "dagger", 0, 30.0),
    ]
    (tmp_path / "unfinished").mkdir()  # no metrics.json: skipped, not an error
    out = tmp_path / "table"
    monkeypatch.setattr(sys, "argv", ["table1.py", "--out", str(out), *map(str, runs), str(tmp_path / "unfinished")])
    t1.main()

    rows = list(csv.DictReader((out / "table.csv").open()))
    assert [(r["domain"], r["level"], r["condition"]) for r in rows] == [
        ("Hopper", "medium", "rlif"), ("Walker2d", "medium", "dagger")]
    hopper, walker = rows
    assert float(hopper["normalized_return"]) == 92.0 and float(hopper["normalized_return_std"]) == 2.0
    assert hopper["seeds"] == "2" and hopper["std_over"] == "seeds"
    assert (float(hopper["paper_normalized_return"]), float(hopper["paper_normalized_return_std"])) == (92.40, 2.82)
    # Walker2d's DAgger is Table 1's Walker2d value, not Hopper's (38.70).
    assert (float(walker["paper_normalized_return"]), float(walker["paper_normalized_return_std"])) == (20.49, 3.15)
    assert walker["std_over"] == "test episodes" and float(walker["normalized_return_std"]) == 1.5

    md = (out / "table.md").read_text()
    assert md.startswith("# Table 1 (Hopper, Walker2d) in this harness")
    assert "| Hopper | Medium | — (paper 38.70 ± 3.70) |" in md  # Hopper's DAgger: no run, the paper's value
    assert "| Walker2d | Medium | **30.00** ± 1.50† (paper 20.49 ± 3.15) |" in md
    assert (out / "curves.png").stat().st_size > 0 and (out / "hopper-ref-medium-rlif-s1" / "metrics.json").exists()


def test_the_paper_table_has_every_domain_level_and_method() -> None:
    assert set(t1.PAPER) == {"Hopper", "Walker2d", "HalfCheetah"}
    for domain in t1.PAPER.values():
        assert set(domain) == {"low", "medium", "high"}
        assert all(set(row) == set(t1.PAPER_METHODS) for row in domain.values())
    assert t1.PAPER["HalfCheetah"]["medium"]["agsa"] == (88.63, 0.20)
    assert t1.PAPER["Walker2d"]["high"]["rlif"] == (65.53, 35.63)
