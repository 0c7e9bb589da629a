"""The vision frames/s figures are stated in one place, host/robot/README.md's table, written by
bench/robot_vision.py --readme; the other pages refer to it. (No timing is asserted here.)"""

import importlib.util
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def bench():
    spec = importlib.util.spec_from_file_location("robot_vision", ROOT / "bench" / "robot_vision.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_robot_readme_holds_the_benchmarks_table_as_it_writes_it():
    rv = bench()
    text = rv.README.read_text()
    block = text.split(rv.BEGIN, 1)[1].split(rv.END, 1)[0].strip("\n")
    rows = [line for line in block.splitlines() if line.startswith("| ") and not line.startswith("| pipeline")]
    parsed = [re.fullmatch(r"\| (.+) \| (\d+) \| (\d+)–(\d+) \| (\d+) of (\d+) \|", row) for row in rows]
    assert len(rows) == 4 and all(parsed), rows
    results = [(m[1], float(m[2]), float(m[3]), float(m[4]), int(m[5]), int(m[6])) for m in parsed]
    context = re.search(r"\(([^()]*load average [\d.]+)\)", block)[1]
    assert re.search(r"\d+ cores, load average [\d.]+$", context)  # the machine, by its cores and load
    assert rv.table(results, context) == block  # exactly what the benchmark writes, nothing retyped
    assert rv.with_table(text, block) == text


def test_no_other_page_states_vision_frames_per_second():
    rv = bench()
    pages = [ROOT / "README.md", ROOT / "host" / "robot" / "README.md"]
    # "400–700 frames/s", "(zxing-cpp) 281–382", "beacon 192–430": the ways a figure was stated
    figure = re.compile(r"\d+\s*(?:–\s*\d+\s*)?(?:frames/s|frames per second|fps)\b|"
                        r"(?:\(zxing-cpp\)|AprilTag|OpenCV QR|beacon)\s+\d+–\d+", re.I)
    for page in pages:
        text = page.read_text()
        if page == rv.README:
            text = text.split(rv.BEGIN)[0] + text.split(rv.END)[1]
        assert not figure.search(text), (page, figure.search(text)[0])
    assert "bench/robot_vision.py --readme" in (ROOT / "README.md").read_text()


def test_with_table_replaces_only_the_block():
    rv = bench()
    text = f"intro\n{rv.BEGIN}\nold table\n{rv.END}\noutro\n"
    assert rv.with_table(text, "new table") == f"intro\n{rv.BEGIN}\nnew table\n{rv.END}\noutro\n"
