"""The robot side's subcommands: `robot`, `link`, `tags`, `beacon`."""

from __future__ import annotations

import argparse
import contextlib
import csv
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

from harvester_common.errors import UserError
from harvester_common.storage import write_bytes_atomic, write_text_atomic
from sim.strategy import load_strategy

from .beacon import (DEFAULT_HFOV_DEG, DEFAULT_MASK_BELOW, DEFAULT_THRESHOLD, BeaconCalibration, BeaconDetector,
                     calibrate_from_images, on_axis_area, virtual_calibration)
from .body import RobotGeometry
from .link import FirmwareError, Link, MotionLost
from .protocol import MOTION_COMMANDS, error_meaning
from .render import BeaconScene, beacon_frame
from .rig import close_quietly, open_rig
from .tags import DEFAULT_DETECTOR, DETECTORS, FAMILIES, make_detector
from .virtual_firmware import PtyPort, VirtualFirmware


def register(sub: argparse._SubParsersAction) -> None:
    _register_tags(sub)
    _register_beacon(sub)
    _register_link(sub)
    _register_robot(sub)


# ----------------------------------------------------------------------------- tags

def _register_tags(sub) -> None:
    p = sub.add_parser("tags", help="floor tags: print a sheet, read tags in images")
    tsub = p.add_subparsers(dest="tags_command", metavar="ACTION", required=True)
    r = tsub.add_parser("read", help="print the payload and position of every tag found in each image")
    r.add_argument("images", nargs="+", type=Path, metavar="IMAGE")
    r.add_argument("--detector", choices=DETECTORS, default=DEFAULT_DETECTOR,
                   help=f"decoder (default {DEFAULT_DETECTOR}; 'apriltag' reads AprilTag 36h11)")
    r.set_defaults(func=cmd_tags_read)
    w = tsub.add_parser("print", help="write a printable sheet (PDF or PNG, A4, 300 dpi) of a tag set")
    w.add_argument("-o", "--output", type=Path, required=True, help="sheet.pdf or sheet.png")
    w.add_argument("--ids", default="0-255", help="ids to print, e.g. 0-255 or 1,4,7-9 (default 0-255)")
    w.add_argument("--family", choices=FAMILIES, default="qr",
                   help="qr: payload 'T' + id (T000…); apriltag: 36h11 marker id (default qr)")
    w.add_argument("--size-mm", type=float, default=20.0,
                   help="side of each code without its white margin (default 20 mm, as on the iAnt)")
    w.set_defaults(func=cmd_tags_print)


def read_image(path: Path):
    import cv2  # heavy: OpenCV, to read the images

    if not path.is_file():
        raise UserError(f"{path}: no such file")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise UserError(f"{path}: not an image OpenCV can read")
    return image


def cmd_tags_read(args) -> int:
    detector = make_detector(args.detector)
    images = [(p, read_image(p)) for p in args.images]  # fail on a bad file before printing
    total = 0
    for path, image in images:
        tags = detector.detect(image)
        total += len(tags)
        if not tags:
            print(f"{path}: no tag found")
        for t in tags:
            x, y = t.center
            tid = "-" if t.tag_id is None else str(t.tag_id)
            print(f"{path}: id {tid} at ({x:.1f}, {y:.1f}) px, side {t.side_px:.1f} px: {t.payload!r}")
    return 0 if total else 1


def cmd_tags_print(args) -> int:
    from .tagsheet import parse_ids, write_sheet  # heavy: OpenCV and Pillow draw the sheet

    ids = parse_ids(args.ids)
    files = write_sheet(args.output, ids, args.family, args.size_mm)
    print(f"wrote {len(ids)} {args.family} tags ({args.size_mm:g} mm) to {', '.join(map(str, files))}")
    return 0


# ----------------------------------------------------------------------------- beacon

def _register_beacon(sub) -> None:
    p = sub.add_parser("beacon", help="nest beacon: fit the distance model, find the beacon in images")
    bsub = p.add_subparsers(dest="beacon_command", metavar="ACTION", required=True)

    def detector_options(q, with_calibration: bool) -> None:
        if with_calibration:
            q.add_argument("--calibration", type=Path,
                           help="beacon.json from `harvester beacon calibrate` (default: the virtual camera's fit)")
        q.add_argument("--threshold", type=int, default=None,
                       help=f"grey level counted as lit (default {DEFAULT_THRESHOLD}, or the calibration's)")
        q.add_argument("--hfov", type=float, default=None,
                       help=f"camera's horizontal field of view, degrees (default {DEFAULT_HFOV_DEG:g})")
        q.add_argument("--mask-below", type=float, default=None,
                       help=f"ignore rows below this fraction of the height: the horizon, where floor "
                            f"reflections start (default {DEFAULT_MASK_BELOW:g}; 1 = no mask)")

    c = bsub.add_parser("calibrate", help="fit distance = a·area^b + c from images at measured distances")
    c.add_argument("measurements", type=Path,
                   help="CSV with columns image,distance_cm (image paths relative to the CSV)")
    c.add_argument("-o", "--output", type=Path, required=True, help="where to write beacon.json")
    detector_options(c, with_calibration=False)
    c.set_defaults(func=cmd_beacon_calibrate)

    f = bsub.add_parser("find", help="print the beacon's bearing, size and distance in each image")
    f.add_argument("images", nargs="+", type=Path, metavar="IMAGE")
    detector_options(f, with_calibration=True)
    f.set_defaults(func=cmd_beacon_find)

    r = bsub.add_parser("render", help="write rendered beacon scenes and their measurements.csv "
                                       "(to try calibrate without a robot)")
    r.add_argument("-o", "--output", type=Path, required=True, help="folder for the images and the CSV")
    r.add_argument("--distances", default="100,150,200,300,400,500",
                   help="distances to the beacon's axis in cm (default 100,150,200,300,400,500)")
    r.add_argument("--bearing", type=float, default=0.0, help="bearing of the beacon, degrees (default 0)")
    r.add_argument("--seed", type=int, default=0)
    r.set_defaults(func=cmd_beacon_render)


def _detector(args, calibration=None):
    mask = "calibration" if args.mask_below is None else (None if args.mask_below >= 1.0 else args.mask_below)
    return BeaconDetector(calibration, threshold=args.threshold, hfov_deg=args.hfov, mask_below=mask)


def _read_measurements(path: Path) -> list[tuple[Path, float]]:
    if not path.is_file():
        raise UserError(f"{path}: no such file")
    rows = []
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if not reader.fieldnames or not {"image", "distance_cm"} <= set(reader.fieldnames):
            raise UserError(f"{path}: needs a header line with the columns image,distance_cm")
        for n, row in enumerate(reader, start=2):
            try:
                distance = float(row["distance_cm"])
            except (TypeError, ValueError):
                raise UserError(f"{path}:{n}: distance_cm {row['distance_cm']!r} is not a number") from None
            if not row["image"]:
                raise UserError(f"{path}:{n}: no image named")
            rows.append((path.parent / row["image"], distance))
    return rows


def cmd_beacon_calibrate(args) -> int:
    rows = _read_measurements(args.measurements)
    images = [read_image(p) for p, _ in rows]
    distances = [d for _, d in rows]
    cal, sightings = calibrate_from_images(images, distances, _detector(args))
    print(f"distance = {cal.a:.6g} * area^{cal.b:.6g} + {cal.c:.6g} cm  (area in px at {cal.width}x{cal.height})")
    worst = 0.0
    for (path, d), s in zip(rows, sightings):
        fitted = cal.distance_cm(on_axis_area(s.area_px, s.bearing_deg), cal.width, cal.height)
        worst = max(worst, abs(fitted - d) / d)
        print(f"  {path.name}: area {s.area_px} px, bearing {s.bearing_deg:+.1f}°, "
              f"measured {d:g} cm, fitted {fitted:.1f} cm")
    cal.save(args.output)
    print(f"wrote {args.output} (largest misfit {100 * worst:.1f} %)")
    return 0


def cmd_beacon_find(args) -> int:
    cal = BeaconCalibration.load(args.calibration) if args.calibration else virtual_calibration()
    detector = _detector(args, cal)
    images = [(p, read_image(p)) for p in args.images]
    seen = 0
    for path, image in images:
        s = detector.detect(image)
        if s is None:
            print(f"{path}: no beacon (nothing at or above grey {detector.threshold} above the mask)")
            continue
        seen += 1
        print(f"{path}: bearing {s.bearing_deg:+.2f}°, area {s.area_px} px, distance {s.distance_cm:.1f} cm")
    return 0 if seen else 1


def cmd_beacon_render(args) -> int:
    import cv2  # heavy: OpenCV, to write the frames

    try:
        distances = [float(x) for x in args.distances.split(",") if x.strip()]
    except ValueError:
        raise UserError(f"--distances {args.distances!r}: give numbers in cm, e.g. 100,200,300") from None
    if not distances or min(distances) <= 20:
        raise UserError("--distances: give distances above 20 cm (the beacon's radius is 8.9 cm)")
    rng = np.random.default_rng(args.seed)
    lines = ["image,distance_cm"]
    for d in distances:
        name = f"beacon_{d:g}cm.png"
        ok, png = cv2.imencode(".png", beacon_frame(BeaconScene(d, args.bearing), rng))
        write_bytes_atomic(args.output / name, png.tobytes())
        lines.append(f"{name},{d:g}")
    write_text_atomic(args.output / "measurements.csv", "\n".join(lines) + "\n")
    print(f"wrote {len(distances)} scenes and {args.output / 'measurements.csv'}")
    return 0


# ----------------------------------------------------------------------------- link

def _register_link(sub) -> None:
    p = sub.add_parser("link", help="send firmware commands over serial and print the replies "
                                    "(an interactive console without commands)",
                       description="Each COMMAND is one firmware command line, quoted when it has "
                                   "arguments: harvester link --port /dev/ttyACM0 INFO 'TURN 90' 'DRIVE 20'. "
                                   "Motions wait for their !DONE/!STOPPED event, keeping the heartbeat fed.")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="serial port (/dev/ttyACM0, /dev/serial/by-id/…, or a pyserial URL)")
    where.add_argument("--virtual", action="store_true", help="talk to the stand-in firmware (no robot needed)")
    p.add_argument("--baud", type=int, default=115200)
    p.add_argument("--timeout", type=float, default=0.5, help="reply timeout in seconds (default 0.5)")
    p.add_argument("--motion-timeout", type=float, default=60.0,
                   help="longest wait for a motion's end in seconds (default 60)")
    p.add_argument("commands", nargs="*", metavar="COMMAND")
    p.set_defaults(func=cmd_link)


def _run_link_command(link, text: str, motion_timeout: float) -> bool:
    """Sends one command line and prints what came back; False when the firmware refused it."""
    words = text.split()
    if not words:
        return True
    command, args = words[0].upper(), words[1:]
    try:
        if command in MOTION_COMMANDS:
            event = link.move(command, *args, timeout=motion_timeout)
            print(f"{text}: OK, then {event.raw.rsplit('*', 1)[0]}")
        else:
            reply = link.request(command, *args)
            print(f"{text}: {reply.raw.split(' ', 1)[1].rsplit('*', 1)[0]}")
        return True
    except FirmwareError as exc:
        print(f"{text}: ERR {exc.code} {exc.name} ({error_meaning(exc.code)})")
        return False
    except MotionLost as exc:
        print(f"{text}: {exc}")
        return False
    except ValueError as exc:  # an argument the protocol cannot carry
        print(f"{text}: not sent: {exc}")
        return False


def cmd_link(args) -> int:
    port_server = None
    if args.virtual:
        port_server = PtyPort(VirtualFirmware()).start()
        port = str(port_server.path)
    else:
        port = args.port
    link = Link(port, baudrate=args.baud, reply_timeout=args.timeout)
    try:
        info = link.open()
        print(f"connected to {port}: firmware {info.firmware}, protocol {info.protocol}, "
              f"compass {info.magnetometer} (calibration {info.calibration}), strategy hash {info.params_hash}")
        ok = True
        if args.commands:
            for text in args.commands:
                ok &= _run_link_command(link, text, args.motion_timeout)
            return 0 if ok else 1
        interactive = sys.stdin.isatty()
        if interactive:
            print("one command per line (e.g. PING, STATUS, TURN 90, DRIVE 20); Ctrl-C stops the motors; "
                  "quit or Ctrl-D ends")
        while True:
            try:
                line = input("> " if interactive else "")
            except EOFError:
                break
            except KeyboardInterrupt:
                print("\nstopping the motors")
                link.stop()
                continue
            if line.strip().lower() in ("quit", "exit"):
                break
            try:
                ok &= _run_link_command(link, line, args.motion_timeout)
            except KeyboardInterrupt:
                print("\nstopping the motors")
                link.stop()
        return 0 if ok else 1
    finally:
        try:
            link.stop_and_close()
        finally:
            if port_server is not None:
                port_server.close()


# ----------------------------------------------------------------------------- robot

def _register_robot(sub) -> None:
    p = sub.add_parser("robot", help="run the robot's companion app: the CPFA over the serial link, "
                                     "cameras and the nest server (--virtual: no hardware)",
                       description="Forages with the CPFA. The strategy is the one flashed in the firmware "
                                   "unless --strategy is given. Without hardware, --virtual runs the same app "
                                   "against a simulated robot and a local nest server with its dashboard.")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="the robot's serial port")
    where.add_argument("--virtual", action="store_true", help="a simulated robot, world and cameras")
    p.add_argument("--down-camera", help="tag camera: device number, folder of images or video file")
    p.add_argument("--front-camera", help="beacon camera: device number, folder of images or video file")
    p.add_argument("--nest", help="nest server URL, e.g. http://nest.local:8765 (--virtual: a local one by default)")
    p.add_argument("--token", help="this robot's token (harvester nest add-robot NAME prints it)")
    p.add_argument("--strategy", type=Path, help="strategy.json to run instead of the firmware's parameters")
    p.add_argument("--beacon-calibration", type=Path, help="beacon.json from `harvester beacon calibrate`")
    p.add_argument("--detector", choices=DETECTORS, default=DEFAULT_DETECTOR, help="tag decoder")
    p.add_argument("--outbox", type=Path, help="where claims and telemetry wait when the nest is unreachable "
                                               "(default runs/robot/outbox.sqlite)")
    p.add_argument("--trips", type=int, help="stop after this many trips (default: run until Ctrl-C)")
    p.add_argument("--minutes", type=float, help="stop after this many minutes of the robot's clock")
    p.add_argument("--seed", type=int, default=None, help="random seed of the CPFA's draws (and the virtual world)")
    g = p.add_argument_group("robot geometry (cm, from the centre of rotation)")
    g.add_argument("--robot-radius-cm", type=float, default=10.0, help="to the ranger and front camera (default 10)")
    g.add_argument("--down-offset-cm", type=float, default=12.0,
                   help="to the centre of the down camera's view, straight ahead (default 12)")
    g.add_argument("--down-px-per-cm", type=float, default=50.0,
                   help="the down camera's scale on the floor (default 50 px/cm)")
    v = p.add_argument_group("virtual robot")
    v.add_argument("--speed", type=float, default=1.0, help="simulated seconds per second (default 1: real time)")
    v.add_argument("--world", choices=("piles", "scattered"), default="piles",
                   help="tag layout: piles of 16, 8, 8, 4, 4 and singles, or 150 scattered tags (default piles)")
    v.add_argument("--db", type=Path, default=Path("runs/virtual/nest.db"),
                   help="the local nest server's database (default runs/virtual/nest.db)")
    v.add_argument("--keep-serving", action="store_true", help="keep the local nest and its dashboard up afterwards")
    p.set_defaults(func=checked_robot, app_modes=())


def add_app_mode(robot_parser: argparse.ArgumentParser, mode) -> None:
    """Another way to run the robot's app than foraging, added by the part that owns it (the
    calibration's rounds, host.calibration.records.register): mode.add_arguments(parser) adds its
    options to `harvester robot`, and mode.run(app, args, seed) runs it on the opened app when its
    options ask for it (returning the exit status), else returns None and the robot forages."""
    mode.add_arguments(robot_parser)
    robot_parser.set_defaults(app_modes=robot_parser.get_default("app_modes") + (mode,))


def checked_robot(args) -> int:
    """robot, after its numbers are checked: NaN and infinity are not speeds or durations."""
    if not 0 < args.speed < float("inf"):
        raise UserError("--speed must be a positive finite number")
    if args.minutes is not None and not 0 < args.minutes < float("inf"):
        raise UserError("--minutes must be a positive finite number")
    return cmd_robot(args)


def _strategy_params(path: Path | None):
    if path is None:
        return None, None
    s = load_strategy(path)
    return s.parameters, s.header_hash  # compared with the firmware's banner


def cmd_robot(args) -> int:
    """Validation, the rig (real or virtual), the foraging loop, the report."""
    from .app import AppOptions, RobotApp  # heavy: the app loads the simulator kernel (numba) and httpx

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args.trips is not None and args.trips < 1:
        raise UserError("--trips must be at least 1")
    if not (args.speed > 0 and math.isfinite(args.speed)):
        raise UserError("--speed must be a positive number")
    if args.minutes is not None and not (args.minutes > 0 and math.isfinite(args.minutes)):
        raise UserError("--minutes must be a positive number")
    if not all(v > 0 and math.isfinite(v) for v in (args.robot_radius_cm, args.down_offset_cm, args.down_px_per_cm)):
        raise UserError("the robot's geometry must be positive numbers")
    geometry = RobotGeometry(args.robot_radius_cm, args.down_offset_cm, args.down_px_per_cm)
    strategy, _ = _strategy_params(args.strategy)
    seed = args.seed if args.seed is not None else int(np.random.SeedSequence().entropy % 2**32)
    rng = np.random.default_rng(seed)
    with open_rig(args, rng, geometry, strategy) as rig, contextlib.ExitStack() as stack:
        options = AppOptions(port=rig.port, down=rig.down, front=rig.front, calibration=rig.calibration,
                             nest_url=rig.nest_url, token=rig.token, outbox=rig.outbox,
                             seed=int(rng.integers(2**63)), detector=args.detector, strategy=strategy,
                             strategy_name=str(args.strategy) if args.strategy else None, geometry=geometry,
                             controller_clock=rig.controller_clock)
        app = RobotApp(options).open()
        stack.callback(close_quietly, app.close)
        for mode in getattr(args, "app_modes", ()):  # e.g. --calibration-plan: host.calibration's rounds
            status = mode.run(app, args, seed)
            if status is not None:
                return status
        record = app.forage(trips=args.trips, minutes=args.minutes)
        print(f"done: {record.trips} trips, {len(record.finds)} finds, {len(record.fixes)} fixes, "
              f"{record.localisation_failures} localisation failures, {len(app.client.outbox)} records still queued")
        if rig.local_nest is not None and args.keep_serving:
            print("nest still serving; Ctrl-C ends")
            while True:
                time.sleep(1)
        return 0
