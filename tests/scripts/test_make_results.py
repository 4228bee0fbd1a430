"""RESULTS.md is what the committed tables give, and a headline.toml that does not fit its table is
one clear line (scripts/make_results.py)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from tests.scripts import load_script

ROOT = Path(__file__).resolve().parents[2]
mr = load_script("scripts/make_results.py")


def test_results_page_matches_the_committed_tables() -> None:
    """Fails when a table.csv or headline.toml changed and RESULTS.md was not regenerated."""
    committed = (ROOT / "RESULTS.md").read_text(encoding="utf-8")
    assert mr.render(ROOT) == committed, "RESULTS.md is out of date: run `make results` and commit it"


def test_every_headline_links_its_folder_and_the_current_grid_is_on_the_page() -> None:
    page = (ROOT / "RESULTS.md").read_text(encoding="utf-8")
    headlines = sorted(p.parent.name for p in (ROOT / "docs" / "results").glob("*/headline.toml"))
    assert {"bench20k-s5", "hopper-medium-15k", "judge-mujoco"} <= set(headlines)
    for name in headlines:
        assert f"](docs/results/{name}/)" in page
    assert "docs/results/bench20k-danger/)" not in page  # superseded: no headline.toml, not a link


def _folder(root: Path, name: str, csv_text: str, toml_text: str) -> Path:
    d = root / "docs" / "results" / name
    d.mkdir(parents=True)
    (d / "table.csv").write_text(textwrap.dedent(csv_text).lstrip())
    (d / "headline.toml").write_text(textwrap.dedent(toml_text).lstrip())
    return d


HEAD = """
    title = "{title}"
    section = "{section}"
    order = {order}
    commit = "abc1234"
    command = "python main.py simulate --seed 0"
"""


def test_a_headline_pointing_at_a_missing_column_fails_with_a_clear_message(tmp_path: Path, capsys) -> None:
    _folder(tmp_path, "grid", """
        condition,test_success_rate,test_success_rate_std
        agsa,0.4,0.02
    """, HEAD.format(title="Grid", section="S", order=1) + """
    [[columns]]
    key = "condition"

    [[columns]]
    key = "test_succes_rate"
    digits = 2
    """)
    with pytest.raises(mr.HeadlineError) as err:
        mr.render(tmp_path)
    msg = str(err.value)
    assert "docs/results/grid/headline.toml" in msg and "columns[1].key = 'test_succes_rate'" in msg
    assert "condition, test_success_rate, test_success_rate_std" in msg  # the columns it does have
    assert mr.main(["--root", str(tmp_path)]) == 2
    out, errs = capsys.readouterr()
    assert errs.count("\n") == 1 and errs.startswith("make_results: ") and "test_succes_rate" in errs
    assert not (tmp_path / "RESULTS.md").exists()  # nothing written


def test_a_missing_std_column_and_an_unknown_key_fail_too(tmp_path: Path) -> None:
    d = _folder(tmp_path, "grid", "condition,x\nagsa,1\n", HEAD.format(title="G", section="S", order=1) + """
    [[columns]]
    key = "x"
    std = "x_std"
    """)
    with pytest.raises(mr.HeadlineError, match=r"columns\[0\]\.std = 'x_std' is not a column"):
        mr.render(tmp_path)
    (d / "headline.toml").write_text(textwrap.dedent(HEAD.format(title="G", section="S", order=1)).lstrip()
                                     + 'colums = []\n')
    with pytest.raises(mr.HeadlineError, match="unknown key.*colums"):
        mr.render(tmp_path)
    (d / "headline.toml").write_text(textwrap.dedent(HEAD.format(title="G", section="S", order=1)).lstrip()
                                     + 'table = "grid.csv"\n')
    with pytest.raises(mr.HeadlineError, match="its table docs/results/grid/grid.csv cannot be read"):
        mr.render(tmp_path)
    (d / "headline.toml").write_text(textwrap.dedent(HEAD.format(title="G", section="S", order='"1"')).lstrip())
    with pytest.raises(mr.HeadlineError, match="'order' must be an integer, got '1'"):
        mr.render(tmp_path)


def test_new_folders_are_picked_up_in_section_order_and_others_stay_off(tmp_path: Path) -> None:
    _folder(tmp_path, "perf-x", """
        commit,machine,metric,value,steps
        abc,box,loop / physics,0.612345,20000
        abc,other,loop / physics,0.5,1.0
    """, HEAD.format(title="Throughput ratios", section="Throughput", order=40) + """
    where = { machine = "box" }
    digits = 2
    """)
    _folder(tmp_path, "grid", """
        condition,steps,rate,succ,succ_std
        agsa,7900,0.395,0.4,nan
        mine,20000,1.0,0.1,0.05
    """, HEAD.format(title="Table 4", section="MetaDrive", order=10) + """
    paper_table = "app.core.grid.render:PAPER_TABLE4"

    [[columns]]
    key = "condition"

    [[columns]]
    key = "steps"
    steps = true
    rate = "rate"

    [[columns]]
    key = "succ"
    label = "Success"
    digits = 2
    std = "succ_std"
    paper = "succ"
    """)
    (tmp_path / "docs" / "results" / "old").mkdir()
    (tmp_path / "docs" / "results" / "old" / "table.csv").write_text("a\n1\n")
    page = mr.render(tmp_path)
    assert page.index("## MetaDrive") < page.index("## Throughput")
    assert "| agsa | 7.9K (0.395) | 0.40 (paper 0.40 ± 0.02) |" in page  # no std for nan; the paper beside
    assert "| mine | 20.0K (1.000) | 0.10 ± 0.05 |" in page  # a row the paper lacks: no "(paper ...)"
    # One digits for every column: a whole number stored as one (a step count) stays whole.
    assert "| abc | box | loop / physics | 0.61 | 20000 |" in page and "other" not in page
    assert "](docs/results/perf-x/)" in page and "docs/results/old" not in page
    assert "    python main.py simulate --seed 0" in page and "Commit: abc1234." in page
    assert mr.main(["--root", str(tmp_path), "--check"]) == 1  # no RESULTS.md yet
    assert mr.main(["--root", str(tmp_path)]) == 0
    assert mr.main(["--root", str(tmp_path), "--check"]) == 0
    assert (tmp_path / "RESULTS.md").read_text() == page
