"""The ego pose on every step row, its migration, and its export (real sqlite files)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from app.core.export import export, read_tsv
from app.core.migrations import SCHEMA_VERSION
from app.core.recorder import Recorder
from app.core.session import StudySession
from app.core.storage import StudyStore
from app.core.version import app_version
from tests.app.study_helpers import old_database, step_row

POSE = ("pos_x", "pos_y", "heading", "speed")


def test_database_without_poses_upgrades_keeps_its_rows_and_exports(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite"
    old_database(path, version=2)
    with StudyStore(path) as store:
        assert store.schema_version == SCHEMA_VERSION
        (old,) = store.steps(1)
        assert (old["reward"], old["controller"]) == (0.5, "agent")
        assert all(old[k] is None for k in POSE)
        store.add_step(1, {**step_row(1), "pos_x": 12.5, "pos_y": -3.25, "heading": 0.5, "speed": 7.75})
        store.flush()
        new = store.steps(1)[1]
        assert tuple(new[k] for k in POSE) == (12.5, -3.25, 0.5, 7.75)
        res = export(store, tmp_path / "exp")
    rows = read_tsv(res.out / "sub-P001/ses-1/beh/sub-P001_ses-1_steps.tsv")
    assert [r["pos_x"] for r in rows] == ["n/a", "12.5"] and rows[1]["heading"] == "0.5"
    side = json.loads((res.out / "sub-P001/ses-1/beh/sub-P001_ses-1_steps.json").read_text())
    assert side["pos_x"]["Units"] == "m" and side["heading"]["Units"] == "rad" and side["speed"]["Units"] == "m/s"
    with StudyStore(path) as store:  # reopening migrates nothing again
        assert store.schema_version == SCHEMA_VERSION and len(store.steps(1)) == 2


def test_recorder_writes_the_pose_of_a_step_record(tmp_path: Path, pilot) -> None:
    """The loop's StepRecord carries x, y, heading and speed; NaN (no pose reported) becomes NULL."""
    from agsa.loop import StepRecord

    with StudyStore(tmp_path / "s.sqlite") as store:
        s = StudySession.new(store, pilot, "P001", app_version())
        bid = store.start_block(s.session_id, 1, "condition", "agsa", 10)
        rec = Recorder(store, bid)
        base = dict(episode=0, map_seed=100, controller="agent", agent_action=[0.0, 0.5], executed_action=[0.0, 0.5],
                    gate_tendency=0.1, gate_q0=0.0, gate_q1=-1.0, cost=0.0, reward=0.1, success=False,
                    route_completion=0.01, done=False)
        rec.record(StepRecord(env_step=0, **base, speed=3.5, x=101.25, y=-2.5, heading=-0.125))
        rec.record(StepRecord(env_step=1, **base))  # a toy env: no pose
        store.flush()
        a, b = store.steps(bid)
        assert (a["pos_x"], a["pos_y"], a["heading"], a["speed"]) == (101.25, -2.5, -0.125, 3.5)
        assert all(b[k] is None for k in POSE) and math.isnan(StepRecord(env_step=1, **base).x)
