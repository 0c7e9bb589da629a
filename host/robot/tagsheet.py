"""Printable sheets of floor tags (A4 pages at 300 dpi, as PDF or PNG).

Each tag is drawn at its stated physical size with its white quiet zone and its id written
under it, on a grid with room to cut. Print at 100 % scale ("actual size"), not "fit to page".
"""

from __future__ import annotations

import io
import math
import re
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from harvester_common.errors import UserError
from harvester_common.storage import write_bytes_atomic

from .tags import APRILTAG_IDS, MAX_TAG_ID, qr_payload, tag_matrix

DPI = 300
A4_MM = (210.0, 297.0)
PAPERS_MM = {"a4": A4_MM, "letter": (215.9, 279.4), "a3": (297.0, 420.0)}  # portrait (width, height)
TAG_SIZE_MM = 20.0  # the floor tags' code side: the size the robots' cameras and the virtual field assume
MARGIN_MM = 10.0
GAP_MM = 6.0
LABEL_MM = 4.0
QUIET_MODULES = 2


def mm_to_px(mm: float) -> int:
    return int(round(mm / 25.4 * DPI))


MAX_SHEET_TAGS = 10_000  # 40 A4 pages of 20 mm tags: more is a typo, not a print job


def parse_ids(text: str) -> list[int]:
    """'0-255', '3,5,9-12' → ids in the order given, without repeats (at most MAX_SHEET_TAGS)."""
    ids: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        m = re.fullmatch(r"([0-9]{1,12})(?:-([0-9]{1,12}))?", part)
        if m is None or (m[2] is not None and int(m[2]) < int(m[1])):
            raise UserError(f"tag ids {text!r}: write them as '0-255' or '1,4,7-9'")
        a = int(m[1])
        b = a if m[2] is None else int(m[2])
        if b > MAX_TAG_ID:
            raise UserError(f"tag ids go up to {MAX_TAG_ID} ({b} given)")
        if len(ids) + (b - a + 1) > MAX_SHEET_TAGS:
            raise UserError(f"tag ids {text!r}: at most {MAX_SHEET_TAGS:,} tags a sheet")
        ids.extend(range(a, b + 1))
    if not ids:
        raise UserError("no tag ids given")
    return list(dict.fromkeys(ids))


def _label(tag_id: int, family: str) -> str:
    return qr_payload(tag_id) if family == "qr" else f"36h11 #{tag_id}"


def render_pages(ids: list[int], family: str = "qr", size_mm: float = TAG_SIZE_MM,
                 paper: str = "a4") -> list[Image.Image]:
    """The tags laid out on pages of `paper` (a4, letter, a3); size_mm is the side of the code,
    without the quiet zone."""
    if family == "apriltag" and max(ids) >= APRILTAG_IDS:
        raise UserError(f"AprilTag 36h11 ids go up to {APRILTAG_IDS - 1}")
    if not 5.0 <= size_mm <= 150.0:
        raise UserError(f"tag size {size_mm} mm: choose between 5 and 150 mm")
    if paper not in PAPERS_MM:
        raise UserError(f"paper {paper!r}: choose from {', '.join(PAPERS_MM)}")
    page_w, page_h = mm_to_px(PAPERS_MM[paper][0]), mm_to_px(PAPERS_MM[paper][1])
    margin, gap, label_h = mm_to_px(MARGIN_MM), mm_to_px(GAP_MM), mm_to_px(LABEL_MM)
    header_h = mm_to_px(8.0)
    modules = tag_matrix(ids[0], family).shape[0]
    cell = mm_to_px(size_mm * (modules + 2 * QUIET_MODULES) / modules)
    cols = max(1, (page_w - 2 * margin + gap) // (cell + gap))
    rows = max(1, (page_h - 2 * margin - header_h + gap) // (cell + label_h + gap))
    if cell > page_w - 2 * margin:
        raise UserError(f"a {size_mm} mm tag does not fit on an {paper.upper()} page")
    per_page = cols * rows
    font = ImageFont.load_default(size=max(12, int(label_h * 0.8)))
    scheme = ("QR version 1-H, payload 'T' + id in 3+ digits" if family == "qr"
              else "AprilTag 36h11, id = marker id")
    pages = []
    for p in range(math.ceil(len(ids) / per_page)):
        page = Image.new("L", (page_w, page_h), 255)
        draw = ImageDraw.Draw(page)
        chunk = ids[p * per_page:(p + 1) * per_page]
        draw.text((margin, margin), f"harvester floor tags: {scheme}; code {size_mm:g} mm; "
                  f"ids {chunk[0]}..{chunk[-1]}; page {p + 1}; {paper.upper()}, print at 100 % scale",
                  fill=0, font=font)
        for k, tag_id in enumerate(chunk):
            r, c = divmod(k, cols)
            x = margin + c * (cell + gap)
            y = margin + header_h + r * (cell + label_h + gap)
            m = tag_matrix(tag_id, family)
            code = cv2.resize(m, (mm_to_px(size_mm),) * 2, interpolation=cv2.INTER_NEAREST)
            q = (cell - code.shape[0]) // 2
            page.paste(Image.fromarray(code), (x + q, y + q))
            # Thin grey cut marks at the quiet zone's corners, outside the zone itself.
            for cx, cy in ((x, y), (x + cell, y), (x, y + cell), (x + cell, y + cell)):
                draw.line([(cx - 8, cy), (cx + 8, cy)], fill=160)
                draw.line([(cx, cy - 8), (cx, cy + 8)], fill=160)
            draw.text((x, y + cell + 2), _label(tag_id, family), fill=0, font=font)
        pages.append(page)
    return pages


def write_sheet(path: Path, ids: list[int], family: str = "qr", size_mm: float = TAG_SIZE_MM,
                paper: str = "a4") -> list[Path]:
    """Writes a PDF (all pages) or PNGs (one per page: name.png, name-2.png, …); returns the files."""
    path = Path(path)
    pages = render_pages(ids, family, size_mm, paper)
    suffix = path.suffix.lower()
    if suffix == ".pdf":
        buf = io.BytesIO()
        # Bilevel pages keep a 256-tag PDF small; the codes are black and white anyway.
        bilevel = [p.convert("1", dither=Image.Dither.NONE) for p in pages]
        bilevel[0].save(buf, "PDF", resolution=DPI, save_all=True, append_images=bilevel[1:])
        write_bytes_atomic(path, buf.getvalue())
        return [path]
    if suffix == ".png":
        out = []
        for i, page in enumerate(pages):
            target = path if i == 0 else path.with_name(f"{path.stem}-{i + 1}{path.suffix}")
            buf = io.BytesIO()
            page.save(buf, "PNG", dpi=(DPI, DPI))
            write_bytes_atomic(target, buf.getvalue())
            out.append(target)
        return out
    raise UserError(f"{path}: write a .pdf or a .png")


def page_array(page: Image.Image) -> np.ndarray:
    return np.asarray(page.convert("L"))
