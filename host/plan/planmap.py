"""plan.pdf: the map an operator lays a field plan's tags from, printed at 100 % on A4, Letter or A3.

Every page is drawn at a stated scale (1:N, from SCALES), and carries a scale bar of a round
length of floor to check the print with a ruler. The pages, portrait:

1. the overview: the whole floor — the 1 m grid, the robots' fence, the simulator's arena, the
   beacon's clearance, every tag — with each pile's number and each page of single tags as its
   rectangle;
2. a page for each pile of more than one tag, at the largest scale at which it fits: each tag's
   id on its 8 cm cell;
3. pages of single tags: the floor cut into squares (halved until a square's tags fit a page at
   1:MAX_SINGLES_SCALE or better, its table fits and its labels can be placed), each with every
   tag's id beside it and a table of every tag's offset from the beacon.

Each page has an anchor: one of its own tags (the one nearest the beacon) with its offset from
the beacon — `_anchor` checks that it is a tag of the page. Labels are placed in paper millimetres
(`place_labels`) so that no two text boxes overlap nor leave their map; the tests render the
pages and check every text box of every page.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harvester_common.errors import UserError

from .layout import CELL_CM, FENCE_CM, FLOOR_HALF_CM, Plan, PlanTag, plan_piles

# The scales a page may be drawn at (1:N); the largest at which its floor fits is taken.
SCALES = (1, 2, 5, 10, 20, 25, 40, 50, 75, 100, 150, 200, 250, 500)
MAX_SINGLES_SCALE = 50  # a page of single tags at 1:50 or larger (an 8 cm cell is 1.6 mm or more)
MARGIN_MM = 12.0  # printers leave 4–6 mm unprinted at each edge
HEADER_MM = 27.0
FOOTER_MM = 30.0
TICKS_MM = 11.0  # room for the tick labels left of and below a map
TABLE_ROW_MM = 3.3
TABLE_FONT = 6.5
LABEL_FONT = 6.5
FLOOR_MARGIN_CM = 30.0  # the overview shows this much beyond the arena
MAX_DEPTH = 6


def papers_mm() -> dict[str, tuple[float, float]]:
    from host.robot.tagsheet import PAPERS_MM  # heavy: the tag sheet's module loads OpenCV

    return PAPERS_MM


@dataclass
class Page:
    kind: str  # "overview", "pile" or "singles"
    tags: list[PlanTag]
    region: tuple[float, float, float, float]  # x0, x1, y0, y1 in cm from the beacon
    scale: int  # 1:scale
    anchor: PlanTag | None = None
    pile: int | None = None  # the pile's number (piles numbered largest first)
    labels: list = field(default_factory=list)  # placed labels (Label), for the singles pages
    square: tuple[float, float, float, float] | None = None  # a singles page's own square of the floor
    number: int = 0


@dataclass
class Label:
    text: str
    box: tuple[float, float, float, float]  # x0, y0, x1, y1 in paper mm from the map's lower left
    point: tuple[float, float]  # what it names, in the same mm
    leader: bool  # drawn away from its point: a line joins them


# ----------------------------------------------------------------------------- geometry on paper

class Layout:
    """The page's boxes in mm (from the lower left of the paper)."""

    def __init__(self, paper: str, table_mm: float = 0.0):
        self.paper = paper
        self.w, self.h = papers_mm()[paper]
        self.left = MARGIN_MM + TICKS_MM
        self.right = self.w - MARGIN_MM
        self.top = self.h - MARGIN_MM - HEADER_MM
        self.bottom = MARGIN_MM + FOOTER_MM + TICKS_MM + table_mm
        self.map_w = self.right - self.left
        self.map_h = self.top - self.bottom


def fitting_scale(width_cm: float, height_cm: float, box_w_mm: float, box_h_mm: float) -> int | None:
    """The largest scale of SCALES at which width × height cm of floor fit box_w × box_h mm."""
    for n in SCALES:
        if width_cm * 10.0 / n <= box_w_mm and height_cm * 10.0 / n <= box_h_mm:
            return n
    return None


_SIZES: dict = {}


def text_size_mm(text: str, fontsize: float, family: str = "sans-serif",
                 weight: str = "normal") -> tuple[float, float]:
    """A text's width and height on paper, as matplotlib renders it."""
    key = (text, fontsize, family, weight)
    if key not in _SIZES:
        from matplotlib.backends.backend_agg import FigureCanvasAgg  # heavy: matplotlib, when a map is drawn
        from matplotlib.figure import Figure  # heavy: matplotlib, when a map is drawn

        if "renderer" not in _SIZES:
            fig = Figure(dpi=100)
            _SIZES["renderer"] = (fig, FigureCanvasAgg(fig).get_renderer())
        fig, renderer = _SIZES["renderer"]
        t = fig.text(0, 0, text, fontsize=fontsize, family=family, weight=weight)
        bb = t.get_window_extent(renderer)
        t.remove()
        _SIZES[key] = (bb.width / fig.dpi * 25.4, bb.height / fig.dpi * 25.4)
    return _SIZES[key]


def _overlaps(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _inside(a, frame) -> bool:
    return a[0] >= frame[0] and a[1] >= frame[1] and a[2] <= frame[2] and a[3] <= frame[3]


DIRECTIONS = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1))


def place_labels(items, obstacles, frame, fontsize: float = LABEL_FONT, rings: int = 6,
                 gap_mm: float = 0.6) -> list[Label] | None:
    """Labels for items [(text, (x mm, y mm), half-size of its mark mm)], none overlapping another
    label or an obstacle box, each within frame (x0, y0, x1, y1): tried beside its point in 8
    directions, then farther out (joined by a leader line). None when one cannot be placed."""
    placed: list[Label] = []
    boxes = list(obstacles)
    pad = 0.3  # clear space round a text box
    for text, (px, py), half in items:
        w, h = text_size_mm(text, fontsize)
        done = None
        for ring in range(rings):
            d = half + gap_mm + ring * max(2.0, h)
            for dx, dy in DIRECTIONS:
                cx = px + dx * (d + w / 2) if dx else px
                cy = py + dy * (d + h / 2) if dy else py
                box = (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
                padded = (box[0] - pad, box[1] - pad, box[2] + pad, box[3] + pad)
                if _inside(box, frame) and not any(_overlaps(padded, b) for b in boxes):
                    done = Label(text, box, (px, py), ring > 0)
                    break
            if done:
                break
        if done is None:
            return None
        placed.append(done)
        boxes.append(done.box)
    return placed


# ----------------------------------------------------------------------------- the pages

def _anchor(tags: list[PlanTag]) -> PlanTag:
    """The page's anchor: its tag nearest the beacon (ties: west, then south)."""
    return min(tags, key=lambda t: (round(t.distance_cm, 6), t.x_cm, t.y_cm))


def check_anchor(plan: Plan, page: Page) -> PlanTag:
    """The anchor a page states is a tag of the plan, at the offset stated, and on that page (not
    a corner or a centre where no tag lies): raised otherwise, before anything is printed."""
    a = page.anchor
    where = plan.by_tag().get(a.tag) if a is not None else None
    if where is None or (where.x_cm, where.y_cm) != (a.x_cm, a.y_cm) or all(t.tag != a.tag for t in page.tags):
        raise AssertionError(f"page {page.number}: its anchor {getattr(a, 'tag', None)} is not a tag of the page")
    return a


def _pile_region(pile: list[PlanTag]) -> tuple[float, float, float, float]:
    xs = [t.x_cm for t in pile]
    ys = [t.y_cm for t in pile]
    pad = CELL_CM * 1.5
    return (min(xs) - pad, max(xs) + pad, min(ys) - pad, max(ys) + pad)


def _square_mm(page_scale: int, region, layout: Layout):
    """The map's box on paper (x0, y0, x1, y1 mm), its floor exactly at 1:scale, top-centred."""
    x0, x1, y0, y1 = region
    w = (x1 - x0) * 10.0 / page_scale
    h = (y1 - y0) * 10.0 / page_scale
    left = layout.left + (layout.map_w - w) / 2
    return (left, layout.top - h, left + w, layout.top)


def _to_mm(box, region, scale: int, x_cm: float, y_cm: float) -> tuple[float, float]:
    return (box[0] + (x_cm - region[0]) * 10.0 / scale, box[1] + (y_cm - region[2]) * 10.0 / scale)


def _table_row(tag: str, x: str, y: str) -> str:
    return f"{tag:<6}{x:>7}{y:>7}"


def _table_rows(layout: Layout, n: int) -> tuple[int, int]:
    """(columns, rows) of a table of n tags under a map (one more row for its heading)."""
    col_w = text_size_mm(_table_row("T00000", "-000.0", "-000.0"), TABLE_FONT, "monospace")[0] + 5.0
    cols = max(1, int(layout.map_w // col_w))
    return cols, max(1, math.ceil(n / cols))


SINGLES_TABLE_MM = 70.0  # the table's room on a page of single tags
SINGLES_PAD_CM = 16.0  # a page of single tags shows this much of the floor round its square


def _singles_labels(tags, others, region, scale, layout) -> list[Label] | None:
    box = _square_mm(scale, region, layout)
    frame = (0.0, 0.0, box[2] - box[0], box[3] - box[1])
    half = max(0.9, CELL_CM * 10.0 / scale / 2)
    obstacles = []
    anchor = _anchor(tags)
    for t in list(tags) + list(others):
        x, y = _to_mm((0, 0), region, scale, t.x_cm, t.y_cm)
        r = 2 * half if t is anchor else half  # the anchor's mark is boxed
        obstacles.append((x - r, y - r, x + r, y + r))
    items = [(t.tag, _to_mm((0, 0), region, scale, t.x_cm, t.y_cm), 2 * half if t is anchor else half)
             for t in tags]
    return place_labels(items, obstacles, frame)


def _singles_pages(singles: list[PlanTag], others: list[PlanTag], layout: Layout) -> list[Page]:
    """The floor's quadtree: a square is a page when its single tags fit (scale, table, labels)."""
    pages = []
    half = FLOOR_HALF_CM + CELL_CM / 2

    def visit(x0, x1, y0, y1, depth):
        inside = [t for t in singles if x0 <= t.x_cm < x1 and y0 <= t.y_cm < y1]
        if not inside:
            return
        region = (x0 - SINGLES_PAD_CM, x1 + SINGLES_PAD_CM, y0 - SINGLES_PAD_CM, y1 + SINGLES_PAD_CM)
        scale = fitting_scale(region[1] - region[0], region[3] - region[2], layout.map_w, layout.map_h)
        cols, rows = _table_rows(layout, len(inside))
        fits = (scale is not None and scale <= MAX_SINGLES_SCALE
                and (rows + 1) * TABLE_ROW_MM + 8.0 <= SINGLES_TABLE_MM - TICKS_MM)
        labels = None
        if fits:
            near = [t for t in singles + others if t not in inside and region[0] <= t.x_cm <= region[1]
                    and region[2] <= t.y_cm <= region[3]]
            labels = _singles_labels(inside, near, region, scale, layout)
        if labels is not None or depth >= MAX_DEPTH:
            if labels is None:
                raise RuntimeError(f"the single tags round ({x0:g}, {y0:g}) cm cannot be labelled apart")
            pages.append(Page("singles", sorted(inside, key=lambda t: t.tag), region, scale,
                              _anchor(inside), labels=labels, square=(x0, x1, y0, y1)))
            return
        mx, my = (x0 + x1) / 2, (y0 + y1) / 2
        for a, b, c, d in ((x0, mx, my, y1), (mx, x1, my, y1), (x0, mx, y0, my), (mx, x1, y0, my)):
            visit(a, b, c, d, depth + 1)  # north-west, north-east, south-west, south-east

    visit(-half, half, -half, half, 0)
    return pages


def plan_pages(plan: Plan, paper: str = "a4") -> list[Page]:
    """The pages of plan.pdf, numbered: the overview, a page per pile, the pages of single tags."""
    if paper not in papers_mm():

        raise UserError(f"--paper {paper!r}: choose from {', '.join(papers_mm())}")
    piles = plan_piles(plan)
    groups = [p for p in piles if len(p) > 1]
    singles = [p[0] for p in piles if len(p) == 1]
    layout = Layout(paper)
    m = FLOOR_HALF_CM + FLOOR_MARGIN_CM
    pages = [Page("overview", list(plan.tags), (-m, m, -m, m), fitting_scale(2 * m, 2 * m, layout.map_w,
                                                                              layout.map_h - 12.0),
                  _anchor(plan.tags))]
    for k, pile in enumerate(groups):
        region = _pile_region(pile)
        scale = fitting_scale(region[1] - region[0], region[3] - region[2], layout.map_w, layout.map_h)
        pages.append(Page("pile", pile, region, scale, _anchor(pile), pile=k + 1))
    others = [t for p in groups for t in p]
    pages += _singles_pages(singles, others, Layout(paper, SINGLES_TABLE_MM))
    for i, page in enumerate(pages):
        page.number = i + 1
    covered = sorted(t.tag for p in pages[1:] for t in p.tags)
    if covered != sorted(t.tag for t in plan.tags):  # every tag on exactly one page after the overview
        raise AssertionError("plan.pdf's pages do not hold every tag exactly once")
    return pages


# ----------------------------------------------------------------------------- drawing

def _offset_words(t: PlanTag) -> str:
    ew = f"{abs(t.x_cm):g} cm {'east' if t.x_cm >= 0 else 'west'}"
    ns = f"{abs(t.y_cm):g} cm {'north' if t.y_cm >= 0 else 'south'}"
    return f"{ew} and {ns}"


def _bar_cm(scale: int) -> float:
    """A round length of floor whose bar on paper is 20–80 mm long."""
    for cm in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000):
        if 20.0 <= cm * 10.0 / scale <= 80.0:
            return float(cm)
    return 100.0


def _length_words(cm: float) -> str:
    return f"{cm / 100:g} m" if cm >= 100 else f"{cm:g} cm"


def _figure(layout: Layout):
    from matplotlib.figure import Figure  # heavy: matplotlib, when a map is drawn

    return Figure(figsize=(layout.w / 25.4, layout.h / 25.4))


def _mm_text(fig, layout: Layout, x_mm: float, y_mm: float, text: str, **kw):
    return fig.text(x_mm / layout.w, y_mm / layout.h, text, **kw)


def _axes(fig, layout: Layout, box, region):
    ax = fig.add_axes([box[0] / layout.w, box[1] / layout.h, (box[2] - box[0]) / layout.w,
                       (box[3] - box[1]) / layout.h])
    ax.set_xlim(region[0], region[1])
    ax.set_ylim(region[2], region[3])
    ax.set_aspect("auto")  # the box already has the floor's proportions at the page's scale
    ax.tick_params(labelsize=6, length=2)
    return ax


def _ticks(ax, region, scale: int, unit_cm: float, label) -> None:
    """Ticks every whole multiple of unit_cm (a cell or a metre), far enough apart to read."""
    step = unit_cm
    while step * 10.0 / scale < 12.0:
        step += unit_cm
    for axis, lo, hi in ((ax.xaxis, region[0], region[1]), (ax.yaxis, region[2], region[3])):
        ticks = np.arange(math.ceil(lo / step) * step, hi + 1e-9, step)
        axis.set_ticks(ticks)
        axis.set_ticklabels([label(v) for v in ticks])


def wrap(text: str, fontsize: float, width_mm: float, **kw) -> list[str]:
    """text in lines no wider than width_mm, as rendered."""
    lines, line = [], ""
    for word in text.split():
        trial = f"{line} {word}".strip()
        if line and text_size_mm(trial, fontsize, **kw)[0] > width_mm:
            lines.append(line)
            line = word
        else:
            line = trial
    return lines + ([line] if line else [])


def _header_footer(fig, layout: Layout, page: Page, total: int, title: str, lines: list[str], plan: Plan) -> None:
    top = layout.h - MARGIN_MM
    width = layout.w - 2 * MARGIN_MM
    _mm_text(fig, layout, MARGIN_MM, top - 5, title, fontsize=11, weight="bold", va="baseline")
    rows = [row for line in lines for row in wrap(line, 7.5, width)]
    if len(rows) > 4:  # the header holds four lines below its title
        raise AssertionError(f"page {page.number}: its header runs to {len(rows)} lines")
    for i, row in enumerate(rows):
        _mm_text(fig, layout, MARGIN_MM, top - 11 - 4.0 * i, row, fontsize=7.5, va="baseline")
    bar = _bar_cm(page.scale)
    bar_mm = bar * 10.0 / page.scale
    y = MARGIN_MM + FOOTER_MM - 6
    _mm_text(fig, layout, MARGIN_MM, y, f"Scale 1:{page.scale} printed on {layout.paper.upper()} at 100 % "
             f"(actual size, not \"fit to page\"): the bar is {_length_words(bar)} of floor, "
             f"{bar_mm:.1f} mm on paper.", fontsize=7.5, va="baseline")
    from matplotlib.lines import Line2D  # heavy: matplotlib, when a map is drawn
    from matplotlib.patches import Rectangle  # heavy: matplotlib, when a map is drawn

    y_bar = y - 7
    fig.add_artist(Rectangle((MARGIN_MM / layout.w, y_bar / layout.h), bar_mm / layout.w, 1.6 / layout.h,
                             transform=fig.transFigure, color="k"))
    for x in (MARGIN_MM, MARGIN_MM + bar_mm):
        fig.add_artist(Line2D([x / layout.w] * 2, [(y_bar - 1.2) / layout.h, (y_bar + 2.8) / layout.h],
                              transform=fig.transFigure, color="k", lw=0.8))
    _mm_text(fig, layout, MARGIN_MM + bar_mm + 3, y_bar, _length_words(bar), fontsize=7.5, va="bottom")
    a = check_anchor(plan, page)
    anchor = wrap(f"Anchor: {a.tag}, its centre {_offset_words(a)} of the beacon's centre. Measure it first, "
                  "with a tape from the beacon.", 7.5, width, weight="bold")
    for i, row in enumerate(anchor[:2]):
        _mm_text(fig, layout, MARGIN_MM, y_bar - 7 - 4.0 * i, row, fontsize=7.5, va="baseline", weight="bold")
    source = f"{plan.distribution}" + ("" if plan.seed is None else f", seed {plan.seed}")
    _mm_text(fig, layout, MARGIN_MM, MARGIN_MM, f"harvester field plan: {source}; page {page.number} of {total}",
             fontsize=6.5, va="baseline", color="0.3")


def _draw_overview(plan: Plan, page: Page, pages: list[Page], layout: Layout):
    from matplotlib.patches import Circle, Rectangle  # heavy: matplotlib, when a map is drawn

    fig = _figure(layout)
    box = _square_mm(page.scale, page.region, layout)
    ax = _axes(fig, layout, box, page.region)
    _ticks(ax, page.region, page.scale, 100.0, lambda v: f"{v / 100:g}")
    ax.grid(True, color="0.8", linewidth=0.5)
    ax.set_axisbelow(True)
    ax.add_patch(Circle((0, 0), FENCE_CM, fill=False, ls="--", color="tab:red", lw=1.0))
    if plan.radius_cm is None:
        h = FLOOR_HALF_CM
        ax.add_patch(Rectangle((-h, -h), 2 * h, 2 * h, fill=False, ls=":", color="0.3", lw=0.8))
    if plan.clear_cm is not None:
        ax.add_patch(Circle((0, 0), plan.clear_cm, fill=False, ls=":", color="tab:orange", lw=0.8))
    ax.add_patch(Circle((0, 0), 8.9, color="gold", ec="k", lw=0.5, zorder=3))
    near = [t for t in plan.tags if t.distance_cm <= FENCE_CM]
    far = [t for t in plan.tags if t.distance_cm > FENCE_CM]
    mark = max(1.2, CELL_CM * 10.0 / page.scale)  # a tag's mark, mm
    ax.scatter([t.x_cm for t in near], [t.y_cm for t in near], s=(mark * 72 / 25.4) ** 2, marker="s", color="k",
               lw=0, zorder=4)
    if far:
        ax.scatter([t.x_cm for t in far], [t.y_cm for t in far], s=(mark * 72 / 25.4) ** 2, marker="s",
                   color="tab:red", lw=0, zorder=4)
    # the labels: each pile's number, each page of single tags' rectangle and number
    w = box[2] - box[0]
    h = box[3] - box[1]
    obstacles = []
    for t in plan.tags:
        x, y = _to_mm((0, 0), page.region, page.scale, t.x_cm, t.y_cm)
        obstacles.append((x - mark / 2, y - mark / 2, x + mark / 2, y + mark / 2))
    bx, by = _to_mm((0, 0), page.region, page.scale, 0, 0)
    r_b = 8.9 * 10.0 / page.scale
    obstacles.append((bx - r_b, by - r_b, bx + r_b, by + r_b))
    items = []
    for p in pages:
        if p.kind == "pile":
            xs = [t.x_cm for t in p.tags]
            ys = [t.y_cm for t in p.tags]
            c = _to_mm((0, 0), page.region, page.scale, (min(xs) + max(xs)) / 2, (min(ys) + max(ys)) / 2)
            half = max(max(xs) - min(xs), max(ys) - min(ys)) * 10.0 / page.scale / 2 + mark / 2
            items.append((f"P{p.pile}", c, half))
        elif p.kind == "singles":
            x0, x1, y0, y1 = p.square
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls="-", color="tab:blue", lw=0.6,
                                   alpha=0.7, zorder=2))
            corner = _to_mm((0, 0), page.region, page.scale, x0, y1)
            cw, ch = text_size_mm(f"p. {p.number}", LABEL_FONT)
            items.append((f"p. {p.number}", (corner[0] + cw / 2 + 1.0, corner[1] - ch / 2 - 1.0), 0.0))
    labels = place_labels(items, obstacles, (0.0, 0.0, w, h), rings=10) or []
    _draw_labels(ax, labels, page.region, page.scale, colour=lambda text: "tab:blue" if text.startswith("p.")
                 else "k")
    n_piles = sum(p.kind == "pile" for p in pages)
    singles = sum(len(p.tags) for p in pages if p.kind == "singles")
    lines = [f"{plan.distribution}: {len(plan)} tags, in {n_piles} piles of more than one tag (P1 … P{n_piles}, "
             f"pages 2–{n_piles + 1}) and {singles} single tags (pages {n_piles + 2}–{len(pages)}: the blue squares)",
             f"{plan.floor_words()}; the beacon (gold) at (0, 0); x east, y north, in metres; a 1 m grid",
             f"red dashes: the robots' {FENCE_CM / 100:g} m fence; in red the {plan.beyond()} tags beyond it (the "
             "robots do not go there); grey dots: the simulator's 10 m arena; orange dots: the floor kept clear"]
    _header_footer(fig, layout, page, len(pages), "Field plan: the whole floor", lines, plan)
    return fig


def _draw_labels(ax, labels: list[Label], region, scale: int, colour=lambda text: "k",
                 fontsize: float = LABEL_FONT) -> None:
    def cm(x_mm, y_mm):
        return region[0] + x_mm * scale / 10.0, region[2] + y_mm * scale / 10.0

    for lab in labels:
        cx, cy = cm((lab.box[0] + lab.box[2]) / 2, (lab.box[1] + lab.box[3]) / 2)
        ax.text(cx, cy, lab.text, ha="center", va="center", fontsize=fontsize, color=colour(lab.text), zorder=6)
        if lab.leader:
            # from the point to the box's nearest edge
            px, py = lab.point
            ex = min(max(px, lab.box[0]), lab.box[2])
            ey = min(max(py, lab.box[1]), lab.box[3])
            (x0, y0), (x1, y1) = cm(px, py), cm(ex, ey)
            ax.plot([x0, x1], [y0, y1], color="0.45", lw=0.4, zorder=5)


def _cell_font(scale: int, longest: str) -> float:
    """The largest font (≤ 10 pt) whose id fits 85 % of a cell at this scale."""
    cell_mm = CELL_CM * 10.0 / scale
    w, h = text_size_mm(longest, 10.0)
    return min(10.0, 10.0 * 0.85 * cell_mm / max(w, h * 1.4))


def _draw_pile(plan: Plan, page: Page, pages: list[Page], layout: Layout):
    from matplotlib.patches import Rectangle  # heavy: matplotlib, when a map is drawn

    fig = _figure(layout)
    box = _square_mm(page.scale, page.region, layout)
    ax = _axes(fig, layout, box, page.region)
    _ticks(ax, page.region, page.scale, CELL_CM, lambda v: f"{v:g}")
    mine = {t.tag for t in page.tags}
    x0, x1, y0, y1 = page.region
    for t in plan.tags:
        if t.tag not in mine and x0 <= t.x_cm <= x1 and y0 <= t.y_cm <= y1:  # another page's tag nearby
            ax.add_patch(Rectangle((t.x_cm - CELL_CM / 2, t.y_cm - CELL_CM / 2), CELL_CM, CELL_CM, fill=True,
                                   color="0.88", lw=0))
    font = _cell_font(page.scale, max((t.tag for t in page.tags), key=len))
    for t in page.tags:
        anchor = t is page.anchor
        ax.add_patch(Rectangle((t.x_cm - CELL_CM / 2, t.y_cm - CELL_CM / 2), CELL_CM, CELL_CM, fill=False,
                               lw=1.6 if anchor else 0.5, color="k" if anchor else "0.55"))
        ax.text(t.x_cm, t.y_cm, t.tag, ha="center", va="center", fontsize=font,
                weight="bold" if anchor else "normal")
    ax.set_xlabel("")
    bearing = (math.degrees(math.atan2(-page.anchor.x_cm, -page.anchor.y_cm)) + 360) % 360
    a = page.anchor
    lines = [f"{len(page.tags)} tags, {page.tags[0].tag}–{page.tags[-1].tag}, one at the centre of each 8 cm cell "
             f"as drawn; the anchor {a.tag} in bold",
             f"x east, y north: cm from the beacon, which lies {a.distance_cm / 100:.2f} m from the anchor, "
             f"bearing {bearing:.0f}° (clockwise from north); grey: tags on other pages",
             f"overview: page 1 (P{page.pile})"]
    title = f"Pile {page.pile} of {sum(p.kind == 'pile' for p in pages)} (page {page.number})"
    _header_footer(fig, layout, page, len(pages), title, lines, plan)
    return fig


def _draw_singles(plan: Plan, page: Page, pages: list[Page], layout: Layout):
    from matplotlib.patches import Circle, Rectangle  # heavy: matplotlib, when a map is drawn

    fig = _figure(layout)
    box = _square_mm(page.scale, page.region, layout)
    ax = _axes(fig, layout, box, page.region)
    _ticks(ax, page.region, page.scale, 50.0, lambda v: f"{v / 100:g}")
    ax.grid(True, color="0.85", linewidth=0.4)
    ax.set_axisbelow(True)
    x0, x1, y0, y1 = page.region
    mine = {t.tag for t in page.tags}
    half = max(0.9, CELL_CM * 10.0 / page.scale / 2) * page.scale / 10.0  # a mark's half side, cm
    for t in plan.tags:
        if t.tag not in mine and x0 <= t.x_cm <= x1 and y0 <= t.y_cm <= y1:
            ax.add_patch(Rectangle((t.x_cm - half, t.y_cm - half), 2 * half, 2 * half, color="0.75", lw=0))
    for t in page.tags:
        anchor = t is page.anchor
        ax.add_patch(Rectangle((t.x_cm - half, t.y_cm - half), 2 * half, 2 * half,
                               color="tab:red" if t.distance_cm > FENCE_CM else "k", lw=0, zorder=4))
        if anchor:
            ax.add_patch(Rectangle((t.x_cm - 2 * half, t.y_cm - 2 * half), 4 * half, 4 * half, fill=False,
                                   color="k", lw=1.0, zorder=4))
    if x0 <= 0 < x1 and y0 <= 0 < y1:
        ax.add_patch(Circle((0, 0), 8.9, color="gold", ec="k", lw=0.5, zorder=3))
    ax.add_patch(Circle((0, 0), FENCE_CM, fill=False, ls="--", color="tab:red", lw=0.8))
    _draw_labels(ax, page.labels, page.region, page.scale)
    # the table: every tag's offset from the beacon
    cols, rows = _table_rows(layout, len(page.tags))
    col_w = layout.map_w / cols
    top = box[1] - TICKS_MM - 2
    _mm_text(fig, layout, MARGIN_MM, top, "Each tag's centre from the beacon's, in cm: x east, y north "
             "(negative: west, south).", fontsize=7.5, va="top")
    top -= 5.0
    for c in range(min(cols, math.ceil(len(page.tags) / rows))):
        _mm_text(fig, layout, layout.left + c * col_w, top, _table_row("tag", "x", "y"), fontsize=TABLE_FONT,
                 family="monospace", va="top", weight="bold")
    for k, t in enumerate(page.tags):
        c, r = divmod(k, rows)
        _mm_text(fig, layout, layout.left + c * col_w, top - TABLE_ROW_MM * (r + 1),
                 _table_row(t.tag, f"{t.x_cm:g}", f"{t.y_cm:g}"), fontsize=TABLE_FONT, family="monospace",
                 va="top", weight="bold" if t is page.anchor else "normal")
    n = sum(p.kind == "singles" for p in pages)
    k = sum(p.kind == "singles" and p.number <= page.number for p in pages)
    s0, s1, s2, s3 = page.square
    lines = [f"{len(page.tags)} single tags in x {s0 / 100:g} … {s1 / 100:g} m, y {s2 / 100:g} … {s3 / 100:g} m "
             f"(the blue square p. {page.number} on page 1); each id beside its tag",
             "x east, y north, in metres from the beacon; the anchor boxed and in bold in the table; grey: tags of "
             "piles (their own pages)",
             "red: beyond the robots' fence (red dashes)" if any(t.distance_cm > FENCE_CM for t in page.tags)
             else "lay each tag by its offset in the table, its id as printed on it"]
    _header_footer(fig, layout, page, len(pages), f"Single tags {k} of {n} (page {page.number})", lines, plan)
    return fig


def page_figures(plan: Plan, paper: str = "a4"):
    """(page, its matplotlib Figure) for every page of plan.pdf, in order."""
    pages = plan_pages(plan, paper)
    draw = {"overview": _draw_overview, "pile": _draw_pile, "singles": _draw_singles}
    for page in pages:
        layout = Layout(paper, SINGLES_TABLE_MM if page.kind == "singles" else 0.0)
        yield page, draw[page.kind](plan, page, pages, layout)


def draw_plan(plan: Plan, path: Path, paper: str = "a4") -> Path:
    """plan.pdf (every page), or a .png of the overview; written atomically."""
    import matplotlib  # heavy: matplotlib, when a map is drawn

    matplotlib.use("Agg")
    from matplotlib.backends.backend_pdf import PdfPages  # heavy: matplotlib, when a map is drawn

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    if path.suffix.lower() == ".pdf":
        with PdfPages(tmp) as pdf:
            for _, fig in page_figures(plan, paper):
                pdf.savefig(fig)
    else:
        _, fig = next(page_figures(plan, paper))
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=100)
    tmp.replace(path)
    return path
