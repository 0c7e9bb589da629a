"""The table-driven CRC-8 is the bit-by-bit definition, for any bytes."""

from hypothesis import given, strategies as st

from host.robot.protocol import _crc8_bitwise, crc8


@given(st.binary(max_size=600))
def test_the_table_gives_the_definitions_value(data):
    assert crc8(data) == _crc8_bitwise(data)
