"""A trial in Foxglove: `trial export --format mcap` and `nest export --format mcap` write one MCAP
file of Foxglove's well-known schemas, read back here with the `mcap` reader (and Foxglove's
protobuf schemas decoded from the file itself) against the trial's nest.db and truth.csv."""

from __future__ import annotations

import csv
import hashlib
import json
import math
import sqlite3
from collections import Counter, defaultdict

import mcap.reader as mcap_reader
import mcap_protobuf.decoder as mcap_protobuf
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harvester_common.errors import UserError
from host.field.record import read_trial, read_truth
from host.field.trial import Fault, Trial, TrialOptions
from host.nest.__main__ import main as nest_main
from host.plan.layout import load_plan, make_plan
from sim.cli import main
from sim.decisions import PHEROMONE_FLOOR

pytestmark = pytest.mark.slow  # most run a virtual trial

FOXGLOVE_SCHEMAS = {"foxglove.SceneUpdate", "foxglove.PoseInFrame", "foxglove.FrameTransform", "foxglove.Log"}
NS_TOLERANCE = 1_000  # float seconds to integer ns: a microsecond is far above a double's error at 1e9 s


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    """2 robots for 2 simulated minutes, with a hidden beacon for 10 s (a fault to log)."""
    out = tmp_path_factory.mktemp("mcap-trial")
    Trial(TrialOptions(robots=2, plan=make_plan("clustered", 2), seed=2, minutes=2, out=out, progress=False,
                       prediction_runs=5, faults=[Fault.parse("hide-beacon@30+10", 2)], run_name="trial-2")).run()
    return out


@pytest.fixture(scope="module")
def exported(trial):
    assert main(["trial", "export", "--format", "mcap", str(trial)]) == 0
    return read_mcap(trial / "trial.mcap")


def read_mcap(path):
    """Every message as (topic, schema name, log_time, publish_time, decoded), in file order."""
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[mcap_protobuf.DecoderFactory()])
        msgs = [(c.topic, s.name, m.log_time, m.publish_time, d) for s, c, m, d in reader.iter_decoded_messages(
            log_time_order=False)]
        summary = reader.get_summary()
        meta = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
    return {"messages": msgs, "summary": summary, "metadata": meta}


def nest(db, sql):
    with sqlite3.connect(db) as conn:
        return conn.execute(sql).fetchall()


def run_row(db):
    (started, tick_s), = nest(db, "SELECT started_at, tick_seconds FROM runs")
    return started, tick_s


def at_ns(started, seconds):
    return started * 1e9 + seconds * 1e9


def by_topic(exported):
    out = defaultdict(list)
    for topic, schema, log_time, publish_time, msg in exported["messages"]:
        out[topic].append((schema, log_time, publish_time, msg))
    return out


def stamp_ns(msg):
    return msg.timestamp.seconds * 1_000_000_000 + msg.timestamp.nanos


def test_the_trial_is_worth_exporting(trial):
    """The checks below mean something: the trial read tags, laid waypoints, met its fault."""
    db = trial / "nest.db"
    assert nest(db, "SELECT COUNT(*) FROM claims")[0][0] > 0
    assert nest(db, "SELECT COUNT(*) FROM pheromones")[0][0] > 0
    assert len(read_trial(trial / "trial.json").faults) == 2


def test_every_topic_holds_as_many_messages_as_the_record(trial, exported):
    db = trial / "nest.db"
    counts = Counter(topic for topic, *_ in exported["messages"])
    poses = dict(nest(db, "SELECT robot, COUNT(*) FROM poses GROUP BY robot"))
    truth = Counter(p.robot for p in read_truth(trial / "truth.csv"))
    claims = nest(db, "SELECT COUNT(*) FROM claims")[0][0]
    expected = {
        "/field": 1,
        "/tags": 1 + claims,  # all unread at the start, then one update per claim
        "/claims": claims,
        "/events": nest(db, "SELECT COUNT(*) FROM events")[0][0],
        "/pheromones": nest(db, "SELECT COUNT(*) FROM pheromones")[0][0],
        "/pheromone_choices": nest(db, "SELECT COUNT(*) FROM pheromone_choices")[0][0],
        "/faults": 2,
        "/tf": sum(poses.values()) + sum(truth.values()),
        **{f"/robots/{r}/pose": n for r, n in poses.items()},
        **{f"/robots/{r}/true_pose": n for r, n in truth.items()},
    }
    assert sorted(poses) == sorted(truth) == ["r1", "r2"]
    assert dict(counts) == expected
    # the file's own statistics agree
    stats = exported["summary"].statistics
    channels = exported["summary"].channels
    assert {channels[i].topic: n for i, n in stats.channel_message_counts.items()} == expected
    # 2 simulated minutes sampled each second, from t = 0 s
    assert set(truth.values()) == {121}


def test_the_schemas_are_foxgloves_own(exported):
    summary = exported["summary"]
    assert {s.name for s in summary.schemas.values()} == FOXGLOVE_SCHEMAS
    assert {s.encoding for s in summary.schemas.values()} == {"protobuf"}
    assert {c.message_encoding for c in summary.channels.values()} == {"protobuf"}
    kinds = {topic: schema for topic, schema, *_ in exported["messages"]}
    assert kinds["/robots/r1/pose"] == kinds["/robots/r2/true_pose"] == "foxglove.PoseInFrame"
    assert kinds["/tf"] == "foxglove.FrameTransform"
    assert kinds["/tags"] == kinds["/field"] == kinds["/pheromones"] == "foxglove.SceneUpdate"
    assert kinds["/claims"] == kinds["/events"] == kinds["/faults"] == "foxglove.Log"


def test_times_are_the_run_clock_from_the_runs_start(trial, exported):
    db = trial / "nest.db"
    started, tick_s = run_row(db)
    topics = by_topic(exported)
    for robot in ("r1", "r2"):
        rows = nest(db, f"SELECT tick, x, y, heading_deg FROM poses WHERE robot = '{robot}' ORDER BY tick, id")
        got = topics[f"/robots/{robot}/pose"]
        assert len(got) == len(rows)
        for (tick, x, y, heading), (_, log_time, publish_time, msg) in zip(rows, got):
            assert abs(log_time - at_ns(started, tick * tick_s)) <= NS_TOLERANCE
            assert publish_time == log_time == stamp_ns(msg)
            assert msg.frame_id == "nest"
            assert (msg.pose.position.x, msg.pose.position.y) == pytest.approx((x, y), abs=1e-9)
            # a compass bearing h (clockwise from north) is the yaw 90° − h from east
            yaw = math.degrees(2 * math.atan2(msg.pose.orientation.z, msg.pose.orientation.w))
            assert (yaw - (90.0 - heading) + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-6)
        truth = [p for p in read_truth(trial / "truth.csv") if p.robot == robot]
        for p, (_, log_time, _, msg) in zip(truth, topics[f"/robots/{robot}/true_pose"]):
            assert abs(log_time - at_ns(started, p.t_s)) <= NS_TOLERANCE
            assert (msg.pose.position.x, msg.pose.position.y) == pytest.approx((p.x_cm / 100, p.y_cm / 100))
    claims = nest(db, "SELECT tick, robot, tag FROM claims ORDER BY tick, id")
    logged = topics["/claims"]
    for (tick, robot, tag), (_, log_time, _, msg) in zip(claims, logged):
        assert abs(log_time - at_ns(started, tick * tick_s)) <= NS_TOLERANCE
        assert msg.name == robot and tag in msg.message
    events = nest(db, "SELECT tick, robot, kind FROM events ORDER BY tick, id")
    for (tick, robot, kind), (_, log_time, _, msg) in zip(events, topics["/events"]):
        assert abs(log_time - at_ns(started, tick * tick_s)) <= NS_TOLERANCE
        assert msg.name == robot and f" {kind} " in msg.message
    faults = read_trial(trial / "trial.json").faults
    assert [(f["kind"], f["phase"]) for f in faults] == [("hide-beacon", "begin"), ("hide-beacon", "end")]
    assert [lt for _, lt, _, _ in topics["/faults"]] == [pytest.approx(at_ns(started, f["t"]), abs=NS_TOLERANCE)
                                                         for f in faults]
    # the file is in time order, from the run's start
    times = [log_time for _, _, log_time, _, _ in exported["messages"]]
    assert times == sorted(times)
    assert times[0] == round(started * 1e9) == exported["summary"].statistics.message_start_time
    meta = exported["metadata"]["harvester.run"]
    assert meta["run"] == "trial-2" and float(meta["started_at_unix_s"]) == started
    assert "simulated" in meta["clock"]


def test_the_same_record_gives_the_same_file(trial, exported, tmp_path):
    again = tmp_path / "again.mcap"
    assert main(["trial", "export", str(trial), "-o", str(again)]) == 0
    assert again.read_bytes() == (trial / "trial.mcap").read_bytes()


def test_the_tags_read_and_unread_and_the_waypoints(trial, exported):
    db = trial / "nest.db"
    started, tick_s = run_row(db)
    plan = load_plan(trial / "plan.csv")
    tags = by_topic(exported)["/tags"]
    first = tags[0][3].entities
    assert len(first) == len(plan)
    assert {e.id for e in first} == {f"tag/{t.tag}" for t in plan.tags}
    assert {kv.value for e in first for kv in e.metadata if kv.key == "state"} == {"unread"}
    where = {f"tag/{t.tag}": (t.x_cm / 100, t.y_cm / 100) for t in plan.tags}
    for e in first:
        assert (e.cubes[0].pose.position.x, e.cubes[0].pose.position.y) == pytest.approx(where[e.id])
    claims = nest(db, "SELECT tag, robot FROM claims ORDER BY tick, id")
    for (tag, robot), (_, _, _, update) in zip(claims, tags[1:]):
        (e,) = update.entities
        meta = {kv.key: kv.value for kv in e.metadata}
        assert e.id == f"tag/{tag}" and meta == {"tag": tag, "state": "read", "robot": robot}
    laid = nest(db, "SELECT id, robot, x, y, laid_tick FROM pheromones ORDER BY laid_tick, id")
    rate, = nest(db, "SELECT rate_pheromone_decay FROM runs")[0]
    for (pid, robot, x, y, tick), (_, log_time, _, update) in zip(laid, by_topic(exported)["/pheromones"]):
        (e,) = update.entities
        assert e.id == f"pheromone/{pid}" and abs(log_time - at_ns(started, tick * tick_s)) <= NS_TOLERANCE
        assert (e.spheres[0].pose.position.x, e.spheres[0].pose.position.y) == pytest.approx((x, y))
        # it lives as long as the nest keeps it: until its strength exp(−λ t) falls below the floor
        life = e.lifetime.seconds + e.lifetime.nanos / 1e9
        assert math.exp(-rate * life / tick_s) == pytest.approx(PHEROMONE_FLOOR, rel=1e-6)
    (field,) = by_topic(exported)["/field"]
    assert {e.id for e in field[3].entities} == {"beacon", "fence", "floor"}
    fence = next(e for e in field[3].entities if e.id == "fence")
    assert {round(math.hypot(p.x, p.y), 9) for p in fence.lines[0].points} == {5.0}


def test_a_real_runs_export_from_the_nest_has_no_truth(trial, tmp_path, capsys):
    db = trial / "nest.db"
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    out = tmp_path / "run.mcap"
    assert main(["nest", "export", "trial-2", "--db", str(db), "--format", "mcap", "-o", str(out)]) == 0
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before  # read-only
    got = read_mcap(out)
    counts = Counter(topic for topic, *_ in got["messages"])
    claims = nest(db, "SELECT COUNT(*) FROM claims")[0][0]
    assert not any(t.endswith("/true_pose") for t in counts) and "/faults" not in counts
    assert counts["/tf"] == nest(db, "SELECT COUNT(*) FROM poses")[0][0]
    assert counts["/tags"] == claims  # without the plan: only the tags read, as they are read
    assert f"wrote {out}" in capsys.readouterr().out
    # with the plan, the unread ones too
    assert main(["nest", "export", "trial-2", "--db", str(db), "--format", "mcap", "-o", str(out),
                 "--plan", str(trial / "plan.csv")]) == 0
    assert Counter(t for t, *_ in read_mcap(out)["messages"])["/tags"] == claims + 1
    # `python -m host.nest` is the same command: its entry point hands the nest the plan's reader too
    again = tmp_path / "again.mcap"
    assert nest_main(["export", "trial-2", "--db", str(db), "--format", "mcap", "-o", str(again),
                      "--plan", str(trial / "plan.csv")]) == 0
    assert again.read_bytes() == out.read_bytes()


def _one_line_error(capsys):
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and "Traceback" not in err, err
    return err


def test_bad_input_is_one_line_and_exit_2(trial, tmp_path, capsys):
    # no nest.db
    empty = tmp_path / "no-db"
    empty.mkdir()
    assert main(["trial", "export", str(empty)]) == 2
    assert "no nest.db" in _one_line_error(capsys)
    # a file that is not a database, a truncated database, a database of something else
    for name, data in (("garbage", b"not a database " * 400), ("truncated", (trial / "nest.db").read_bytes()[:6000]),
                       ("zero-bytes", b"")):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "nest.db").write_bytes(data)
        assert main(["trial", "export", str(folder)]) == 2, name
        assert "nest.db" in _one_line_error(capsys)
        assert sorted(p.name for p in folder.iterdir() if not p.name.startswith("nest.db")) == [], name
    other = tmp_path / "other"
    other.mkdir()
    with sqlite3.connect(other / "nest.db") as conn:
        conn.execute("CREATE TABLE runs (id INTEGER)")
    assert main(["trial", "export", str(other)]) == 2
    assert "not a nest database" in _one_line_error(capsys)
    # a run that is not there
    assert main(["nest", "export", "nope", "--db", str(trial / "nest.db"), "--format", "mcap",
                 "-o", str(tmp_path / "x.mcap")]) == 2
    assert "no run named 'nope'" in _one_line_error(capsys)
    assert not (tmp_path / "x.mcap").exists()
    # an output that cannot be written: its folder is a file, or it is a folder
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for out in (blocker / "trial.mcap", tmp_path):
        assert main(["trial", "export", str(trial), "-o", str(out)]) == 2
        assert str(out) in _one_line_error(capsys)
    # --png and --plan each belong to one format
    assert main(["nest", "export", "trial-2", "--db", str(trial / "nest.db"), "--format", "mcap", "--png"]) == 2
    assert "--png goes with --format csv" in _one_line_error(capsys)


def test_a_failed_export_leaves_the_file_there_as_it_was(trial, tmp_path, capsys):
    folder = tmp_path / "t"
    folder.mkdir()
    for name in ("nest.db", "trial.json", "plan.csv"):
        (folder / name).write_bytes((trial / name).read_bytes())
    (folder / "truth.csv").write_text("t_s,robot,x_cm,y_cm,facing_deg\n0,r1,0,50,0\nnan,r1,0,0,0\n")
    (folder / "trial.mcap").write_bytes(b"the last good export")
    assert main(["trial", "export", str(folder)]) == 2
    assert "truth.csv:3" in _one_line_error(capsys)
    (folder / "truth.csv").unlink()
    (folder / "nest.db").write_bytes(b"\0" * 4096)
    assert main(["trial", "export", str(folder)]) == 2
    _one_line_error(capsys)
    assert (folder / "trial.mcap").read_bytes() == b"the last good export"
    assert sorted(p.name for p in folder.iterdir()) == ["nest.db", "plan.csv", "trial.json", "trial.mcap"]


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_a_truth_file_is_read_or_refused_in_one_line(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("truth") / "truth.csv"
    path.write_text("t_s,robot,x_cm,y_cm,facing_deg\n" + text, encoding="utf-8", errors="surrogatepass")
    try:
        poses = read_truth(path)
    except UserError as exc:
        assert "\n" not in str(exc)
        return
    assert all(math.isfinite(p.x_cm) and p.t_s >= 0 for p in poses)
    assert [p.t_s for p in poses] == sorted(p.t_s for p in poses)


@settings(max_examples=200, deadline=None)
@given(st.recursive(st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(
                        st.sampled_from(["run", "faults", "kind", "phase", "t", "robot"]), inner, max_size=6),
                    max_leaves=20))
def test_a_trial_record_is_read_or_refused_in_one_line(tmp_path_factory, value):
    path = tmp_path_factory.mktemp("trial") / "trial.json"
    path.write_text(json.dumps(value))
    try:
        rec = read_trial(path)
    except UserError as exc:
        assert "\n" not in str(exc)
        return
    assert all(math.isfinite(f["t"]) and f["t"] >= 0 for f in rec.faults)


def test_truth_csv_is_what_the_trial_sampled(trial):
    with (trial / "truth.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["robot"] for r in rows[:2]] == ["r1", "r2"]
    # set down on the 50 cm ring facing out: r1 north of the beacon facing north, r2 south facing south
    assert [(float(r["x_cm"]), float(r["y_cm"]), float(r["facing_deg"])) for r in rows[:2]] == \
        [(0.0, 50.0, 0.0), (0.0, -50.0, 180.0)]


# ----------------------------------------------------------------------------- live: trial --foxglove PORT

def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _non_loopback_address():
    """This machine's address on its network (no packet is sent), or None when it has none."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("10.255.255.255", 1))
            address = s.getsockname()[0]
        except OSError:
            return None
    return None if address.startswith("127.") else address


class LiveClient:
    """A Foxglove WebSocket client (protocol foxglove.sdk.v1) that subscribes to every channel
    advertised and keeps each message's (topic, log time, payload)."""

    def __init__(self, url):
        import threading

        self.url, self.got, self.errors = url, [], []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.ready = threading.Event()
        self.thread.start()

    def _run(self):
        import struct

        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect

        subs, channels = {}, {}
        try:
            with connect(self.url, subprotocols=["foxglove.sdk.v1"], open_timeout=30) as ws:
                while not self.stop.is_set():
                    try:
                        m = ws.recv(timeout=0.2)
                    except TimeoutError:
                        continue
                    if isinstance(m, str):
                        j = json.loads(m)
                        if j["op"] == "advertise":
                            new = []
                            for c in j["channels"]:
                                channels[c["id"]] = c
                                subs[len(subs) + 1] = c
                                new.append({"id": len(subs), "channelId": c["id"]})
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                            self.ready.set()
                        elif j["op"] == "status" and j.get("level", 0) >= 2:
                            self.errors.append(j.get("message"))
                    else:
                        _, sid, log_time = struct.unpack_from("<BIQ", m)
                        self.got.append((subs[sid]["topic"], subs[sid]["schemaName"], log_time))
        except ConnectionClosed:  # the trial's end stops the server (an early end: the counts fall short)
            pass
        except Exception as exc:
            self.errors.append(repr(exc))

    def close(self):
        self.stop.set()
        self.thread.join(timeout=30)


def test_a_live_trial_streams_the_same_record(tmp_path):
    port = _free_port()
    clients = []

    def started(t):
        assert t.live.url == f"ws://127.0.0.1:{port}"
        clients.append(LiveClient(t.live.url))
        assert clients[0].ready.wait(30)  # subscribed to every topic before the robots start
        address = _non_loopback_address()
        if address is not None:  # loopback only: the network does not reach it
            import socket

            with pytest.raises(OSError), socket.create_connection((address, port), timeout=5):
                pass

    out = tmp_path / "live"
    Trial(TrialOptions(robots=2, plan=make_plan("clustered", 2), seed=2, minutes=1, out=out, progress=False,
                       prediction_runs=5, speed=20.0, foxglove=port, faults=[Fault.parse("hide-beacon@30+10", 2)],
                       on_start=started)).run()
    client = clients[0]
    client.close()
    assert client.errors == []
    db = out / "nest.db"
    started_at, tick_s = run_row(db)
    got = defaultdict(list)
    for topic, schema, log_time in client.got:
        got[topic].append(log_time)
    # every record reached the viewer, stamped as in the file
    for robot in ("r1", "r2"):
        ticks = [t for t, in nest(db, f"SELECT tick FROM poses WHERE robot = '{robot}' ORDER BY tick, id")]
        assert sorted(got[f"/robots/{robot}/pose"]) == pytest.approx(
            [at_ns(started_at, t * tick_s) for t in ticks], abs=NS_TOLERANCE)
        truth = [p.t_s for p in read_truth(out / "truth.csv") if p.robot == robot]
        assert got[f"/robots/{robot}/true_pose"] == pytest.approx([at_ns(started_at, t) for t in truth],
                                                                  abs=NS_TOLERANCE)
    for topic, table in (("/claims", "claims"), ("/events", "events"), ("/pheromones", "pheromones"),
                         ("/pheromone_choices", "pheromone_choices")):
        assert len(got[topic]) == nest(db, f"SELECT COUNT(*) FROM {table}")[0][0], topic
    assert len(got["/faults"]) == 2
    # the field and the tags again every 5 simulated seconds, for a viewer that connects late
    assert len(got["/field"]) == 13 and len(got["/tags"]) == 13 + len(got["/claims"])
    assert {schema for _, schema, _ in client.got} == FOXGLOVE_SCHEMAS


def test_foxglove_options_are_checked_first(tmp_path, capsys):
    out = tmp_path / "t"
    assert main(["trial", "--virtual", "--foxglove-host", "0.0.0.0", "--out", str(out)]) == 2
    assert "--foxglove-host goes with --foxglove PORT" in _one_line_error(capsys)
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        assert main(["trial", "--virtual", "--foxglove", str(busy), "--out", str(out)]) == 2
        assert f"--foxglove {busy}: cannot listen" in _one_line_error(capsys)
    assert not out.exists()
