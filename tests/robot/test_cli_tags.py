"""`harvester tags print` and `harvester tags read`, run through the real CLI entry point."""

import cv2
import pytest

from host.robot.tagsheet import mm_to_px
from sim.cli import main


def test_print_a_sheet_then_read_every_tag_back_at_its_printed_size(tmp_path, capsys):
    sheet = tmp_path / "sheet.png"
    assert main(["tags", "print", "-o", str(sheet), "--ids", "0-3,250", "--size-mm", "20"]) == 0
    capsys.readouterr()
    assert main(["tags", "read", str(sheet)]) == 0
    out = capsys.readouterr().out
    for i in (0, 1, 2, 3, 250):
        assert f"id {i} at" in out and f"'T{i:03d}'" in out
    # 20 mm at 300 dpi: the decoder's corners span the code's side.
    sides = [float(line.split("side ")[1].split(" px")[0]) for line in out.splitlines()]
    assert all(abs(s - mm_to_px(20)) < 0.03 * mm_to_px(20) for s in sides)


def test_a_full_set_spills_onto_pages_and_pdf_holds_them_all(tmp_path, capsys):
    pdf = tmp_path / "tags.pdf"
    assert main(["tags", "print", "-o", str(pdf)]) == 0  # 256 tags
    data = pdf.read_bytes()
    assert data.startswith(b"%PDF")
    pages = data.count(b"/Type /Page") - data.count(b"/Type /Pages")
    assert pages == 6  # 20 mm codes with margins: 6 × 8 = 48 on an A4 page
    png = tmp_path / "tags.png"
    assert main(["tags", "print", "-o", str(png), "--family", "apriltag", "--ids", "0-99"]) == 0
    pages = sorted(tmp_path.glob("tags*.png"))
    assert len(pages) >= 2
    capsys.readouterr()
    assert main(["tags", "read", "--detector", "apriltag", *map(str, pages)]) == 0
    out = capsys.readouterr().out
    assert {int(line.split("id ")[1].split(" ")[0]) for line in out.splitlines()} == set(range(100))


def test_real_photo_payload_is_printed(qr_photos, capsys):
    photo = qr_photos / "qrcode-6" / "1.png"
    assert main(["tags", "read", str(photo)]) == 0
    expected = (qr_photos / "qrcode-6" / "1.txt").read_bytes().decode("utf-8")
    assert repr(expected) in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["tags", "read", "/nonexistent/x.png"], "no such file"),
    (["tags", "print", "-o", "/tmp/never.doc"], "write a .pdf or a .png"),
    (["tags", "print", "-o", "/tmp/never.pdf", "--ids", "9-3"], "tag ids"),
    (["tags", "print", "-o", "/tmp/never.pdf", "--family", "apriltag", "--ids", "580-600"], "up to 586"),
])
def test_bad_input_is_a_clear_error_with_exit_2(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_not_an_image_and_no_tag(tmp_path, capsys):
    junk = tmp_path / "junk.png"
    junk.write_text("not a picture")
    assert main(["tags", "read", str(junk)]) == 2
    assert "not an image" in capsys.readouterr().err
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), 128 * __import__("numpy").ones((100, 100), "uint8"))
    assert main(["tags", "read", str(blank)]) == 1  # ran fine, found nothing
    assert "no tag found" in capsys.readouterr().out
