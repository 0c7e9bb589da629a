"""The outbox's durability at less cost: a record and its sequence number are one transaction,
records queued together are one, a delivery's settle has no fsync of its own (and losing it only
repeats a delivery the nest takes without a second effect), and a record put is still in the file
after the app is killed."""

from __future__ import annotations

import shutil
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from host.robot.nest_client import NestClient, Outbox

REPO = Path(__file__).resolve().parents[2]


def _commits(outbox: Outbox) -> list[str]:
    """Every COMMIT the outbox's connection runs from now on, with the sync mode it ran under
    (followed through the PRAGMA statements the connection runs)."""
    seen: list[str] = []
    db = outbox._db
    mode = ["FULL" if _sync(db) == 2 else "NORMAL"]

    def trace(statement: str) -> None:
        text = statement.strip().upper().replace(" ", "")
        if text.startswith("PRAGMASYNCHRONOUS="):
            mode[0] = text.split("=", 1)[1]
        elif text == "COMMIT":
            seen.append(mode[0])

    db.set_trace_callback(trace)
    return seen


def _sync(db: sqlite3.Connection) -> int:
    """PRAGMA synchronous: 2 FULL, 1 NORMAL."""
    return db.execute("PRAGMA synchronous").fetchone()[0]


def _pose(i: int) -> dict:
    return {"t": float(i), "x": 0.01 * i, "y": 0.0, "heading_deg": 0.0, "state": "search"}


def test_a_pose_and_its_sequence_number_are_one_fsynced_transaction(tmp_path):
    ob = Outbox(tmp_path / "o.sqlite")
    commits = _commits(ob)
    for i in range(5):
        ob.put("pose", "run", _pose(i), float(i), counter="pose")
    assert commits == ["FULL"] * 5  # was two each: the counter's, then the record's
    ob._db.set_trace_callback(None)
    seqs = [body["seq"] for _, _, _, body, _ in ob.head(10)]
    assert seqs == [0, 1, 2, 3, 4]
    assert ob._db.execute("SELECT value FROM counters WHERE name = 'pose'").fetchone()[0] == 4
    ob.close()


def test_records_queued_together_are_one_transaction_and_a_read_within_writes_them_first(tmp_path):
    ob = Outbox(tmp_path / "o.sqlite")
    commits = _commits(ob)
    with ob.together():
        ob.put("pose", "run", _pose(0), 0.0, counter="pose")
        ob.put("event", "run", {"t": 0.0, "kind": "note", "data": {}}, 0.0, counter="event")
        ob.put("pose", "run", _pose(1), 0.0, counter="pose")
        assert commits == []  # nothing written yet
        assert len(ob) == 3 and commits == ["FULL"]  # a read writes what is queued so far, as one
        ob.put("pose", "run", _pose(2), 0.0, counter="pose")
        with ob.together():  # a block within a block is the same group
            ob.put("pose", "run", _pose(3), 0.0, counter="pose")
        assert commits == ["FULL"]
    assert commits == ["FULL", "FULL"]
    ob._db.set_trace_callback(None)
    assert [(k, b["seq"]) for _, k, _, b, _ in ob.head(10)] == \
        [("pose", 0), ("event", 0), ("pose", 1), ("pose", 2), ("pose", 3)]
    ob.close()


def test_a_record_set_aside_in_a_group_keeps_the_others_and_its_sequence_number(tmp_path):
    ob = Outbox(tmp_path / "o.sqlite")
    with ob.together():
        ob.put("pose", "run", _pose(0), 0.0, counter="pose")
        ob.put("pose", "run", {**_pose(1), "x": float("nan")}, 0.0, counter="pose")  # never deliverable
        ob.put("pose", "run", _pose(2), 0.0, counter="pose")
    assert [b["seq"] for _, _, _, b, _ in ob.head(10)] == [0, 2]
    (aside,) = ob.set_aside()
    assert aside["status"] == 0 and aside["body"]["seq"] == 1
    ob.close()


def test_a_settle_has_no_fsync_of_its_own_and_the_mode_is_restored(tmp_path, nest_server):
    nest_server.start_run()
    client = NestClient(nest_server.url, nest_server.robots["r1"], tmp_path / "o.sqlite", timeout=10.0)
    client.connect()
    for i in range(3):
        client.pose(float(i), 0.01 * i, 0.0, 0.0, "search")
    commits = _commits(client.outbox)
    assert client.flush() == 3
    assert commits == ["NORMAL"]  # the settle
    assert _sync(client.outbox._db) == 2  # FULL again for the next record
    client.close()


def test_a_settle_lost_to_a_power_cut_repeats_deliveries_without_a_second_effect(tmp_path, nest_server):
    """What a power cut can leave of the outbox after an unsynced settle: the file as it was before
    the delivery (its records and their counters fsynced). Delivered again, the nest keeps one of each."""
    nest_server.start_run()
    path = tmp_path / "o.sqlite"
    client = NestClient(nest_server.url, nest_server.robots["r1"], path, timeout=10.0)
    client.connect()
    for i in range(4):
        client.pose(float(i), 0.01 * i, 0.0, 0.0, "search")
    claim = client.outbox.put("claim", client.run, {"tag": "T005", "request_id": "r1-lost-settle", "x": 0.1,
                                                    "y": 0.1}, time.monotonic())
    assert claim is not None
    snapshot = tmp_path / "snapshot"
    snapshot.mkdir()
    for suffix in ("", "-wal"):  # the durable state: every commit so far was fsynced
        shutil.copy(f"{path}{suffix}", snapshot / f"o.sqlite{suffix}")
    assert client.flush() == 5 and len(client.outbox) == 0
    first = client.claims[-1]
    assert first.granted and first.robot == "r1"
    client.close()
    for suffix in ("", "-wal", "-shm"):
        Path(f"{path}{suffix}").unlink(missing_ok=True)
    for suffix in ("", "-wal"):
        shutil.copy(snapshot / f"o.sqlite{suffix}", f"{path}{suffix}")
    again = NestClient(nest_server.url, nest_server.robots["r1"], path, timeout=10.0)
    assert len(again.outbox) == 5  # the settle was lost with the power
    assert again.flush() == 5 and len(again.outbox) == 0
    assert again.claims[-1] == first  # the same answer, by the request id
    me = next(r for r in nest_server.state()["robots"] if r["name"] == "r1")
    assert len(me["track"]) == 4 and me["claims"] == 1  # stored once
    again.pose(9.0, 0.5, 0.5, 0.0, "return")  # the counter went on from the durable state
    assert again.outbox.head(1)[0][3]["seq"] == 4
    again.close()


@pytest.mark.parametrize("sync", ["full", "normal"])
def test_every_record_put_survives_the_app_killed_with_sigkill(tmp_path, sync):
    """A writer process prints each seq once put returns, and is killed mid-stream: every printed
    seq is in the file (with "normal" too: a killed process leaves its writes to the operating system)."""
    path = tmp_path / "o.sqlite"
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(REPO)!r})
        from host.robot.nest_client import Outbox
        ob = Outbox({str(path)!r}, sync={sync!r})
        i = 0
        while True:
            if i % 3 == 0:
                with ob.together():
                    for _ in range(3):
                        ob.put("pose", "run", {{"t": 0.0, "x": 0.0, "y": 0.0, "heading_deg": 0.0,
                                               "state": "search"}}, 0.0, counter="pose")
                i += 3
            else:
                ob.put("pose", "run", {{"t": 0.0, "x": 0.0, "y": 0.0, "heading_deg": 0.0, "state": "search"}},
                       0.0, counter="pose")
                i += 1
            print(i, flush=True)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    acked = 0
    for line in proc.stdout:
        acked = int(line)
        if acked >= 150:
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    ob = Outbox(path)
    seqs = [b["seq"] for _, _, _, b, _ in ob.head(100_000)]
    assert seqs == list(range(len(seqs))) and len(seqs) >= acked
    assert _sync(Outbox(tmp_path / "other.sqlite", sync=sync)._db) == {"full": 2, "normal": 1}[sync]
    ob.close()


def test_a_bad_sync_mode_is_refused(tmp_path):
    with pytest.raises(ValueError, match="sync"):
        Outbox(tmp_path / "o.sqlite", sync="off")


def test_a_groups_records_are_on_disk_before_the_robot_waits_for_the_nest(tmp_path, nest_server):
    nest_server.start_run()
    client = NestClient(nest_server.url, nest_server.robots["r1"], tmp_path / "o.sqlite", timeout=10.0)
    client.connect()
    with client.together():
        client.pose(0.0, 0.0, 0.0, 0.0, "at_nest")
        client.event(0.0, "deliver", {"tag": "T001", "count": 1})
        other = sqlite3.connect(tmp_path / "o.sqlite")
        assert other.execute("SELECT COUNT(*) FROM outbox").fetchone()[0] == 0  # not yet
        assert client.pheromone_choice() is None  # a question to the nest: the group is written first
        assert other.execute("SELECT COUNT(*) FROM outbox").fetchone()[0] == 2
        other.close()
    client.close()


@pytest.mark.parametrize("returning", [True, False])
def test_a_counter_counts_from_zero_across_reopening_with_or_without_returning(tmp_path, monkeypatch, returning):
    """The sequence numbers are 0, 1, 2, … per counter and go on after the outbox is opened again,
    whether this SQLite has UPDATE … RETURNING (3.35 and later) or not."""
    from host.robot import nest_client

    monkeypatch.setattr(nest_client, "_RETURNING", returning)
    path = tmp_path / "outbox.sqlite"
    box = nest_client.Outbox(path)
    assert [box.next_counter("pose") for _ in range(3)] == [0, 1, 2]
    assert box.next_counter("event") == 0
    box.close()
    box = nest_client.Outbox(path)
    assert (box.next_counter("pose"), box.next_counter("event")) == (3, 1)
    box.close()
