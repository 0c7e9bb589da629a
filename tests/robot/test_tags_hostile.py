"""Tag payloads are untrusted: anyone can print a QR code and lay it on the floor."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harvester_common.errors import UserError
from host.robot.tags import MAX_TAG_ID, parse_qr_payload, qr_number, qr_payload
from host.robot.tagsheet import parse_ids


def test_a_payload_of_thousands_of_digits_is_foreign_not_a_crash():
    # int() of 4,400 digits raises ValueError (Python's integer string limit): the robot app died
    assert parse_qr_payload("T" + "1" * 4400) is None
    assert parse_qr_payload("T" + "9" * 10) is None
    assert parse_qr_payload("T" + "9" * 9) == MAX_TAG_ID


def test_only_ascii_digits_make_an_id():
    assert parse_qr_payload("T\u0661\u0662\u0663") is None  # Arabic-Indic digits were read as 123
    assert parse_qr_payload("T１２３") is None  # fullwidth digits
    assert parse_qr_payload("T123\n") is None  # '$' used to match before a final newline
    assert parse_qr_payload("T123") == 123


@pytest.mark.parametrize("payload", [None, b"T123", 123, "\ud800", "\x00" * 10**6])
def test_non_text_and_binary_payloads_are_foreign(payload):
    assert parse_qr_payload(payload) is None


@settings(max_examples=500, deadline=None)
@given(st.one_of(st.text(), st.binary().map(lambda b: b.decode("latin-1")),
                 st.from_regex(r"\AT[0-9]{0,20}\Z"), st.text(alphabet="T0123456789١٢٣۴", max_size=30)))
def test_any_payload_is_either_a_well_formed_id_or_foreign(payload):
    tag_id = parse_qr_payload(payload)
    if tag_id is None:
        return
    assert 0 <= tag_id <= MAX_TAG_ID
    assert payload == "T" + payload[1:] and payload[1:].isascii() and payload[1:].isdigit()
    assert 3 <= len(payload) - 1 <= 9 and int(payload[1:]) == tag_id


@given(st.integers(0, MAX_TAG_ID))
def test_every_printable_id_round_trips(tag_id):
    assert parse_qr_payload(qr_payload(tag_id)) == tag_id


def test_tag_sheet_ids_are_bounded():
    with pytest.raises(UserError, match="at most"):
        parse_ids("0-99999999")
    with pytest.raises(UserError, match="go up to"):
        parse_ids("1000000000")
    with pytest.raises(UserError, match="write them as"):
        parse_ids("\u0661-\u0663")
    assert parse_ids("0-2,7") == [0, 1, 2, 7]


@pytest.mark.parametrize("alias, canonical", [("T0001", "T001"), ("T00012", "T012"), ("T0123", "T123"),
                                              ("T000000000", "T000")])
def test_a_leading_zero_alias_is_foreign(alias, canonical):
    assert parse_qr_payload(alias) is None and parse_qr_payload(canonical) is not None
    assert qr_number(alias) == qr_number(canonical)


@given(st.from_regex(r"\AT[0-9]{3,9}\Z"))
def test_an_accepted_payload_is_the_canonical_spelling_of_its_number(payload):
    tag_id = parse_qr_payload(payload)
    assert (tag_id is not None) == (payload == qr_payload(int(payload[1:])))
