"""Export: layout, every column against the database, sidecars, atomicity, refusal to overwrite."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from agsa.errors import UserError
from app.core.export import NA, export, fmt, read_tsv
from app.core.export_columns import COLUMNS
from app.core.session import StudySession
from app.core.storage import StudyStore
from app.core.version import app_version
from app.core.withdrawal import withdraw
from tests.app.study_helpers import complete_session

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def filled(tmp_path: Path, pilot):
    store = StudyStore(tmp_path / "study.sqlite")
    for pid in ("P001", "P002"):
        s = StudySession.new(store, pilot, pid, app_version())
        complete_session(s, n_steps=15)
        store.add_device_event(s.session_id, "keyboard", "connected", {"name": "kb\tx"})
        p = store.start_pause(s.session_id, None, "water")
        store.end_pause(p)
        store.add_note("private remark with a name", session_id=s.session_id, author="op")
    yield store
    store.close()


def _cell(v) -> str:
    return fmt(v)


def test_layout_and_dataset_description(filled: StudyStore, tmp_path: Path, pilot) -> None:
    out = tmp_path / "exp"
    res = export(filled, out)
    assert res.participants == ["P001", "P002"]
    for rel in ("dataset_description.json", "participants.tsv", "participants.json", "phenotype/agsa3item.tsv",
                "phenotype/agsa3item.json", "phenotype/pilotfeedback.tsv", "README.md"):
        assert (out / rel).is_file(), rel
    for kind in ("steps", "takeovers", "feedback", "blocks", "episodes", "evaluations", "pauses"):
        assert (out / f"sub-P001/ses-1/beh/sub-P001_ses-1_{kind}.tsv").is_file()
        assert (out / f"sub-P001/ses-1/beh/sub-P001_ses-1_{kind}.json").is_file()
    dd = json.loads((out / "dataset_description.json").read_text())
    assert dd["GeneratedBy"][0]["Version"] == app_version() and dd["BIDSVersion"]
    assert dd["ProtocolSHA256"] == [pilot.sha256]
    assert list((out / "protocols").glob("*.toml"))[0].read_text() == pilot.text
    # Recorded for withdrawal bookkeeping; no partial folder left behind.
    (e,) = filled.exports()
    assert e["export_id"] == res.export_id and e["scope"] == "study"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".exp.partial")]


def test_every_tsv_column_has_a_sidecar_entry(filled: StudyStore, tmp_path: Path) -> None:
    out = tmp_path / "exp"
    export(filled, out)
    tsvs = list(out.rglob("*.tsv"))
    assert len(tsvs) > 10
    for tsv in tsvs:
        head = tsv.read_text().split("\n")[0].split("\t")
        side = json.loads(tsv.with_suffix(".json").read_text())
        assert set(head) == set(side), tsv
        assert all(side[c]["Description"] for c in head)


def test_steps_match_database_column_by_column(filled: StudyStore, tmp_path: Path) -> None:
    out = tmp_path / "exp"
    export(filled, out)
    ses = filled.sessions("P002")[0]
    rows = read_tsv(out / "sub-P002/ses-1/beh/sub-P002_ses-1_steps.tsv")
    db_rows = []
    for b in filled.blocks(ses["session_id"]):
        for r in filled.steps(b["block_id"]):
            db_rows.append((b, r))
    assert len(rows) == len(db_rows) > 0
    db_cols = [c.name for c in COLUMNS["steps"] if c.name not in ("onset_s", "t_utc", "block_index", "attempt",
                                                                   "condition", "kind")]
    for got, (b, r) in zip(rows, db_rows):
        for col in db_cols:
            assert got[col] == _cell(r[col]), col
        assert (got["block_index"], got["condition"], got["kind"]) == (str(b["block_index"]), b["condition"], b["kind"])
        assert float(got["onset_s"]) == pytest.approx(r["t_mono"] - b["anchor_mono"], abs=1e-6)
        assert got["t_utc"].endswith("+00:00")
    # The remote-operation columns: values where the step had them, n/a where none was injected.
    lat = [(got["latency_ms"], got["input_age_ms"], got["speedup"]) for got in rows]
    assert ("n/a", "n/a", "n/a") in lat and any(x[0] != "n/a" for x in lat)
    for got in rows:
        if got["latency_ms"] != "n/a":
            e = int(got["env_step"])
            assert (float(got["latency_ms"]), float(got["input_age_ms"]), float(got["speedup"])) == (
                20.0 + e % 7, 31.25 + e, 1.5)
    side = json.loads((out / "sub-P002/ses-1/beh/sub-P002_ses-1_steps.json").read_text())
    assert side["latency_ms"]["Units"] == side["input_age_ms"]["Units"] == "ms"
    assert "latency" in side["latency_ms"]["Description"] and "speed-up" in side["speedup"]["Description"]


def test_takeovers_feedback_and_phenotype_match_database(filled: StudyStore, tmp_path: Path) -> None:
    out = tmp_path / "exp"
    export(filled, out)
    ses = filled.sessions("P001")[0]
    beh = out / "sub-P001/ses-1/beh"
    tk = read_tsv(beh / "sub-P001_ses-1_takeovers.tsv")
    db_tk = [r for b in filled.blocks(ses["session_id"]) for r in filled.takeovers(b["block_id"])]
    assert len(tk) == len(db_tk) > 0
    for got, r in zip(tk, db_tk):
        for col in ("takeover_id", "segment_index", "requested_step", "tendency", "start_step", "end_step",
                    "evaluation", "evaluation_rt_s", "preference", "preference_rt_s", "status"):
            assert got[col] == _cell(r[col]), col
    fb = read_tsv(beh / "sub-P001_ses-1_feedback.tsv")
    expected = [(str(r["takeover_id"]), q, _cell(r[q])) for r in db_tk for q in ("evaluation", "preference")
                if r[q] is not None]
    assert [(f["takeover_id"], f["question"], f["value"]) for f in fb] == expected
    assert tk[0]["preference"] == NA and tk[0]["segment_index"] == "0"  # the first segment has no p
    ph = read_tsv(out / "phenotype/agsa3item.tsv")
    db_ans = [a for s in filled.sessions() for a in filled.answers(s["session_id"]) if a["instrument_id"] == "agsa3item"]
    assert len(ph) == len(db_ans) == 2 * 2 * 3  # 2 participants x 2 blocks x 3 items
    for got, a in zip(ph, db_ans):
        for col in ("instrument_version", "item_id", "item_text", "value", "anchor_low", "anchor_high",
                    "presented_position", "response_time_s", "condition", "answered_utc"):
            assert got[col] == _cell(a[col]), col
        assert got["participant_id"].startswith("sub-P") and got["timing"] == "after-block"
    parts = read_tsv(out / "participants.tsv")
    assert [(p["participant_id"], p["number"], p["condition_order"], p["sessions_completed"]) for p in parts] == [
        ("sub-P001", "1", "agsa,pvp", "1"), ("sub-P002", "2", "pvp,agsa", "1")]


def test_operator_notes_not_exported_but_events_are(filled: StudyStore, tmp_path: Path) -> None:
    out = tmp_path / "exp"
    export(filled, out)
    text = "".join(p.read_text() for p in out.rglob("*") if p.is_file())
    assert "private remark" not in text
    devices = read_tsv(out / "sub-P001/ses-1/beh/sub-P001_ses-1_devices.tsv")
    assert devices[0]["detail"] == fmt(json.dumps({"name": "kb\tx"})) and "\t" not in devices[0]["detail"]


def test_refuses_existing_target_and_single_participant(filled: StudyStore, tmp_path: Path) -> None:
    out = tmp_path / "exp"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(UserError, match="already exists; exports never overwrite"):
        export(filled, out)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    one = export(filled, tmp_path / "one", participant_id="P002")
    assert one.participants == ["P002"]
    assert not (tmp_path / "one/sub-P001").exists() and (tmp_path / "one/sub-P002").is_dir()
    assert [p["participant_id"] for p in read_tsv(tmp_path / "one/participants.tsv")] == ["sub-P002"]
    with pytest.raises(UserError, match="not found"):
        export(filled, tmp_path / "two", participant_id="P009")


def test_withdrawal_tombstone_lists_earlier_exports(filled: StudyStore, tmp_path: Path) -> None:
    a = export(filled, tmp_path / "a")
    export(filled, tmp_path / "b", participant_id="P001")
    c = export(filled, tmp_path / "c", participant_id="P002")
    tomb = withdraw(filled, "P002")
    assert [e["export_id"] for e in tomb["exports"]] == [a.export_id, c.export_id]
    after = export(filled, tmp_path / "d")
    assert after.participants == ["P001"] and not (tmp_path / "d/sub-P002").exists()
    with pytest.raises(UserError, match="withdrew"):
        export(filled, tmp_path / "e", participant_id="P002")


def test_cli_export_and_refusal_message(filled: StudyStore, tmp_path: Path, capsys) -> None:
    import main

    filled.flush()
    db = filled.path
    cmd = [sys.executable, "main.py", "export", "--db", str(db), "--out", str(tmp_path / "cli")]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "exported 2 participant(s)" in r.stdout and (tmp_path / "cli/participants.tsv").is_file()
    assert main.main(cmd[2:]) == 2  # the same command again, in-process this time
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and "already exists" in err
