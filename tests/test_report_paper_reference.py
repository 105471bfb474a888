"""The paper's Tables I-IV parsed from its markdown text, beside ours, and the claims' signs against them."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_report_tables import known_results

from riskpred.report import BootstrapConfig, build_paper_tables, build_table
from riskpred.report.claims import PAPER_CLAIMS, Claim, check_claims, paper_sign_agreement
from riskpred.report.paper_reference import (
    OURS_SOURCE,
    PAPER_SOURCE,
    PAPER_TABLES,
    expected_slices,
    paper_differences,
    paper_tables,
    reference_frame,
    reference_html,
    write_paper_tables,
)
from riskpred.report.tables import SCHEME_LABELS, TABLE_SPECS

PAPER_LABELS = {"baseline": "Baseline", "location_risk": "Location-Risk", "non_stationary": "Non-Stationary",
                "location_risk+non_stationary": "Location-Risk+ Non-Stationary"}  # as the paper prints them


@pytest.fixture(scope="module")
def paper_path(shared_data: Path) -> Path:
    path = shared_data.parent / "paper" / "risk-aware-trajectory-prediction.md"
    if not path.is_file():
        pytest.skip(f"the paper's text not found at {path}")
    return path


@pytest.fixture(scope="module")
def paper() -> dict[str, pd.DataFrame]:
    """The committed tables, what every chapter reads (no paper text needed)."""
    return paper_tables()


def test_the_committed_tables_are_the_papers_text(paper, paper_path, tmp_path):
    """riskpred paper-tables on the paper's text writes the committed file byte for byte."""
    parsed = paper_tables(paper_path)
    assert list(parsed) == list(paper) == [spec.key for spec in TABLE_SPECS]
    for key in parsed:
        pd.testing.assert_frame_equal(paper[key], parsed[key], check_exact=True)
    from riskpred import cli

    assert cli.main(["paper-tables", "--paper", str(paper_path), "--out", str(tmp_path / "tables.csv")]) == 0
    assert (tmp_path / "tables.csv").read_bytes() == PAPER_TABLES.read_bytes()


def _row_cells(path: Path, key: str, starts: str) -> list[str]:
    """The cells (after the label) of the first table line starting with ``starts`` below ``TABLE <key>``."""
    lines = path.read_text(encoding="utf-8").splitlines()
    heading = lines.index(f"TABLE {key}")
    line = next(line for line in lines[heading + 1:] if line.startswith(starts))
    return [c.strip() for c in line.strip().strip("|").split("|")][1:]


def _printed(cell: str) -> float:
    return float(cell.replace("**", ""))


def test_real_paper_cells_match_its_text(paper, paper_path):
    header = _row_cells(paper_path, "I", "| Model |")
    slices = _row_cells(paper_path, "I", "| | all |")
    base = _row_cells(paper_path, "I", "| Baseline |")
    col = 12  # the first column of the @4s group
    assert "@4s" in header[col] and slices[col] == "all"
    assert paper["I"].loc["baseline", (4.0, "all")] == _printed(base[col])
    # a bold cell: Location-Risk @1s all is printed **0.06** in Table I
    lr = _row_cells(paper_path, "I", "| Location-Risk |")
    assert lr[0].startswith("**") and paper["I"].loc["location_risk", (1.0, "all")] == _printed(lr[0])
    # the high-speed slice: "$>14m/s$" in the text, ">14m/s" here
    ns = _row_cells(paper_path, "I", "| Non-Stationary |")
    assert slices[15] == "$>14m/s$"
    assert paper["I"].loc["non_stationary", (4.0, ">14m/s")] == _printed(ns[15])
    # Table III holds negative values; Table IV three decimals and three slices per horizon
    both = _row_cells(paper_path, "III", "| Location-Risk+ Non-Stationary |")
    assert paper["III"].loc["location_risk+non_stationary", (2.0, "H")] == _printed(both[7]) < 0
    ped = _row_cells(paper_path, "IV", "| Baseline |")
    assert paper["IV"].loc["baseline", (4.0, "H")] == _printed(ped[11])
    # every cell of every table against its row in the text
    for key, table in paper.items():
        for scheme, label in PAPER_LABELS.items():
            printed = [_printed(c) for c in _row_cells(paper_path, key, f"| {label} |")]
            np.testing.assert_array_equal(table.loc[scheme].to_numpy(), printed, err_msg=f"{key} {scheme}")


def test_paper_tables_have_the_shape_of_ours(paper):
    ours = build_paper_tables(known_results(), bootstrap=BootstrapConfig(n_resamples=20))
    assert set(paper) == {s.key for s in TABLE_SPECS} == set(ours)
    for key, table in paper.items():
        mine = ours[key].values
        assert list(table.index) == list(mine.index) and table.index.name == mine.index.name == "scheme"
        assert table.columns.equals(mine.columns) and table.columns.names == ["horizon_s", "slice"]
        assert (table.dtypes == np.float64).all()
        assert table.shape == mine.shape


def test_differences_are_scheme_minus_baseline(paper, paper_path):
    diff = paper_differences(paper)["I"]
    base = _row_cells(paper_path, "I", "| Baseline |")
    ns = _row_cells(paper_path, "I", "| Non-Stationary |")
    assert diff.loc["non_stationary", (4.0, ">14m/s")] == pytest.approx(_printed(ns[15]) - _printed(base[15]))
    assert "baseline" not in diff.index and list(diff.columns) == list(paper["I"].columns)
    tie = paper_differences(paper)["I"].loc["non_stationary", (1.0, ">14m/s")]  # 0.29 both, as printed
    assert _printed(ns[3]) == _printed(base[3]) and tie == 0.0


def test_reference_frame_puts_the_paper_beside_ours(paper):
    ours = build_table(known_results(), TABLE_SPECS[0], bootstrap=BootstrapConfig(n_resamples=20))
    frame = reference_frame(ours, paper["I"])
    assert list(frame.columns.get_level_values("source").unique()) == [OURS_SOURCE, PAPER_SOURCE]
    assert "nuScenes v1.0-trainval" in PAPER_SOURCE
    assert list(frame.index) == list(ours.values.index)
    column = (4.0, "all")
    assert frame.loc["baseline", (PAPER_SOURCE, *column)] == paper["I"].loc["baseline", column]
    assert frame.loc["baseline", (OURS_SOURCE, *column)] == round(ours.values.loc["baseline", column], 2)
    # a build with only two schemes still shows all four of the paper's rows
    two = known_results().query("scheme in ['baseline', 'location_risk']")
    partial = reference_frame(build_table(two, TABLE_SPECS[1], bootstrap=BootstrapConfig(n_resamples=20)),
                              paper["II"])
    assert list(partial.index) == list(paper["II"].index)
    assert partial[OURS_SOURCE].loc["non_stationary"].isna().all()
    assert partial[PAPER_SOURCE].notna().all().all()
    with pytest.raises(ValueError, match=r"Table I: the paper table's slices \['all', 'L', 'H'\]"):
        reference_frame(ours, paper["IV"])
    # the blocks of the chapter: each table present, in order, under its label
    tables = {spec.key: build_table(known_results(), spec, bootstrap=BootstrapConfig(n_resamples=20))
              for spec in reversed(TABLE_SPECS)}
    page = reference_html(tables, paper, "the study")
    starts = [page.index(f"<b>Table {key}.</b>") for key in ("I", "II", "III", "IV")]
    assert starts == sorted(starts) and page.count("<table") == 4 and page.count("the study beside the") == 4
    assert "<b>Table II.</b>" not in reference_html({"I": tables["I"]}, paper)
    assert list(reference_frame(ours, paper["I"], "the study").columns.get_level_values("source").unique()) == [
        "the study", PAPER_SOURCE]


def test_every_claim_sign_agrees_with_the_paper(paper):
    agreement = paper_sign_agreement(paper)
    assert len(agreement) == len(PAPER_CLAIMS)
    disagree = agreement[agreement["agrees"] == False]  # noqa: E712 (None means a printed tie)
    assert disagree.empty, f"claims whose sign the paper's table contradicts:\n{disagree}"
    assert agreement["agrees"].notna().all(), agreement[agreement["agrees"].isna()]


def test_a_wrong_sign_and_a_printed_tie_are_reported(paper):
    claims = (Claim("NS regresses high-speed vehicles", "I", "non_stationary", 4.0, ">14m/s", False),
              Claim("NS improves high-speed vehicles @1s", "I", "non_stationary", 1.0, ">14m/s", True),
              Claim("no such cell", "I", "non_stationary", 5.0, "all", True))
    out = paper_sign_agreement(paper, claims)
    assert out.loc[0, "agrees"] is False and out.loc[0, "paper_difference"] < 0
    assert out.loc[1, "agrees"] is None and "0 at its printed precision" in out.loc[1, "note"]
    assert out.loc[2, "agrees"] is None and "not in the paper" in out.loc[2, "note"]


def test_check_claims_adds_the_paper_cell(paper):
    tables = build_paper_tables(known_results(), bootstrap=BootstrapConfig(n_resamples=50))
    plain = check_claims(tables)
    with_paper = check_claims(tables, paper=paper)
    assert not {"paper_baseline", "paper_value", "paper_difference"} & set(plain.columns)
    pd.testing.assert_frame_equal(with_paper[list(plain.columns)], plain)
    for i, claim in enumerate(c for c in PAPER_CLAIMS if c.table in tables):
        column = (claim.horizon_s, claim.slice)
        table = paper[claim.table]
        assert with_paper.loc[i, "claim"] == claim.text
        assert with_paper.loc[i, "paper_baseline"] == table.loc["baseline", column]
        assert with_paper.loc[i, "paper_value"] == table.loc[claim.scheme, column]
        assert with_paper.loc[i, "paper_difference"] == pytest.approx(
            table.loc[claim.scheme, column] - table.loc["baseline", column], abs=1e-12)


# --- small synthetic papers -------------------------------------------------------------------------------

def _markdown(skip: str | None = None, label: dict[str, str] | None = None, slices: dict[str, list[str]] | None = None,
              cell: tuple[str, str] | None = None) -> str:
    """A paper text with Tables I-IV in the paper's layout; value of (scheme i, column j) = i + j / 100."""
    out = ["# A paper", ""]
    for spec in TABLE_SPECS:
        if spec.key == skip:
            continue
        names = (slices or {}).get(spec.key, list(expected_slices(spec)))
        groups, row = [], []
        for h in (1, 2, 3, 4):
            groups += [f"{spec.metric_label} @{h}s"] + [""] * (len(names) - 1)
            row += ["$>14m/s$" if n == ">14m/s" else n for n in names]
        out += [f"TABLE {spec.key}", "", f"CAPTION OF TABLE {spec.key}.", "",
                "| Model | " + " | ".join(groups) + " |", "|---" * (len(groups) + 1) + "|",
                "| | " + " | ".join(row) + " |"]
        for i, scheme in enumerate(PAPER_LABELS):
            cells = [f"{i + j / 100:.2f}" for j in range(len(groups))]
            if cell and cell[0] == spec.key and scheme == "non_stationary":
                cells[5] = cell[1]
            if i == 1:
                cells[0] = f"**{cells[0]}**"
            text = (label or {}).get(scheme, PAPER_LABELS[scheme])
            out.append(f"| {text} | " + " | ".join(cells) + " |")
        out += [""]
    return "\n".join(out) + "\n"


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "paper.md"
    path.write_text(text, encoding="utf-8")
    return path


def test_synthetic_paper_round_trips(tmp_path):
    labels = {"location_risk+non_stationary": "location-risk + NON-STATIONARY"}
    tables = paper_tables(_write(tmp_path, _markdown(label=labels)))
    t1, t4 = tables["I"], tables["IV"]
    assert list(t1.index) == list(SCHEME_LABELS)
    assert t1.loc["location_risk", (1.0, "all")] == 1.0  # bold stripped
    assert t1.loc["non_stationary", (2.0, "stat")] == pytest.approx(2 + 5 / 100)
    assert t1.loc["baseline", (4.0, ">14m/s")] == pytest.approx(15 / 100)
    assert list(t4.columns) == [(float(h), s) for h in (1, 2, 3, 4) for s in ("all", "L", "H")]


def test_tables_round_trip_through_the_csv_and_a_bad_csv_is_named(tmp_path):
    path = _write(tmp_path, _markdown())
    rows = write_paper_tables(path, tmp_path / "tables.csv")
    assert len(rows) == sum(t.size for t in paper_tables(path).values()) and rows["source"].str.contains("Table").all()
    again = paper_tables(tmp_path / "tables.csv")
    for key, table in paper_tables(path).items():
        pd.testing.assert_frame_equal(again[key], table, check_exact=True)
    rows.drop(columns="value").to_csv(tmp_path / "bad.csv", index=False)
    with pytest.raises(ValueError, match=r"bad\.csv: columns \['value'\] missing"):
        paper_tables(tmp_path / "bad.csv")
    rows[rows["table"] != "III"].to_csv(tmp_path / "short.csv", index=False)
    with pytest.raises(ValueError, match=r"short\.csv: no rows of table III"):
        paper_tables(tmp_path / "short.csv")


def test_errors_name_the_file_and_the_place(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere.md"):
        paper_tables(tmp_path / "nowhere.md")
    with pytest.raises(ValueError, match=r"paper\.md.*TABLE III"):
        paper_tables(_write(tmp_path, _markdown(skip="III")))
    with pytest.raises(ValueError, match=r"TABLE I .*'Location-Danger'.*unknown model label"):
        paper_tables(_write(tmp_path, _markdown(label={"location_risk": "Location-Danger"})))
    with pytest.raises(ValueError, match=r"TABLE II .*slice row.*@1s.*\['all', 'L', 'M', 'H'\].*\['all', 'L', 'H'\]"):
        paper_tables(_write(tmp_path, _markdown(slices={"II": ["all", "L", "H"]})))
    with pytest.raises(ValueError, match=r"TABLE IV .*'Non-Stationary'.*@2s 'H'.*'n/a'"):
        paper_tables(_write(tmp_path, _markdown(cell=("IV", "n/a"))))
    with pytest.raises(ValueError, match=r"TABLE I .*@2s 'stat'.*'0\.1x'"):
        paper_tables(_write(tmp_path, _markdown(cell=("I", "0.1x"))))
    with pytest.raises(ValueError, match=r"TABLE I .*@2s 'stat'.*'nan'"):
        paper_tables(_write(tmp_path, _markdown(cell=("I", "nan"))))
