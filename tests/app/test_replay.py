"""Replay = re-simulation, verified against a real recorded session on real MetaDrive."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from agsa.errors import UserError
from app.core.replay import (
    HEADING_TOLERANCE_RAD,
    POSE_TOLERANCE_M,
    VALUE_TOLERANCE,
    Replayer,
    episodes_of_block,
    load_episode,
    make_env,
)
from app.core.storage import StudyStore

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def _copy(db: Path, tmp_path: Path) -> Path:
    out = tmp_path / "copy.sqlite"
    shutil.copy(db, out)
    return out


@pytest.fixture(scope="module")
def env():
    """The module's one simulator (MetaDrive allows one per process), built by the first replay."""
    holder: dict = {}
    yield holder
    if holder.get("env") is not None:
        holder["env"].close()


def _replayer(rec, holder) -> Replayer:
    holder["env"] = make_env(rec.env_config, rec.split, holder.get("env"))
    return Replayer(rec, holder["env"])


def test_replay_reproduces_every_recorded_step(recorded_study: Path, env) -> None:
    with StudyStore(recorded_study) as store:
        (blk,) = [b for b in store.blocks(1) if b["block_index"] == 1]
        eps = episodes_of_block(store, blk["block_id"])
        recs = [load_episode(store, "P001", 1, e["episode"]) for e in eps]
    assert sum(len(r) for r in recs) >= 300 and sum(len(r.takeovers) for r in recs) >= 10
    assert any(r.cost_steps() for r in recs)
    for rec in recs:
        assert rec.has_pose and rec.split == "train"
        res = _replayer(rec, env).run()
        assert res.ok, res.summary()
        assert res.steps == len(rec)
        assert res.max_errors["position"] <= POSE_TOLERANCE_M and res.max_errors["heading"] <= HEADING_TOLERANCE_RAD
        assert res.max_errors["reward"] <= VALUE_TOLERANCE and res.max_errors["cost"] <= VALUE_TOLERANCE
        assert "verified" in res.summary()


def test_takeovers_carry_their_answers(recorded_study: Path) -> None:
    with StudyStore(recorded_study) as store:
        rec = load_episode(store, "P001", 1, 1)
        rows = store.query("SELECT * FROM takeovers WHERE block_id = ? ORDER BY takeover_id", (rec.block_id,))
    first = rec.steps[0]["env_step"]
    finished = [t for t in rec.takeovers if t.status == "finished"]
    assert len(finished) >= 2
    t = finished[1]
    row = next(r for r in rows if r["takeover_id"] == t.takeover_id)
    assert t.requested == row["requested_step"] - first and t.start == row["start_step"] - first
    assert rec.controllers()[t.start] == "human" and t.evaluation == row["evaluation"]
    assert rec.takeover_at(t.start) == t
    assert f"I={t.evaluation}" in t.answer_text()


def test_tampered_action_is_reported_at_its_step(recorded_study: Path, tmp_path: Path, env) -> None:
    db = _copy(recorded_study, tmp_path)
    with StudyStore(db) as store:
        rec = load_episode(store, "P001", 1, 1)
        k = next(i for i, s in enumerate(rec.steps) if i > 20 and (s["speed"] or 0) > 2.0)
        row = rec.steps[k]
        store.conn.execute("UPDATE steps SET exec_steer = ? WHERE block_id = ? AND env_step = ?",
                           (-0.9 if row["exec_steer"] > 0 else 0.9, rec.block_id, row["env_step"]))
        tampered = load_episode(store, "P001", 1, 1)
    res = _replayer(tampered, env).run()
    assert not res.ok and res.divergence is not None
    assert res.divergence.index == k and res.divergence.env_step == row["env_step"]
    assert res.divergence.error > res.divergence.tolerance
    assert f"diverged at step {k}" in res.summary()
    assert res.steps >= k + 1  # it went on showing what it could


def test_episode_recorded_without_poses_replays_unverified(recorded_study: Path, tmp_path: Path, env) -> None:
    db = _copy(recorded_study, tmp_path)
    with StudyStore(db) as store:
        store.conn.execute("UPDATE steps SET pos_x = NULL, pos_y = NULL, heading = NULL, speed = NULL")
        rec = load_episode(store, "P001", 1, 0)
    assert not rec.has_pose
    res = _replayer(rec, env).run()
    assert res.steps == len(rec) and not res.verified and not res.ok and res.divergence is None
    assert "WITHOUT verification" in res.summary() and "before poses" in res.summary()


def test_wrong_ids_are_clear_user_errors(recorded_study: Path) -> None:
    with StudyStore(recorded_study) as store:
        with pytest.raises(UserError, match="participant P999 not found"):
            load_episode(store, "P999", 1, 0)
        with pytest.raises(UserError, match="its blocks are 0, 1"):
            load_episode(store, "P001", 7, 0)
        with pytest.raises(UserError, match="session 3 of P001 not found"):
            load_episode(store, "P001", 1, 0, session_number=3)
        with pytest.raises(UserError, match="episode 99 not found"):
            load_episode(store, "P001", 1, 99)
        with pytest.raises(UserError, match="participant x'; DROP TABLE steps; -- not found"):
            load_episode(store, "x'; DROP TABLE steps; --", 1, 0)
        assert store.query_one("SELECT COUNT(*) AS n FROM steps")["n"] > 0


def test_cli_replay_verifies_and_refuses_a_wrong_participant(recorded_study: Path) -> None:
    base = [sys.executable, "main.py", "--offscreen", "replay", "--db", str(recorded_study), "--block", "1"]
    ok = subprocess.run([*base, "--participant", "P001", "--episode", "0"], cwd=ROOT, capture_output=True, text=True,
                        timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert "verified: pose, reward and cost match the record at every step" in ok.stdout
    bad = subprocess.run([*base, "--participant", "P042", "--episode", "0"], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert bad.returncode == 2 and bad.stderr.strip() == "error: participant P042 not found in this database"


def test_replay_out_writes_video_and_tendency_map(recorded_study: Path, tmp_path: Path, env) -> None:
    from app.core.replay_media import write_media

    with StudyStore(recorded_study) as store:
        rec = load_episode(store, "P001", 1, 0)
    rp = _replayer(rec, env)
    res, files = write_media(rp, tmp_path / "media", fps=10, size=240)
    assert res.ok and [f.name for f in files] == ["episode.mp4", "tendency_map.png"]
    video = files[0].read_bytes()
    assert video[4:8] == b"ftyp" and len(video) > 20_000
    png = files[1].read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def test_report_draws_one_tendency_map_per_block(recorded_study: Path, tmp_path: Path, env) -> None:
    from app.core.report import write_report

    if env.get("env") is not None:  # the report builds its own simulator (one per process)
        env["env"].close()
        env["env"] = None
    with StudyStore(recorded_study) as store:
        res = write_report(store, tmp_path / "rep")
    maps = [f for f in res.figures if f.startswith("tendency_map_block")]
    assert len(maps) == 1
    page = (tmp_path / "rep/index.html").read_text()
    assert f'src="{maps[0]}"' in page and "one episode per block" in page
