"""A plan's folder, written whole: plan.csv, plan.json beside it, the map and the tag sheet."""

from __future__ import annotations

from pathlib import Path

from harvester_common.errors import UserError
from harvester_common.storage import write_text_atomic

from .layout import Plan
from .origin import write_plan_json
from .planmap import draw_plan


def write_plan(plan: Plan, out: Path, pdfs: bool = True, paper: str = "a4") -> list[Path]:
    """plan.csv, and beside it plan.json (what it was made from: host.plan.origin), the map
    (plan.pdf) and the tag sheet (tags.pdf) on `paper`; each written atomically."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{out}: cannot make the plan's folder ({exc.strerror or exc})") from None
    text = plan.csv_text()
    written = [out / "plan.csv"]
    write_text_atomic(written[0], text)
    written.append(write_plan_json(plan, text, out / "plan.json", paper if pdfs else None))
    if pdfs:
        from host.robot.tagsheet import write_sheet  # heavy: OpenCV and Pillow, for the PDFs only

        written.append(draw_plan(plan, out / "plan.pdf", paper))
        written += write_sheet(out / "tags.pdf", [t.tag_id for t in plan.tags], paper=paper)
    return written
