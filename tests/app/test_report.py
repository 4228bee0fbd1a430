"""Report: HTML with the four figures and Table 4 / Table 5 shapes computed from the database."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agsa.errors import UserError
from app.core import report_data as rd
from app.core.report import write_report
from app.core.session import StudySession
from app.core.storage import StudyStore
from tests.app.study_helpers import complete_session, step_row


@pytest.fixture
def study(tmp_path: Path, pilot):
    store = StudyStore(tmp_path / "study.sqlite")
    for pid in ("P001", "P002", "P003"):
        complete_session(StudySession.new(store, pilot, pid, "0.1.0"), n_steps=40)
    yield store
    store.close()


def test_table4_numbers_match_the_steps(study: StudyStore) -> None:
    blocks = rd.block_metrics(study)
    assert len(blocks) == 6 and {b.condition for b in blocks} == {"agsa", "pvp"}
    agsa = [b for b in blocks if b.condition == "agsa"]
    # study_helpers: steps 0..39, human when i % 10 < 4 -> 16 human steps of 40.
    assert all((b.env_steps, b.human_steps, b.total_cost) == (40, 16, 0.0) for b in agsa)
    rows = {r["condition"]: r for r in rd.table4(blocks)}
    assert rows["agsa"]["involvement"] == "16 ± 0 (0.400 ± 0.000)" and rows["agsa"]["gating"] == "agent-gated"
    # PVP is human-gated: the participant monitors every step (the paper's 1.0).
    assert rows["pvp"]["involvement"] == "40 ± 0 (1.000 ± 0.000)" and rows["pvp"]["gating"] == "human-gated"
    assert rows["agsa"]["env_steps"] == "40 ± 0"
    ret = [b.last_evaluation["return_mean"] for b in agsa]
    assert rows["agsa"]["test_return"] == rd.fmt_ms(rd.mean_std(ret))


def test_table5_from_answers(study: StudyStore) -> None:
    rows = {r["condition"]: r for r in rd.table5(study)}
    assert set(rows) == {"agsa", "pvp"}
    vals = rd.questionnaire_values(study, "agsa3item")
    perf = [float(v) for v in vals["agsa"]["performance"]]
    assert len(perf) == 3
    assert rows["agsa"]["performance"] == f"{np.mean(perf):.1f} ± {np.std(perf, ddof=1):.1f}"


def test_resumed_chain_counts_each_step_once(tmp_path: Path, pilot) -> None:
    store = StudyStore(tmp_path / "s.sqlite")
    try:
        s = StudySession.new(store, pilot, "P001", "0.1.0")
        sid = s.session_id
        first = store.start_block(sid, 1, "condition", "agsa", 100)
        for i in range(60):
            store.add_step(first, step_row(i))
        store.end_block(first, "interrupted")
        second = store.start_block(sid, 1, "condition", "agsa", 100, attempt=2, resumed_from_block=first,
                                   start_env_step=50)
        for i in range(50, 100):
            store.add_step(second, step_row(i))
        store.end_block(second, "completed", 100)
        (b,) = rd.block_metrics(store)
        assert b.env_steps == 100 and [s["env_step"] for s in b.steps] == list(range(100))
    finally:
        store.close()


def test_report_writes_html_and_figures(study: StudyStore, tmp_path: Path) -> None:
    out = tmp_path / "rep"
    res = write_report(study, out)
    assert res.figures == ["learning_curves.png", "attention.png", "gating_trajectory.png", "questionnaires.png"]
    for f in res.figures:
        data = (out / f).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    page = (out / "index.html").read_text()
    assert "Table 4 shape" in page and "Table 5 shape" in page
    assert "16 ± 0 (0.400 ± 0.000)" in page and "Devotion (↓)" in page
    for f in res.figures:
        assert f'src="{f}"' in page
    with pytest.raises(UserError, match="not empty"):
        write_report(study, out)


def test_report_on_empty_database_and_cli(tmp_path: Path, capsys) -> None:
    import main

    db = tmp_path / "empty.sqlite"
    StudyStore(db).close()
    assert main.main(["report", "--db", str(db), "--out", str(tmp_path / "r")]) == 0
    assert "no condition blocks recorded yet" in (tmp_path / "r/index.html").read_text()
    assert main.main(["report", "--db", str(tmp_path / "nope.sqlite"), "--out", str(tmp_path / "r2")]) == 2
    err = capsys.readouterr().err
    assert "no study database" in err and err.strip().count("\n") == 0
