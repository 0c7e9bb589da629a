"""What an operator fills in and what the fit reads are untrusted: any text is read or refused in
one line (hypothesis), never a traceback."""

from __future__ import annotations

import pytest
from hypothesis import given, settings, strategies as st

from host.calibration.records import OPERATOR_COLUMNS, operator_csv_text, parse_operator_csv
from sim.errormodel_fit import KINDS, read_observations
from harvester_common.errors import UserError

HEADER = ",".join(OPERATOR_COLUMNS) + "\n"
cell = st.one_of(st.text(max_size=12), st.sampled_from(["", "r1", "0", "12", "-3.5", "nan", "inf", "1e999", "yes",
                                                         "no", "YES", "1", "٣", "r 1", "1,5"]))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.lists(cell, min_size=0, max_size=7), max_size=8))
def test_any_operator_sheet_is_read_or_refused_in_one_line(rows):
    text = HEADER + "\n".join(",".join(r) for r in rows)
    try:
        sheet = parse_operator_csv(text)
    except UserError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("operator.csv")
        return
    for (robot, rnd), marks in sheet.items():
        assert isinstance(rnd, int) and rnd >= 0
        for point in (marks["stop"], marks["survey"]):
            assert point is None or all(abs(v) <= 1500 for v in point)
        assert marks["tag_centred"] in (True, False, None)
        assert marks["tag_centred"] is None or marks["placed_tag"] is not None


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_any_text_at_all_is_read_or_refused(text):
    try:
        parse_operator_csv(text)
    except UserError as exc:
        assert "\n" not in str(exc)


point = st.one_of(st.none(), st.tuples(st.integers(-9990, 9990), st.integers(-9990, 9990)).map(
    lambda p: (p[0] / 10.0, p[1] / 10.0)))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["r1", "r2", "robot_3"]), st.integers(0, 1000), point,
                          st.one_of(st.none(), st.tuples(st.sampled_from(["T000", "T017", "T1234"]),
                                                         st.sampled_from([True, False, None]))),
                          point),
                unique_by=lambda r: (r[0], r[1]), max_size=20))
def test_the_virtual_operators_sheet_round_trips(rows):
    dicts = [{"robot": r, "round": k, "stop": s, "placed_tag": p[0] if p else None,
              "tag_centred": p[1] if p else None, "survey": u} for r, k, s, p, u in rows]
    sheet = parse_operator_csv(operator_csv_text(dicts))
    assert sheet == {(d["robot"], d["round"]): {k: d[k] for k in ("stop", "placed_tag", "tag_centred", "survey")}
                     for d in dicts}


@pytest.mark.parametrize("text, message", [
    ("robot,round,x,y,passed_over\n", "the first line must be"),
    (HEADER + "r1,0,10,20\n", "expected 8 fields"),
    (HEADER + "r1,-1,10,20,,,,\n", "round must be a whole number"),
    (HEADER + "r1,0,10,,,,,\n", "give both"),
    (HEADER + "r1,0,10,abc,,,,\n", "stop_y_cm must be a number"),
    (HEADER + "r1,0,10,5000,,,,\n", "within 1500 cm"),
    (HEADER + "r1,0,10,nan,,,,\n", "within 1500 cm"),
    (HEADER + "r1,0,10,10,T001,maybe,,\n", "tag_centred must be yes, no or empty"),
    (HEADER + "r1,0,10,10,,yes,,\n", "tag_centred needs the placed_tag"),
    (HEADER + "r1,0,10,10,X1,yes,,\n", "placed_tag must be a tag's code"),
    (HEADER + "r1,0,10,10,T001,yes,5,\n", "give both survey_x_cm and survey_y_cm"),
    (HEADER + "r1,0,1,1,,,,\nr1,0,2,2,,,,\n", "on the sheet twice"),
    (HEADER + "r 1,0,1,1,,,,\n", "robot must be"),
    (HEADER + "r1\n,0,1,1,,,,\n", "expected 8 fields"),
])
def test_bad_sheets_name_the_line_and_the_column(text, message):
    with pytest.raises(UserError, match=message) as info:
        parse_operator_csv(text, "sheet.csv")
    assert str(info.value).startswith("sheet.csv:")


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(KINDS), st.text(max_size=200))
def test_any_observation_file_is_read_or_refused(tmp_path_factory, kind, text):
    path = tmp_path_factory.mktemp("obs") / f"{kind}.csv"
    path.write_text(text, encoding="utf-8")
    try:
        rows = read_observations(path, kind)
    except UserError as exc:
        assert "\n" not in str(exc)
        return
    assert isinstance(rows, list)
