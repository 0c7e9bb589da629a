"""What an operator fills in and what the fit reads are untrusted: any text is read or refused in
one line (hypothesis), never a traceback."""

from __future__ import annotations

import pytest
from hypothesis import given, settings, strategies as st

from host.calibration.records import OPERATOR_COLUMNS, operator_csv_text, parse_operator_csv
from host.field.noise import RobotNoise, parse_noise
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
        assert marks["stop"] is None or all(abs(v) <= 1000 for v in marks["stop"])
        assert marks["passed_over"] in (True, False, None)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_any_text_at_all_is_read_or_refused(text):
    try:
        parse_operator_csv(text)
    except UserError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["r1", "r2", "robot_3"]), st.integers(0, 1000),
                          st.one_of(st.none(), st.tuples(st.integers(-999, 999), st.integers(-999, 999))),
                          st.sampled_from([True, False, None])),
                unique_by=lambda r: (r[0], r[1]), max_size=20))
def test_the_virtual_operators_sheet_round_trips(rows):
    sheet = parse_operator_csv(operator_csv_text([(r, k, None if s is None else (float(s[0]), float(s[1])), p)
                                                  for r, k, s, p in rows]))
    assert sheet == {(r, k): {"stop": None if s is None else (float(s[0]), float(s[1])), "passed_over": p}
                     for r, k, s, p in rows}


@pytest.mark.parametrize("text, message", [
    ("robot,round,x,y,passed_over\n", "the first line must be"),
    (HEADER + "r1,0,10,20\n", "expected 5 fields"),
    (HEADER + "r1,-1,10,20,yes\n", "round must be a whole number"),
    (HEADER + "r1,0,10,,yes\n", "give both"),
    (HEADER + "r1,0,10,abc,yes\n", "stop_y_cm must be a number"),
    (HEADER + "r1,0,10,5000,yes\n", "within 1000 cm"),
    (HEADER + "r1,0,10,nan,yes\n", "within 1000 cm"),
    (HEADER + "r1,0,10,10,maybe\n", "passed_over must be yes, no or empty"),
    (HEADER + "r1,0,1,1,yes\nr1,0,2,2,no\n", "on the sheet twice"),
    (HEADER + "r 1,0,1,1,yes\n", "robot must be"),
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


@settings(max_examples=150, deadline=None)
@given(st.dictionaries(st.sampled_from(["wheel_scale_error", "wheel_slip_sd", "compass_bias_deg",
                                        "compass_noise_sd_deg", "correlation_cm", "detection_probability",
                                        "other"]),
                       st.one_of(st.floats(allow_nan=True), st.integers(-10, 10), st.booleans(), st.text(max_size=3)),
                       max_size=4))
def test_any_noise_table_is_read_or_refused(data):
    try:
        noise = parse_noise(data, "noise.toml")
    except UserError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("noise.toml")
        return
    assert isinstance(noise, RobotNoise)
