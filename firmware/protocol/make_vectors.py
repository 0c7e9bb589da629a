"""Writes vectors.txt, the protocol test vectors shared by the firmware's and the host's tests.

The file, not this script, is the contract: both sides' tests read it. The script only saves
computing checksums by hand when vectors are added (CRC-8/SMBUS, as in firmware/README.md).
Usage: python firmware/protocol/make_vectors.py
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the checkout, for harvester_common

from harvester_common.firmware import firmware_path  # noqa: E402
from harvester_common.firmware.crc8 import crc8  # noqa: E402  (the one Python CRC-8, as the host's)

HEADER = """\
# Protocol test vectors (protocol version 1), shared by the firmware's desktop tests
# (firmware/test) and the host's tests. See firmware/README.md for the protocol.
#
# One vector per line, three or four TAB-separated fields:
#   DIRECTION  to_robot | from_robot
#   LINE       the bytes of the line without its final "\\n"; escapes: \\\\ and \\xHH
#   MEANING    space-separated tokens:
#     to_robot:   ok SEQ CMD [ARG ...]   the frame is well formed and the command accepted
#                 error CODE SEQ|-       answered with this error code (SEQ - = not trusted)
#                 drop                   not a frame (no '>' first): no reply at all
#     from_robot: reply SEQ ok [VALUE ...] | reply SEQ|- err CODE NAME | event NAME [FIELD ...]
#                 corrupt                checksum wrong: a host must discard the line
#   REPLY      (to_robot, optional) the exact reply a freshly booted robot with an HMC5883L,
#              no calibration, nothing in range and no motion running sends back
#
# Sequences: commands over time on such a robot, facing north, its banner already read. Lines
#   sequence  NAME  send    LINE          the bytes sent (as LINE above), then "\\n"
#   sequence  NAME  expect  BODY [MS]     the next line from the robot, within MS simulated ms
#                                         (default 100): its checksum right, its body (without
#                                         "*HH") these words; a field written KEY=* takes any
#                                         value of its type, KEY=LO..HI a number in [LO, HI]
#   sequence  NAME  quiet   MS            MS simulated ms pass without any line from the robot
#                                         (and without a frame to it: the heartbeat is not fed)
# in order; every line from the robot must be expected. Every field of a reply or event must
# also be the command table's (commands.csv), in its order.
# Lines starting with '#' and empty lines are comments.
"""


def strategy_hash() -> str:
    """The committed strategy's hash, which the firmware's banner reports."""
    text = firmware_path("include", "cpfa_params.h").read_text()
    return text.split('#define CPFA_PARAMS_HASH "', 1)[1].split('"', 1)[0]


def frame(body: str, lower: bool = False) -> bytes:
    raw = body.encode("latin-1")
    hh = f"{crc8(raw):02X}"
    return raw + b"*" + (hh.lower() if lower else hh).encode()


def escape(data: bytes) -> str:
    out = []
    for b in data:
        if b == 0x5C:
            out.append("\\\\")
        elif 0x20 <= b <= 0x7E:
            out.append(chr(b))
        else:
            out.append(f"\\x{b:02x}")
    return "".join(out)


def main() -> None:
    rows: list[tuple[str, bytes, str, bytes | None]] = []

    def to(line: bytes, meaning: str, reply: bytes | None = None) -> None:
        rows.append(("to_robot", line, meaning, reply))

    def err(code: int, name: str, seq: str = "-") -> bytes:
        return frame(f"<{seq} ERR {code} {name}")

    # well-formed commands
    to(frame(">1 PING"), "ok 1 PING", frame("<1 OK"))
    to(frame(">0 PING"), "ok 0 PING", frame("<0 OK"))
    to(frame(">65535 PING"), "ok 65535 PING", frame("<65535 OK"))
    # leading zeros: at most 5 digits, read as decimal (lib/protocol/frame.cpp)
    to(frame(">007 PING"), "ok 7 PING", frame("<7 OK"))
    to(frame(">00000 PING"), "ok 0 PING", frame("<0 OK"))
    to(frame(">065535 PING"), "error 4 -", err(4, "BAD_SEQ"))
    to(frame(">2 PING", lower=True), "ok 2 PING", frame("<2 OK"))
    to(frame(">3   PING"), "ok 3 PING", frame("<3 OK"))
    to(frame(">4 PING") + b"\r", "ok 4 PING", frame("<4 OK"))
    to(frame(">5 STOP"), "ok 5 STOP", frame("<5 OK"))
    to(frame(">6 HB 500"), "ok 6 HB 500", frame("<6 OK 500"))
    to(frame(">7 DRIVE 100"), "ok 7 DRIVE 100", frame("<7 OK"))
    to(frame(">8 DRIVE 12.5"), "ok 8 DRIVE 12.5", frame("<8 OK"))
    to(frame(">9 ALIGN 90.5"), "ok 9 ALIGN 90.5", frame("<9 OK"))
    to(frame(">10 ALIGN 0"), "ok 10 ALIGN 0", frame("<10 OK"))
    to(frame(">11 TURN -45"), "ok 11 TURN -45", frame("<11 OK"))
    to(frame(">12 MOTORS -255 255 1000"), "ok 12 MOTORS -255 255 1000", frame("<12 OK"))
    to(frame(">13 CAL 5000"), "ok 13 CAL 5000", frame("<13 OK"))
    to(frame(">14 RANGE"), "ok 14 RANGE", frame("<14 OK 300"))
    to(frame(">15 STATUS"), "ok 15 STATUS")
    to(frame(">16 INFO"), "ok 16 INFO")
    to(frame(">17 PARAMS"), "ok 17 PARAMS")
    to(frame(">18 HEADING"), "ok 18 HEADING")
    to(frame(">19 MAG"), "ok 19 MAG")
    body48 = ">20 PING" + " " * (48 - 3 - len(">20 PING"))
    to(frame(body48), "ok 20 PING", frame("<20 OK"))  # exactly 48 bytes: the longest frame
    # framing errors (the sequence number is not trusted)
    good = frame(">21 PING")
    bad_crc = good[:-2] + (b"00" if good[-2:] != b"00" else b"01")
    to(bad_crc, "error 1 -", err(1, "BAD_CHECKSUM"))
    to(frame(">22 PING")[:-1] + (b"0" if frame(">22 PING")[-1:] != b"0" else b"1"), "error 1 -",
       err(1, "BAD_CHECKSUM"))
    to(b">23 PING", "error 2 -", err(2, "BAD_FRAME"))
    to(b">24 PING*G1", "error 2 -", err(2, "BAD_FRAME"))
    to(b">25 PING*1", "error 2 -", err(2, "BAD_FRAME"))
    to(frame(">26 PING") + b" ", "error 2 -", err(2, "BAD_FRAME"))
    to(frame(">27 PI\x01NG"), "error 2 -", err(2, "BAD_FRAME"))
    to(frame(">28 PING\xff"), "error 2 -", err(2, "BAD_FRAME"))
    to(frame(">29 PING\t1"), "error 2 -", err(2, "BAD_FRAME"))
    to(frame(">30 PING" + " " * 41), "error 3 -", err(3, "LINE_TOO_LONG"))  # 49 bytes
    to(b">" + b"9" * 200, "error 3 -", err(3, "LINE_TOO_LONG"))
    to(frame(">x PING"), "error 4 -", err(4, "BAD_SEQ"))
    to(frame(">65536 PING"), "error 4 -", err(4, "BAD_SEQ"))
    to(frame(">-1 PING"), "error 4 -", err(4, "BAD_SEQ"))
    to(frame(">000001 PING"), "error 4 -", err(4, "BAD_SEQ"))
    to(frame(">"), "error 4 -", err(4, "BAD_SEQ"))
    # command errors (the sequence number is echoed)
    to(frame(">31"), "error 5 31", err(5, "UNKNOWN_COMMAND", "31"))
    to(frame(">32 FLY"), "error 5 32", err(5, "UNKNOWN_COMMAND", "32"))
    to(frame(">33 ping"), "error 5 33", err(5, "UNKNOWN_COMMAND", "33"))
    to(frame(">34 DRIVE"), "error 6 34", err(6, "BAD_ARGUMENT", "34"))
    to(frame(">35 DRIVE abc"), "error 6 35", err(6, "BAD_ARGUMENT", "35"))
    to(frame(">36 DRIVE 1e2"), "error 6 36", err(6, "BAD_ARGUMENT", "36"))
    to(frame(">37 DRIVE 10."), "error 6 37", err(6, "BAD_ARGUMENT", "37"))
    to(frame(">38 DRIVE 1234567890"), "error 6 38", err(6, "BAD_ARGUMENT", "38"))
    to(frame(">39 PING 1"), "error 6 39", err(6, "BAD_ARGUMENT", "39"))
    to(frame(">40 MOTORS 1 2"), "error 6 40", err(6, "BAD_ARGUMENT", "40"))
    to(frame(">41 MOTORS 1.5 0 100"), "error 6 41", err(6, "BAD_ARGUMENT", "41"))
    to(frame(">42 HB 300.0"), "error 6 42", err(6, "BAD_ARGUMENT", "42"))
    to(frame(">43 DRIVE 501"), "error 7 43", err(7, "OUT_OF_RANGE", "43"))
    to(frame(">44 DRIVE 0.5"), "error 7 44", err(7, "OUT_OF_RANGE", "44"))
    to(frame(">45 DRIVE -10"), "error 7 45", err(7, "OUT_OF_RANGE", "45"))
    to(frame(">46 ALIGN 360"), "error 7 46", err(7, "OUT_OF_RANGE", "46"))
    to(frame(">47 ALIGN -1"), "error 7 47", err(7, "OUT_OF_RANGE", "47"))
    to(frame(">48 TURN 361"), "error 7 48", err(7, "OUT_OF_RANGE", "48"))
    to(frame(">49 HB 49"), "error 7 49", err(7, "OUT_OF_RANGE", "49"))
    to(frame(">50 HB 10001"), "error 7 50", err(7, "OUT_OF_RANGE", "50"))
    to(frame(">51 MOTORS 256 0 100"), "error 7 51", err(7, "OUT_OF_RANGE", "51"))
    to(frame(">52 MOTORS 0 -256 100"), "error 7 52", err(7, "OUT_OF_RANGE", "52"))
    to(frame(">53 MOTORS 0 0 0"), "error 7 53", err(7, "OUT_OF_RANGE", "53"))
    to(frame(">54 CAL 1999"), "error 7 54", err(7, "OUT_OF_RANGE", "54"))
    # not frames: no reply
    to(b"hello", "drop")
    to(b"", "drop")
    to(b"\r", "drop")
    to(frame("<1 OK"), "drop")
    to(b"\x00\xff" + frame(">55 PING"), "drop")
    to(b" " + frame(">56 PING"), "drop")

    def frm(line: bytes, meaning: str) -> None:
        rows.append(("from_robot", line, meaning, None))

    frm(frame("<1 OK"), "reply 1 ok")
    frm(frame("<6 OK 500"), "reply 6 ok 500")
    frm(frame("<14 OK 300"), "reply 14 ok 300")
    frm(frame("<18 OK 271.5"), "reply 18 ok 271.5")
    frm(frame("<19 OK x=-120 y=433 z=-17"), "reply 19 ok x=-120 y=433 z=-17")
    frm(frame("<- ERR 1 BAD_CHECKSUM"), "reply - err 1 BAD_CHECKSUM")
    frm(frame("<32 ERR 5 UNKNOWN_COMMAND"), "reply 32 err 5 UNKNOWN_COMMAND")
    frm(frame("<7 ERR 8 BUSY"), "reply 7 err 8 BUSY")
    boot = f"BOOT fw=0.1.0 proto=1 mag=HMC5883L cal=none hash={strategy_hash()} reset=power"
    frm(frame("!" + boot), "event " + boot)
    frm(frame("!DONE 9 ALIGN heading=90.4 ms=1830"), "event DONE 9 ALIGN heading=90.4 ms=1830")
    frm(frame("!DONE 7 DRIVE cm=100.0 heading=12.0 ms=6135"),
        "event DONE 7 DRIVE cm=100.0 heading=12.0 ms=6135")
    frm(frame("!STOPPED 7 DRIVE reason=obstacle cm=43.2 range=27 heading=12.3 ms=2650"),
        "event STOPPED 7 DRIVE reason=obstacle cm=43.2 range=27 heading=12.3 ms=2650")
    frm(frame("!STOPPED 12 MOTORS reason=heartbeat ms=301"),
        "event STOPPED 12 MOTORS reason=heartbeat ms=301")
    frm(frame("!DONE 13 CAL ox=-35 oy=112 sx=880 sy=902 ms=5000"),
        "event DONE 13 CAL ox=-35 oy=112 sx=880 sy=902 ms=5000")
    ok = frame("<1 OK")
    frm(ok[:-2] + (b"00" if ok[-2:] != b"00" else b"01"), "corrupt")
    frm(frame("<1 OK 5")[:-3] + b"6" + frame("<1 OK 5")[-3:], "corrupt")

    sequences: list[tuple[str, ...]] = []

    def sequence(name: str, *steps: tuple) -> None:
        for action, *args in steps:
            if action == "send":
                args = [escape(frame(args[0]))]
            sequences.append(("sequence", name, action, *map(str, args)))

    # DRIVE 10: 10 / 16.3 cm/s = 613 ms at full speed, then !DONE with the distance driven.
    sequence("drive-ends",
             ("send", ">1 HB 2000"), ("expect", "<1 OK 2000"),
             ("send", ">2 DRIVE 10"), ("expect", "<2 OK"),
             ("expect", "!DONE 2 DRIVE cm=9.9..10.1 heading=* ms=600..700", 1500),
             ("send", ">3 PING"), ("expect", "<3 OK"))
    sequence("drive-stopped",
             ("send", ">1 HB 2000"), ("expect", "<1 OK 2000"),
             ("send", ">2 DRIVE 100"), ("expect", "<2 OK"),
             ("quiet", 300),
             ("send", ">3 STOP"), ("expect", "<3 OK"),
             ("expect", "!STOPPED 2 DRIVE reason=stop cm=3.0..7.0 heading=* ms=250..450"))
    sequence("motors-stopped",
             ("send", ">1 HB 2000"), ("expect", "<1 OK 2000"),
             ("send", ">2 MOTORS 100 -100 5000"), ("expect", "<2 OK"),
             ("quiet", 200),
             ("send", ">3 STOP"), ("expect", "<3 OK"),
             ("expect", "!STOPPED 2 MOTORS reason=stop ms=150..350"),
             ("send", ">4 STOP"), ("expect", "<4 OK"),  # nothing running: no event
             ("quiet", 100))
    # The heartbeat: the boot default of 300 ms, and nothing sent after the motion.
    sequence("heartbeat-lapse",
             ("send", ">1 MOTORS 100 100 5000"), ("expect", "<1 OK"),
             ("expect", "!STOPPED 1 MOTORS reason=heartbeat ms=300..400", 800),
             ("send", ">2 PING"), ("expect", "<2 OK"))
    sequence("busy",
             ("send", ">1 HB 2000"), ("expect", "<1 OK 2000"),
             ("send", ">2 MOTORS 100 100 1000"), ("expect", "<2 OK"),
             ("send", ">3 DRIVE 10"), ("expect", "<3 ERR 8 BUSY"),
             ("send", ">4 ALIGN 400"), ("expect", "<4 ERR 7 OUT_OF_RANGE"),  # range before busy
             ("send", ">5 PING"), ("expect", "<5 OK"),
             ("expect", "!DONE 2 MOTORS ms=1000..1100", 1500))
    # A stopped calibration carries no offsets (only a finished one does), stores nothing.
    sequence("cal-stopped",
             ("send", ">1 HB 2000"), ("expect", "<1 OK 2000"),
             ("send", ">2 CAL 2000"), ("expect", "<2 OK"),
             ("quiet", 300),
             ("send", ">3 STOP"), ("expect", "<3 OK"),
             ("expect", "!STOPPED 2 CAL reason=stop ms=250..450"),
             ("send", ">4 INFO"), ("expect", f"<4 OK fw=0.1.0 proto=1 mag=HMC5883L cal=none hash={strategy_hash()}"))
    sequence("cal-done",
             ("send", ">1 HB 3000"), ("expect", "<1 OK 3000"),
             ("send", ">2 CAL 2000"), ("expect", "<2 OK"),
             ("expect", "!DONE 2 CAL ox=* oy=* sx=100..2000 sy=100..2000 ms=2000..2100", 2500),
             ("send", ">3 INFO"), ("expect", f"<3 OK fw=0.1.0 proto=1 mag=HMC5883L cal=ok hash={strategy_hash()}"))
    sequence("turn-ends",
             ("send", ">1 HB 5000"), ("expect", "<1 OK 5000"),
             ("send", ">2 TURN 90"), ("expect", "<2 OK"),
             ("expect", "!DONE 2 TURN heading=87.0..93.0 ms=*", 5000),
             ("send", ">3 HEADING"), ("expect", "<3 OK 87.0..93.0"))

    text = [HEADER]
    for direction, line, meaning, reply in rows:
        fields = [direction, escape(line), meaning] + ([escape(reply)] if reply else [])
        text.append("\t".join(fields) + "\n")
    for fields in sequences:
        text.append("\t".join(fields) + "\n")
    out = firmware_path("protocol", "vectors.txt")
    tmp = out.with_suffix(".tmp")
    tmp.write_text("".join(text), encoding="ascii")
    tmp.replace(out)


if __name__ == "__main__":
    main()
