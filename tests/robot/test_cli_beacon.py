"""`harvester beacon render|calibrate|find` through the real CLI."""

import json

import pytest

from sim.cli import main


def test_render_calibrate_then_find(tmp_path, capsys):
    scenes = tmp_path / "scenes"
    assert main(["beacon", "render", "-o", str(scenes), "--distances", "100,200,300,400,500"]) == 0
    assert main(["beacon", "calibrate", str(scenes / "measurements.csv"), "-o", str(tmp_path / "b.json")]) == 0
    cal = json.loads((tmp_path / "b.json").read_text())
    assert cal["b"] < 0 and cal["width"] == 640
    test = tmp_path / "test"
    assert main(["beacon", "render", "-o", str(test), "--distances", "250", "--bearing", "-15", "--seed", "3"]) == 0
    capsys.readouterr()
    assert main(["beacon", "find", str(test / "beacon_250cm.png"), "--calibration", str(tmp_path / "b.json")]) == 0
    out = capsys.readouterr().out
    bearing = float(out.split("bearing ")[1].split("°")[0])
    distance = float(out.split("distance ")[1].split(" cm")[0])
    assert abs(bearing + 15) < 2 and abs(distance - 250) < 25


@pytest.mark.parametrize("csv_text, message", [
    ("picture,metres\na.png,1\n", "image,distance_cm"),
    ("image,distance_cm\nbeacon_100cm.png,far\n", "not a number"),
    ("image,distance_cm\nmissing.png,100\n", "no such file"),
    ("image,distance_cm\nbeacon_100cm.png,100\nbeacon_200cm.png,200\n", "at least 3"),
])
def test_bad_measurements_are_clear_errors(tmp_path, capsys, csv_text, message):
    assert main(["beacon", "render", "-o", str(tmp_path), "--distances", "100,200"]) == 0
    (tmp_path / "m.csv").write_text(csv_text)
    assert main(["beacon", "calibrate", str(tmp_path / "m.csv"), "-o", str(tmp_path / "b.json")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "b.json").exists()
