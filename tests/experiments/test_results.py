"""The committed results (results/*/) are the output of the documented commands: every table of a
committed report is re-rendered from its committed records, and its figures are redrawn."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sim.experiments import records, report
from sim.experiments.settings import PRESETS

RESULTS = Path(__file__).resolve().parents[2] / "results"
FOLDERS = sorted(p.parent for p in RESULTS.glob("*/experiment.json"))


def test_results_are_committed():
    assert {f.name for f in FOLDERS} >= {"paper-error-tolerance", "paper-flexibility", "paper-scalability-standard",
                                         "scalability-large-reduced"}, FOLDERS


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


def test_the_large_arena_results_cover_every_size_of_the_paper():
    folder = RESULTS / "scalability-large-reduced"
    data = report.read_experiment(folder)
    s = report.settings_of(data)
    assert data["preset"] == "large-reduced" and s.parts == ("large",)
    assert s.large_sizes == PRESETS["paper"].large_sizes
    recs = records.load(folder)
    # every size evolved (information on and off) and measured, each hour with its dispersal
    assert {(r["robots"], r["information"]) for r in recs.strategies} == {
        (n, i) for n in s.large_sizes for i in ("on", "off")}
    assert len(recs.strategies) == 2 * len(s.large_sizes) * s.repeats
    assert {r["robots"] for r in recs.evaluations} == set(s.large_sizes)
    assert all(r["search_starts"] >= 1 and "find_distance_sum" in r for r in recs.evaluations)
    text = (folder / "report.md").read_text()
    assert "**Not converged: GA smaller than the paper's**" in text.split("## What was run")[0]
    assert "what preset `large-reduced` gives up" in text and "## (b) Dispersal" in text
    assert "](large_dispersal.png)" in text and (folder / "large_dispersal.png").is_file()
