"""``main.py benchmark``: grid parsing, Table 4 aggregation, and resumability with a real simulate cell."""

import argparse
import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from agsa.errors import UserError
from app.core.commands import benchmark as bench

ROOT = Path(__file__).resolve().parents[3]


def _args(**kw) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    argv = []
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}", str(v)]
    return p.parse_args(argv)


def _metrics(cond: str, seed: int, env_steps: int, human: int, control: int, succ: float, ret: float) -> dict:
    """A metrics.json as agsa/runner.py writes it (only the fields the table reads, plus identity)."""
    return {
        "condition": cond, "participant": "expert-medium", "seed": seed, "env_steps": env_steps,
        "train": {"human_involvement_steps": human, "human_control_steps": control, "total_safety_cost": 10.0 + seed},
        "test": {"episodic_return": ret, "episodic_cost": 1.0, "success_rate": succ, "route_completion": succ / 2},
        "participant_alone": {"success_rate": 0.5, "episodic_return": 200.0},
    }


def test_grid_names_are_checked():
    cells = bench.parse_grid(_args(protocol="x.toml", conditions="pvp,agsa", seeds="0,1", env_steps=10, out="o"))
    # Seed-major, so a grid cut short has every condition at the first seed.
    assert [c.key for c in cells] == ["pvp__expert-medium__s0", "agsa__expert-medium__s0",
                                      "pvp__expert-medium__s1", "agsa__expert-medium__s1"]
    with pytest.raises(UserError, match="unknown condition"):
        bench.parse_grid(_args(protocol="x.toml", conditions="pvp,nope", env_steps=10, out="o"))
    with pytest.raises(UserError, match="unknown profile"):
        bench.parse_grid(_args(protocol="x.toml", conditions="pvp", participants="alice", env_steps=10, out="o"))
    with pytest.raises(UserError, match="seeds"):
        bench.parse_grid(_args(protocol="x.toml", conditions="pvp", seeds="0,a", env_steps=10, out="o"))


def test_protocol_condition_names_are_cells():
    """A protocol's own condition (agsa-budget: method agsa + overrides) is accepted only with that protocol."""
    proto = ROOT / "study_protocols" / "benchmark.toml"
    cells = bench.parse_grid(_args(protocol=proto, conditions="agsa-budget,pvp", seeds="0", env_steps=10, out="o"))
    assert [c.condition for c in cells] == ["agsa-budget", "pvp"]
    with pytest.raises(UserError, match="unknown condition"):
        bench.parse_grid(_args(protocol=ROOT / "study_protocols" / "pilot.toml", conditions="agsa-budget",
                               env_steps=10, out="o"))


def test_cells_share_the_participant_alone_scores(tmp_path):
    args = _args(protocol="x.toml", conditions="pvp,agsa", seeds="0", env_steps=10, out=tmp_path)
    settings = bench._grid_settings(args)
    paths = set()
    for cell in bench.parse_grid(args):
        cmd = bench.simulate_command(cell, settings, tmp_path / "cells" / cell.key)
        paths.add(cmd[cmd.index("--participant-alone-cache") + 1])
    assert paths == {str(tmp_path / "participant_alone" / "expert-medium__s0.json")}


def test_interrupted_cell_resumes_from_its_checkpoint(tmp_path):
    args = _args(protocol="x.toml", conditions="pvp", env_steps=10, checkpoint_every=5, out=tmp_path)
    settings = bench._grid_settings(args)
    cell = bench.parse_grid(args)[0]
    cmd = bench.simulate_command(cell, settings, tmp_path)
    assert cmd[cmd.index("--checkpoint-every") + 1] == "5" and "--resume" not in cmd
    (tmp_path / "checkpoint.pt").write_bytes(b"")
    cmd = bench.simulate_command(cell, settings, tmp_path)
    assert cmd[cmd.index("--resume") + 1] == str(tmp_path / "checkpoint.pt")


def test_one_benchmark_per_folder(tmp_path):
    with bench._lock(tmp_path):
        assert (tmp_path / "benchmark.lock").read_text().isdigit()
        with pytest.raises(UserError, match="in use by another benchmark"):
            with bench._lock(tmp_path):
                pass
    assert not (tmp_path / "benchmark.lock").exists()
    (tmp_path / "benchmark.lock").write_text("999999999")  # a killed benchmark's lock is taken over
    with bench._lock(tmp_path):
        pass


def test_table_is_mean_and_std_over_seeds(tmp_path):
    cells = [bench.Cell("pvp", "expert-medium", s) for s in (0, 1)] + [bench.Cell("agsa", "expert-medium", 0)]
    data = [_metrics("pvp", 0, 100, 100, 60, 0.0, 10.0), _metrics("pvp", 1, 100, 100, 40, 1.0, 30.0),
            _metrics("agsa", 0, 100, 25, 25, 0.5, 50.0)]
    for c, m in zip(cells, data):
        (tmp_path / "cells" / c.key).mkdir(parents=True)
        (tmp_path / "cells" / c.key / "metrics.json").write_text(json.dumps(m))
    rows = {r["condition"]: r for r in bench.write_outputs(tmp_path, cells)}
    pvp = rows["pvp"]
    assert pvp["seeds"] == 2 and pvp["attention_rate"] == 1.0
    # Sample std (ddof = 1, agsa/table4.py): of (0, 1) it is sqrt(0.5); one seed has none.
    assert pvp["test_success_rate"] == 0.5 and pvp["test_success_rate_std"] == pytest.approx(0.5**0.5)
    assert pvp["test_return"] == 20.0 and pvp["total_safety_cost"] == 10.5
    assert rows["agsa"]["attention_rate"] == 0.25
    md = (tmp_path / "table.md").read_text()
    assert "| pvp | expert-medium | 2 | 100 (1.000) |" in md
    assert "mean ± sample std (ddof = 1) over seeds" in md
    assert "| agsa | expert-medium | 1 | 25 (0.250) | 100 | 10.0 | 50.00 |" in md  # one seed: the mean alone
    assert "The paper's Table 4" in md and "263.56" in md  # the paper's AGSA row beside ours
    with (tmp_path / "table.csv").open() as fh:
        got = {r["condition"]: r for r in csv.DictReader(fh)}
    assert float(got["pvp"]["test_return_std"]) == pytest.approx(200**0.5)
    assert float(got["pvp"]["test_route_completion"]) == 0.25 and "| 0.25 ± 0.35 |" in md
    assert (tmp_path / "learning_curves.png").stat().st_size > 1000


@pytest.mark.slow
def test_benchmark_resumes_and_runs_only_unfinished_cells(tmp_path):
    """Two cells finished already (their metrics.json), one real `simulate` cell (BC) to run."""
    text = (ROOT / "study_protocols" / "agsa_paper.toml").read_text().replace("horizon = 1000", "horizon = 40")
    protocol = tmp_path / "tiny.toml"
    protocol.write_text(text)
    out = tmp_path / "bench"
    done = [bench.Cell("bc", "expert-medium", 1), bench.Cell("bc", "expert-medium", 2)]
    for c in done:
        (out / "cells" / c.key).mkdir(parents=True)
        (out / "cells" / c.key / "metrics.json").write_text(json.dumps(_metrics("bc", c.seed, 60, 60, 60, 0.0, 5.0)))
    cmd = [sys.executable, str(ROOT / "main.py"), "benchmark", "--protocol", str(protocol), "--conditions", "bc",
           "--seeds", "0,1,2", "--env-steps", "60", "--test-episodes", "1", "--out", str(out)]
    env = {"PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT, timeout=900)  # a hang guard: Ray starts a local cluster for the cell
    assert r.returncode == 0, r.stdout + r.stderr
    assert "3 cells, 2 already finished, 1 to run" in r.stdout
    new = out / "cells" / "bc__expert-medium__s0"
    m = json.loads((new / "metrics.json").read_text())
    # BC in MetaDrive: the participant drives every step, the learner none, and D_h holds them all.
    assert m["condition"] == "bc" and m["env_steps"] == 60 and m["train"]["human_involvement_steps"] == 60
    assert m["train"]["agent_steps"] == 0 and m["train"]["buffer_sizes"]["d_h"] == 60
    for c in done:  # finished cells were not rerun
        assert not (out / "cells" / c.key / "log.txt").exists()
    with (out / "table.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 1 and rows[0]["seeds"] == "3"
    assert (out / "learning_curves.png").exists()

    # Run again (in-process, the same entry point): nothing left to do. With other settings: refused.
    argv = dict(protocol=protocol, conditions="bc", seeds="0,1,2", env_steps=60, test_episodes=1, out=out)
    before = (new / "metrics.json").stat().st_mtime_ns
    assert bench.run(_args(**argv)) == 0
    assert (new / "metrics.json").stat().st_mtime_ns == before
    with pytest.raises(UserError, match="other settings"):
        bench.run(_args(**{**argv, "env_steps": 61}))
