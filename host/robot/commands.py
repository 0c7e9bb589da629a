"""The robot side's subcommands: `robot`, `link`, `tags`, `beacon`."""

from __future__ import annotations

import argparse
from pathlib import Path

from sim.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    _register_tags(sub)


# ----------------------------------------------------------------------------- tags

def _register_tags(sub) -> None:
    from .tags import DEFAULT_DETECTOR, DETECTORS, FAMILIES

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
    import cv2

    if not path.is_file():
        raise UserError(f"{path}: no such file")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise UserError(f"{path}: not an image OpenCV can read")
    return image


def cmd_tags_read(args) -> int:
    from .tags import make_detector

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
    from .tagsheet import parse_ids, write_sheet

    ids = parse_ids(args.ids)
    files = write_sheet(args.output, ids, args.family, args.size_mm)
    print(f"wrote {len(ids)} {args.family} tags ({args.size_mm:g} mm) to {', '.join(map(str, files))}")
    return 0
