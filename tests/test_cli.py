"""User errors at the command line: one readable line naming the problem, exit 2, no traceback."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_main(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "main.py", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def assert_one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1, proc.stderr
    for n in needles:
        assert n in errors[0]


def test_unknown_profile(tmp_path):
    proc = run_main("simulate", "--participant", "expert-godlike", "--env-steps", "10", "--out", str(tmp_path / "o"))
    assert_one_line_error(proc, "expert-godlike", "expert-medium")


def test_missing_protocol_file(tmp_path):
    proc = run_main("simulate", "--protocol", str(tmp_path / "nope.toml"), "--env-steps", "10", "--out", str(tmp_path / "o"))
    assert_one_line_error(proc, "nope.toml")


def test_overlapping_train_and_test_maps(tmp_path):
    text = (ROOT / "study_protocols" / "pilot.toml").read_text()
    bad = tmp_path / "overlap.toml"
    bad.write_text(text.replace("[environment.test_maps]\nstart_seed = 1000", "[environment.test_maps]\nstart_seed = 102"))
    assert "start_seed = 102" in bad.read_text()
    proc = run_main("simulate", "--protocol", str(bad), "--env-steps", "10", "--out", str(tmp_path / "o"))
    assert_one_line_error(proc, "overlap")


def test_missing_database_for_export(tmp_path):
    proc = run_main("export", "--db", str(tmp_path / "none.sqlite"), "--out", str(tmp_path / "x"))
    assert_one_line_error(proc, "none.sqlite")


@pytest.mark.parametrize("cmd", ["simulate", "export", "report", "benchmark", "demo"])
def test_every_subcommand_has_help(cmd):
    proc = run_main(cmd, "--help", timeout=60)
    assert proc.returncode == 0 and "usage:" in proc.stdout
