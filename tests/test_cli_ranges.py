"""Every numeric flag has a range: outside it one line, exit 2, nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.test_cli import ROOT, assert_one_line_error, run_main

PILOT = str(ROOT / "study_protocols" / "pilot.toml")


@pytest.mark.parametrize(("flag", "value"), [
    ("--block-steps", "-5"), ("--block-steps", "0"), ("--block-steps", "10000000000"), ("--practice-steps", "-1"),
    ("--test-episodes", "-1"), ("--seed", "-1"), ("--seed", "x" * 100_000), ("--resume", "0"),
])
def test_session_flag_out_of_range(tmp_path: Path, flag: str, value: str) -> None:
    db = tmp_path / "s.sqlite"
    args = ["session", "--db", str(db), "--protocol", PILOT, flag, value]
    if flag != "--resume":
        args += ["--participant-id", "P001"]
    proc = run_main(*args)
    assert_one_line_error(proc, flag)
    assert len(proc.stderr) < 400  # a 100 KB value is cut, not echoed
    assert not db.exists()


@pytest.mark.parametrize(("flag", "value"), [
    ("--env-steps", "0"), ("--env-steps", "-3"), ("--seed", "-1"), ("--test-episodes", "-1"),
    ("--eval-episodes", "-2"), ("--eval-every", "-1"), ("--checkpoint-every", "-1"),
])
def test_simulate_flag_out_of_range(tmp_path: Path, flag: str, value: str) -> None:
    out = tmp_path / "run"
    args = {"--env-steps": "10", "--out": str(out), "--db": str(tmp_path / "s.sqlite"), flag: value}
    proc = run_main("simulate", *[x for kv in args.items() for x in kv])
    assert_one_line_error(proc, flag)
    assert not out.exists() and not (tmp_path / "s.sqlite").exists()


@pytest.mark.parametrize(("flag", "value"), [
    ("--block-steps", "0"), ("--practice-steps", "-1"), ("--control-hz", "0"), ("--control-hz", "nan"),
    ("--seed", "-1"),
])
def test_app_flag_out_of_range(tmp_path: Path, flag: str, value: str) -> None:
    db = tmp_path / "s.sqlite"
    proc = run_main("--offscreen", "app", "--db", str(db), flag, value)
    assert_one_line_error(proc, flag)
    assert not db.exists()


@pytest.mark.parametrize(("args", "needle"), [
    (["benchmark", "--protocol", PILOT, "--conditions", "agsa", "--seeds", "-1", "--env-steps", "10"], "--seeds"),
    (["benchmark", "--protocol", PILOT, "--conditions", "agsa", "--jobs", "0", "--env-steps", "10"], "--jobs"),
    (["benchmark", "--protocol", PILOT, "--conditions", "agsa", "--env-steps", "0"], "--env-steps"),
    (["report", "--block", "0"], "--block"),
    (["demo", "--seed", "-1"], "--seed"),
])
def test_other_flags_out_of_range(tmp_path: Path, args: list[str], needle: str) -> None:
    extra = ["--out", str(tmp_path / "o")] if args[0] in ("benchmark", "report", "demo") else []
    proc = run_main(*args, *extra)
    assert_one_line_error(proc, needle)
    assert not (tmp_path / "o").exists()


def test_a_100kb_participant_id_is_cut_in_the_error(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    proc = run_main("session", "--db", str(db), "--protocol", PILOT, "--participant-id", "P" + "9" * 100_000)
    assert_one_line_error(proc, "participant ID", "100001 characters")
    assert len(proc.stderr) < 400 and not db.exists()
