"""experiments/reference_curves.py: an unfinished run is published from its checkpoint's curve (kept as curve.csv,
since the checkpoint is not), republished from that copy, and once it finishes, from its own files only."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import torch

from tests.scripts import load_script

rc = load_script("experiments/reference_curves.py")

IDENT = {"condition": "rlif", "participant": "hopper-medium-rlif", "seed": 0}
POINTS = [{"env_step": 10000, "test_normalized_return": 2.5, "human_attention_rate": 1.0, "human_steps": 7000,
           "takeovers": 1700}]


def _publish(monkeypatch, out: Path, *runs: Path) -> list[dict[str, str]]:
    monkeypatch.setattr(sys, "argv", ["reference_curves.py", str(out), *map(str, runs)])
    assert rc.main() == 0
    with (out / "table.csv").open() as fh:
        return list(csv.DictReader(fh))


def test_an_unfinished_run_keeps_its_curve_until_it_finishes(tmp_path: Path, monkeypatch) -> None:
    run = tmp_path / "runs" / "hopper-ref-medium-rlif-x-s0"
    run.mkdir(parents=True)
    (run / "run.json").write_text(json.dumps(IDENT))
    (run / "train_log.csv").write_text("env_step,window_takeovers,window_judged_needed,mean_stretch,"
                                       "window_penalised_share\n10000,100,0.5,3.0,0.4\n")
    torch.save({"extra": {"curve": POINTS}}, run / "checkpoint.pt")
    out = tmp_path / "published"
    rows = _publish(monkeypatch, out, run)
    assert [(r["env_step"], r["normalized_return"], r["finished"]) for r in rows] == [("10000", "2.5", "False")]
    assert rows[0]["judged_needed"] == "0.5" and rows[0]["participant_share"] == "0.7"
    copy = out / run.name
    assert (copy / "curve.csv").exists() and not (copy / "checkpoint.pt").exists()

    (run / "checkpoint.pt").unlink()  # the machine ended: republishing from the copy keeps the row
    assert [r["normalized_return"] for r in _publish(monkeypatch, out, copy)] == ["2.5"]

    with (run / "learning_curve.csv").open("w", newline="") as fh:  # the run finished (resumed elsewhere)
        w = csv.DictWriter(fh, fieldnames=list(POINTS[0]))
        w.writeheader()
        w.writerows([*POINTS, {**POINTS[0], "env_step": 20000, "test_normalized_return": 17.7}])
    (run / "metrics.json").write_text("{}")
    rows = _publish(monkeypatch, out, run)
    assert [(r["env_step"], r["normalized_return"], r["finished"]) for r in rows] == [
        ("10000", "2.5", "True"), ("20000", "17.7", "True")]
    assert not (copy / "curve.csv").exists()  # stale: the finished run's own curve is what is published
    assert (copy / "learning_curve.csv").exists() and (copy / "metrics.json").exists()
