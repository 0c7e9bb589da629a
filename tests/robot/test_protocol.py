"""The host's protocol code against the firmware's shared test vectors and error table."""

import re
from pathlib import Path

import pytest

from host.robot.protocol import (ERROR_TABLE, Event, FrameError, Reply, crc8, encode_command, error_codes,
                                 parse_line)
from host.robot.virtual_firmware import VirtualFirmware
from vector_text import unescape

ROOT = Path(__file__).resolve().parents[2]
VECTORS = ROOT / "firmware" / "protocol" / "vectors.txt"
ERROR_HEADER = ROOT / "firmware" / "include" / "error_codes.h"


def _vectors(direction: str):
    rows = []
    for n, line in enumerate(VECTORS.read_text().splitlines(), start=1):
        if not line or line.startswith("#"):
            continue
        fields = line.split("\t")
        if fields[0] == direction:
            reply = unescape(fields[3]) if len(fields) > 3 else None
            rows.append(pytest.param(unescape(fields[1]), fields[2].split(), reply, id=f"line{n}"))
    return rows


def test_crc_check_value():
    assert crc8(b"123456789") == 0xF4  # CRC-8/SMBUS's catalogue check value


def test_vectors_are_present():
    assert VECTORS.is_file(), f"missing {VECTORS}"
    assert len(_vectors("to_robot")) > 50 and len(_vectors("from_robot")) > 10


@pytest.mark.parametrize("line, meaning, reply", _vectors("from_robot"))
def test_every_line_from_the_robot_parses_to_its_meaning(line, meaning, reply):
    if meaning == ["corrupt"]:
        with pytest.raises(FrameError):
            parse_line(line)
        return
    item = parse_line(line)
    if meaning[0] == "reply":
        assert isinstance(item, Reply)
        assert item.seq == (None if meaning[1] == "-" else int(meaning[1]))
        if meaning[2] == "ok":
            assert item.ok and list(item.values) == meaning[3:]
        else:
            assert not item.ok and (item.error_code, item.error_name) == (int(meaning[3]), meaning[4])
    else:
        assert isinstance(item, Event) and item.name == meaning[1]
        assert list(item.words) == meaning[2:]
        if item.name in ("DONE", "STOPPED"):
            assert item.seq == int(meaning[2]) and item.command == meaning[3]
        for word in meaning[2:]:
            if "=" in word:
                key, value = word.split("=", 1)
                assert item.fields[key] == value


def _args(words):
    return [int(w) if re.fullmatch(r"-?\d+", w) else float(w) for w in words]


@pytest.mark.parametrize("line, meaning, reply", _vectors("to_robot"))
def test_host_encoding_and_virtual_firmware_agree_with_every_command_vector(line, meaning, reply):
    if meaning[0] == "ok":
        seq, command, args = int(meaning[1]), meaning[2], _args(meaning[3:])
        encoded = encode_command(seq, command, *args)
        canonical = line.replace(b"\r", b"")
        body, _, crc = canonical.rpartition(b"*")
        written_as_host = b"  " not in body and not body.endswith(b" ") and body[1:].split(b" ")[0] == str(seq).encode()
        if written_as_host:  # not `>3   PING` or `>007 PING`, which the firmware also reads
            assert encoded == body + b"*" + crc.upper() + b"\n"
        assert int(crc, 16) == crc8(body)
    # The stand-in firmware answers every vector as the real one does on a fresh boot.
    firmware = VirtualFirmware(magnetometer="HMC5883L")
    firmware.boot()
    out = b"".join(firmware.handle_line(line))
    if meaning[0] == "drop":
        assert out == b""
        return
    parsed = parse_line(out)
    assert isinstance(parsed, Reply)
    if meaning[0] == "ok":
        assert parsed.ok and parsed.seq == int(meaning[1])
    else:
        assert not parsed.ok and parsed.error_code == int(meaning[1])
        assert parsed.seq == (None if meaning[2] == "-" else int(meaning[2]))
    if reply is not None:
        assert out == reply + b"\n"


def test_host_error_table_is_the_firmware_table():
    """The host reads the CSV the firmware's header is generated from; both must agree."""
    table = error_codes()
    header = dict((int(code), name) for name, code in
                  re.findall(r"#define ERR_(\w+) (\d+)", ERROR_HEADER.read_text()))
    assert {code: name for code, (name, _) in table.items()} == header
    assert ERROR_TABLE.name == "error_codes.csv" and len(table) >= 10


def test_encoder_refuses_what_the_firmware_would_reject():
    with pytest.raises(ValueError):
        encode_command(70000, "PING")
    with pytest.raises(ValueError):
        encode_command(1, "ping")
    with pytest.raises(ValueError):
        encode_command(1, "DRIVE", 1e20)  # would need an exponent
    with pytest.raises(ValueError):
        encode_command(65535, "MOTORS", -255, -255, 10000, 10000, 10000, 10000)  # over 48 bytes
    assert encode_command(3, "DRIVE", 8.15) == b">3 DRIVE 8.15*" + b"%02X\n" % crc8(b">3 DRIVE 8.15")


def test_noise_and_quoted_fields():
    assert parse_line(b"\x00\xffgarbage") is None
    assert parse_line(b"") is None
    assert parse_line(b">1 PING*A3") is None  # our own command echoed back is not a reply
    body = b'<17 OK p_s=1.000000e-01 distribution="power law" robots=6 error="iAnt error"'
    item = parse_line(body + b"*%02X" % crc8(body))
    assert item.fields == {"p_s": "1.000000e-01", "distribution": "power law", "robots": "6",
                           "error": "iAnt error"}
