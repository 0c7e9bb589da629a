"""plan.pdf as a person lays tags from it: every tag on a page at a stated, true scale, on the
chosen paper; each page's anchor a tag of that page at its planned offset; no two texts of a
page overlapping (checked on the pages as the renderer lays them out, box by box)."""

from __future__ import annotations

import itertools
import re

import pytest

from host.plan.folder import write_plan
from host.plan.layout import make_plan
from host.plan.planmap import SCALES, check_anchor, page_figures, papers_mm, plan_pages


def _render(fig):
    """The page laid out by the Agg renderer that draws it, without the pixels: Matplotlib's draw
    without rendering places every text as the real draw does (the same boxes, to the last bit, on
    every page of the three plans below), for a third of the drawing's CPU."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    fig.draw_without_rendering()
    return canvas.get_renderer()


def _texts(fig, renderer):
    """Every visible, non-empty text of the page with its box on the rendered page (pixels)."""
    from matplotlib.text import Text

    return [(t.get_text(), t.get_window_extent(renderer)) for t in fig.findobj(Text)
            if t.get_visible() and t.get_text().strip()]


def _page_text(fig) -> str:
    from matplotlib.text import Text

    return " ".join(t.get_text() for t in fig.findobj(Text))


@pytest.mark.parametrize("name, seed", [("powerlaw", 3), ("random", 1), ("clustered", 2)])
@pytest.mark.parametrize("paper", ["a4", "letter", "a3"])
def test_every_tag_is_on_one_page_at_a_scale_that_fits_the_paper(name, seed, paper):
    plan = make_plan(name, seed)
    pages = plan_pages(plan, paper)
    assert pages[0].kind == "overview" and len(pages[0].tags) == len(plan)
    on_pages = [t.tag for p in pages[1:] for t in p.tags]
    assert sorted(on_pages) == sorted(t.tag for t in plan.tags)  # singles too, each exactly once
    kinds = {p.kind for p in pages[1:]}
    assert ("singles" in kinds) == (name != "clustered") and ("pile" in kinds) == (name != "random")
    w_mm, h_mm = papers_mm()[paper]
    for p in pages:
        assert p.scale in SCALES
        x0, x1, y0, y1 = p.region
        assert (x1 - x0) * 10 / p.scale < w_mm - 24 and (y1 - y0) * 10 / p.scale < h_mm - 24
        for t in p.tags:  # every tag of a page lies on its map
            assert x0 < t.x_cm < x1 and y0 < t.y_cm < y1
        assert check_anchor(plan, p) in p.tags


def test_an_anchor_that_is_not_a_tag_of_its_page_is_refused():
    from dataclasses import replace

    from host.plan.layout import PlanTag

    plan = make_plan("powerlaw", 3)
    pages = plan_pages(plan)
    pile = next(p for p in pages if p.kind == "pile")
    xs, ys = [t.x_cm for t in pile.tags], [t.y_cm for t in pile.tags]
    corner = PlanTag("T999", min(xs), min(ys))  # the south-west corner of a round pile: no tag lies there
    assert (corner.x_cm, corner.y_cm) not in {(t.x_cm, t.y_cm) for t in plan.tags}
    with pytest.raises(AssertionError, match="not a tag of the page"):
        check_anchor(plan, replace(pile, anchor=corner))
    other = next(t for t in plan.tags if t not in pile.tags)
    with pytest.raises(AssertionError, match="not a tag of the page"):
        check_anchor(plan, replace(pile, anchor=other))  # a real tag, but of another page


@pytest.mark.slow
@pytest.mark.parametrize("name, seed, paper", [("powerlaw", 3, "a4"), ("random", 1, "letter"),
                                               ("powerlaw", 10, "a3")])
def test_no_two_texts_of_a_page_overlap_and_each_page_states_its_true_scale_and_anchor(name, seed, paper):
    plan = make_plan(name, seed)
    w_mm, h_mm = papers_mm()[paper]
    where = plan.by_tag()
    n = 0
    for page, fig in page_figures(plan, paper):
        n += 1
        renderer = _render(fig)
        texts = _texts(fig, renderer)
        assert len(texts) >= 8
        page_box = fig.bbox
        for text, box in texts:  # on the paper, clear of the printer's edge
            assert box.x0 >= page_box.x0 + 4 / 25.4 * fig.dpi and box.x1 <= page_box.x1 - 4 / 25.4 * fig.dpi, text
        for (ta, a), (tb, b) in itertools.combinations(texts, 2):
            assert not a.overlaps(b), f"page {page.number}: {ta!r} overlaps {tb!r}"
        if page.kind == "singles":  # each single tag's id is written on its page
            shown = {t for t, _ in texts}
            assert {t.tag for t in page.tags} <= shown
        words = " ".join(_page_text(fig).split())
        # the scale is stated, and true: the map's box on the paper is its floor at 1:scale
        assert f"Scale 1:{page.scale} printed on {paper.upper()} at 100 %" in words
        ax = fig.axes[0]
        pos = ax.get_position()
        x0, x1, y0, y1 = page.region
        assert pos.width * w_mm == pytest.approx((x1 - x0) * 10 / page.scale, rel=1e-9)
        assert pos.height * h_mm == pytest.approx((y1 - y0) * 10 / page.scale, rel=1e-9)
        assert ax.get_xlim() == pytest.approx((x0, x1)) and ax.get_ylim() == pytest.approx((y0, y1))
        # the anchor is a tag of this page at its planned offset from the beacon
        m = re.search(r"Anchor: (T\d+), its centre (\d+(?:\.\d+)?) cm (east|west) and (\d+(?:\.\d+)?) cm "
                      r"(north|south)", words)
        assert m, words[-300:]
        tag = where[m[1]]
        assert tag in page.tags
        assert tag.x_cm == pytest.approx(float(m[2]) * (1 if m[3] == "east" else -1))
        assert tag.y_cm == pytest.approx(float(m[4]) * (1 if m[5] == "north" else -1))
        import matplotlib.pyplot as plt

        plt.close(fig)
    assert n == len(plan_pages(plan, paper))


@pytest.mark.slow
def test_the_pdf_pages_are_the_paper_and_the_plan_json_says_what_it_was_made_from(tmp_path):
    import hashlib
    import json

    plan = make_plan("powerlaw", 3)
    files = write_plan(plan, tmp_path, paper="letter")
    assert {f.name for f in files} == {"plan.csv", "plan.json", "plan.pdf", "tags.pdf"}
    pdf = (tmp_path / "plan.pdf").read_bytes()
    boxes = re.findall(rb"/MediaBox \[\s*0 0 ([\d.]+) ([\d.]+)\s*\]", pdf)
    assert len(boxes) == len(plan_pages(plan, "letter"))
    assert all((float(w), float(h)) == pytest.approx((612.0, 792.0), abs=0.5) for w, h in boxes)  # 8.5 × 11 in
    origin = json.loads((tmp_path / "plan.json").read_text())
    assert origin["distribution"]["name"] == "powerlaw" and origin["distribution"]["builtin"] is True
    assert origin["seed"] == 3 and origin["paper"] == "letter" and origin["tag_size_mm"] == 20.0
    assert origin["fence_cm"] == 500 and origin["floor"]["clear_cm"] == 62 and origin["tags"] == 256
    assert origin["plan_csv_sha256"] == hashlib.sha256((tmp_path / "plan.csv").read_bytes()).hexdigest()
    assert origin["generator"]["harvester_version"]
    assert sorted(i for g in origin["piles"] for i in g) == list(range(256))
