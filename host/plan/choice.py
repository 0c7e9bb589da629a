"""A trial's floor, chosen: the plan file it is given (with what made it), or the plan of a
distribution made from the trial's seed, for a distribution whose grid a field plan can hold.
`harvester trial`, `field plan` and the trial batches choose their floors here."""

from __future__ import annotations

import sys

from harvester_common.errors import UserError

from .layout import FENCED_CLEAR_CM, PLAN_RADIUS_CM, Plan, make_plan
from .origin import resolve_plan

MAX_PLAN_SIDE = 512  # cells (8 cm) a side of a plan's distribution: the fence spans 125, the standard arena


def check_distribution(distribution: str):
    """The distribution, if a field plan can hold its grid: placing piles works on the whole
    grid, and a 20000 × 20000 one took 3 GB and minutes for a floor of 125 × 125 cells."""
    from sim.worlds import get_distribution  # heavy (numba): sim.worlds compiles its generator

    dist = get_distribution(distribution)
    if max(dist.width, dist.height) > MAX_PLAN_SIDE:
        raise UserError(f"{dist.name}: a grid of {dist.width} × {dist.height} cells is larger than a field plan "
                        f"takes ({MAX_PLAN_SIDE} a side; the 5 m fence spans 125 cells of 8 cm)")
    return dist


def checked_plan(distribution: str, seed: int, **kwargs) -> Plan:
    """make_plan, for a distribution a field plan can hold (check_distribution)."""
    check_distribution(distribution)
    return make_plan(distribution, seed, **kwargs)


def plan_for(plan_path, distribution: str | None, seed: int, calibration: bool = False):
    """A trial's floor: the plan file (with what its plan.json says it was made from; --distribution
    is checked against it), or the distribution's plan made from the trial's seed."""
    if plan_path is not None:
        plan, _, notes = resolve_plan(plan_path, distribution)
        for note in notes:
            print(f"note: {note}", file=sys.stderr)
        return plan
    if calibration:
        # the calibration rounds' floor (their targets lie within the fence in any case), on which
        # its benchmark and known answers were drawn (layout.fenced_plan)
        return checked_plan(distribution or "clustered", seed, radius_cm=PLAN_RADIUS_CM, clear_cm=FENCED_CLEAR_CM)
    return checked_plan(distribution or "clustered", seed)
