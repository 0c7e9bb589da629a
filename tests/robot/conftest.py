from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
QR_PHOTOS = ROOT.parent / "shared" / "testdata" / "qr-photos"


@pytest.fixture
def qr_photos() -> Path:
    if not QR_PHOTOS.is_dir():
        pytest.skip(f"real QR photos not present at {QR_PHOTOS} (../shared/testdata/qr-photos)")
    return QR_PHOTOS
