"""The committed results (results/*/) are the output of the documented commands: every table of a
committed report is re-rendered from its committed records, and its figures are redrawn."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sim.experiments import records, report

RESULTS = Path(__file__).resolve().parents[2] / "results"
FOLDERS = sorted(p.parent for p in RESULTS.glob("*/experiment.json"))


def test_results_are_committed():
    assert {f.name for f in FOLDERS} >= {"paper-error-tolerance", "paper-flexibility", "paper-scalability-standard"}, FOLDERS


@pytest.mark.parametrize("folder", FOLDERS, ids=lambda p: p.name)
def test_committed_tables_are_their_records(folder):
    data = report.read_experiment(folder)
    s = report.settings_of(data)
    recs = records.load(folder)  # the compressed records/*.jsonl.gz
    text = (folder / "report.md").read_text()
    sections = report.STUDIES[data["study"]].sections(recs, s)
    assert sections
    for title, body in sections:
        assert f"## {title}\n\n{body}\n" in text, title
    for name in ("evaluations", "generations", "strategies"):
        assert (folder / "records" / f"{name}.jsonl.gz").is_file()
    # the report names the run's preset, and a smaller one is flagged
    assert f"preset `{data['preset']}`" in text
    assert ("Not converged" in text) == bool(report.not_converged(s))


def test_a_committed_report_redraws_its_figures(tmp_path):
    folder = next(f for f in FOLDERS if f.name == "paper-scalability-standard")
    written = report.replot(folder, tmp_path)
    names = {p.name for p in written}
    assert names and all((folder / n).is_file() for n in names)
    assert all(f"]({n})" in (folder / "report.md").read_text() for n in names)
    assert json.loads((folder / "experiment.json").read_text())["preset"] == "paper"
