"""bench/field_effects.py measures the field's effects from virtual trials: its search reads (new
tags read per resource visit, by the ground truth) and the values a preset takes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

import field_effects as bench  # noqa: E402

from sim import field_effects as fe  # noqa: E402


def _trial(visits, read, looks=100, visited_read=None):
    return {"search_visits": {"looks": looks, "visits": visits, "read": read,
                              "visited_read": read if visited_read is None else visited_read}}


def test_search_reads_are_reads_per_visit_with_an_exact_poisson_interval():
    values, ev = bench.search_reads([_trial(40, 30), _trial(60, 50)], 0.47)
    assert values == {"search_reads_per_visit": 0.8, "search_cell_reads_per_visit": 0.8,
                      "search_calibrated_detection": 0.47}
    lo, hi = ev["ci95"]
    assert lo < 0.8 < hi and hi - lo < 0.5  # 80 reads over 100 visits: about ±0.18
    # more reads than visits (the window's cells beside the step) is a rate above one
    assert bench.search_reads([_trial(10, 15)], 0.47)[0]["search_reads_per_visit"] == 1.5
    # nothing measured: the effect stays at the model's rate
    assert bench.search_reads([_trial(0, 0)], 0.47)[0] == {"search_reads_per_visit": 0.0,
                                                           "search_cell_reads_per_visit": 0.0,
                                                           "search_calibrated_detection": 0.0}
    # the visited cell's own tag read at 20 of 50 visits, 35 reads in all
    assert bench.search_reads([_trial(50, 35, visited_read=20)], 0.47)[0]["search_cell_reads_per_visit"] == 0.4


@pytest.mark.slow
def test_the_bench_measures_every_value_from_a_short_trial(tmp_path):
    out = tmp_path / "fe"
    res = subprocess.run([sys.executable, str(ROOT / "bench" / "field_effects.py"), "--robots", "1",
                          "--distributions", "random", "--seeds", "1", "--minutes", "3", "--out", str(out),
                          "--write", str(tmp_path / "measured.json")], cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    data = json.loads((tmp_path / "measured.json").read_text())
    values = fe.FieldValues.from_json(data["values"], "measured.json")
    ev = data["evidence"]["search_reads"]
    assert ev["looks"] > 50 and 0 <= ev["visited_read"] <= ev["visits"] <= ev["looks"]
    if ev["visits"]:
        assert values.search_reads_per_visit == pytest.approx(ev["read"] / ev["visits"], abs=1e-4)
    assert 0 < values.search_calibrated_detection < 1  # the profile's fitted model's detection
