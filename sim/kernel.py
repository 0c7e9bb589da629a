"""One simulated hour of a CPFA swarm (spec §1–§3), compiled with numba.

The simulation is event-driven per robot: a robot is only touched at the tick when something
happens to it (it arrives at a cell, finishes a survey, reaches the nest), and straight-line
travel jumps to its end. Robots are visited tick by tick in id order, so the world (resources,
the shared pheromone list) is seen consistently and a seed gives the same hour every time.
The cost therefore grows with the robots' actions, never with the grid's area per tick.

The CPFA's decisions are sim.decisions' rules, compiled into this kernel.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from harvester_common.trace import (TR_DEPART, TR_FIND, TR_NEST, TR_PHEROMONE,  # noqa: F401
                                     TR_SEARCH_START, TR_STEP, TRACE_COLUMNS)

from harvester_common.units import TICKS_PER_HOUR  # noqa: F401 (kernel.TICKS_PER_HOUR: the engine's default)

from . import rng
from .field_effects import (FOOT_DIRS, FOOT_STRIDE, FX_AVOID, FX_CONGESTION, FX_DEPART, FX_FIX, FX_FOOT, FX_FOOTPRINT,
                            FX_LOCALISATION, FX_MOTION, FX_NEST, FX_NEST_STOP, FX_OUTSIDE_RATE, FX_STEP_BASE,
                            FX_SEARCH, FX_SEARCH_CALIBRATED, FX_SEARCH_CELL, FX_SEARCH_READS, FX_STEP_PER_RAD,
                            FX_SURVEY, FX_TRAVEL, FX_ZONE, FX_ZONE_RATE, N_FX)
from .decisions import (GO_PHEROMONE, GO_SITE_FIDELITY, bound_turn, informed_sigma,
                        lays_pheromone, nest_decision, pheromone_lifetime, pheromone_strength,
                        turning_ticks, weighted_choice)
from .worlds import place_resources

SURVEY_TICKS = 9
MAX_REDRAWS = 1000  # redraws of a search heading (at the edge or the fence) before it heads for the nest
MIN_FENCE = 1.5  # cells: every neighbour of the nest lies within a fence at least this wide

# What happens to a robot at its next event tick.
EV_FIRST_TRIP = 0
EV_BEGIN_SEARCH = 1
EV_ARRIVE_CELL = 2
EV_SURVEY_DONE = 3
EV_AT_NEST = 4

# Indices of the behaviour switches (flags array).
FLAG_SITE_FIDELITY = 0
FLAG_PHEROMONES = 1
FLAG_FIDELITY_DRAW_WITHOUT_FIND = 2
FLAG_WRAP_TURN = 3  # a reading: wrap the turn N(0, σ) into [−π, π) instead of clipping it
N_FLAGS = 4

# Indices of the error model's numbers (err array, ErrorModel.as_array()): each σ is
# max(0, slope·d + offset) cells at d cells from the nest, per axis (spec §3).
ERR_LOC_SLOPE_X = 0  # localisation: where a find is recorded
ERR_LOC_OFFSET_X = 1
ERR_LOC_SLOPE_Y = 2
ERR_LOC_OFFSET_Y = 3
ERR_TRAVEL_SLOPE_X = 4  # travel: the cell reached going to a remembered or pheromone location
ERR_TRAVEL_OFFSET_X = 5
ERR_TRAVEL_SLOPE_Y = 6
ERR_TRAVEL_OFFSET_Y = 7
ERR_RESOURCE_DETECTION = 8  # p that a searching robot on a resource cell sees it
ERR_NEIGHBOUR_DETECTION = 9  # p that the survey after a find sees a neighbouring resource
N_ERR = 10

# Indices of the per-run counters (stats array).
ST_COLLECTED = 0
ST_FINDS = 1
ST_TRIPS = 2
ST_PHEROMONES_LAID = 3
ST_SITE_FIDELITY_TRIPS = 4
ST_PHEROMONE_TRIPS = 5
ST_UNINFORMED_TRIPS = 6
ST_SEARCH_STEPS = 7
ST_GIVE_UPS = 8
ST_RESOURCE_VISITS = 9  # search steps that ended on a resource cell (detected or not)
N_STATS = 10
# their names, in column order, for records and CSV files
STAT_NAMES = ("collected", "finds", "trips", "pheromones_laid", "site_fidelity_trips",
              "pheromone_trips", "uninformed_trips", "search_steps", "give_ups", "resource_visits")

# Dispersal counters (claim 3: how far from the nest a swarm searches and finds), kept only when
# the stats array has room for them (N_STATS_DISPERSAL slots), so every existing caller's
# N_STATS-long array, and with it every record, stays as it was. Distances are Euclidean, from
# the nest, in thousandths of a cell (rounded per event), so the counters stay integers.
ST_SEARCH_STARTS = 10  # searches begun (after uninformed or informed travel)
ST_SEARCH_DISTANCE = 11  # sum over searches begun of the start cell's distance
ST_FIND_DISTANCE = 12  # sum over finds (ST_FINDS of them) of the find cell's distance
N_STATS_DISPERSAL = 13
DISPERSAL_NAMES = ("search_starts", "search_distance_sum", "find_distance_sum")
DISTANCE_SCALE = 1000  # counter units per cell

# The 8 neighbours in heading order: octant k points at angle k·π/4.
DX = np.array([1, 1, 0, -1, -1, -1, 0, 1], dtype=np.int64)
DY = np.array([0, 1, 1, 1, 0, -1, -1, -1], dtype=np.int64)
QUARTER_PI = math.pi / 4.0
TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def _octant(h):
    """The neighbour nearest heading h ∈ [0, 2π)."""
    o = int(h / QUARTER_PI + 0.5)
    return 0 if o >= 8 else o


@njit(cache=True, inline="always")
def _clip(v, hi):
    if v < 0:
        return 0
    if v > hi:
        return hi
    return v


@njit(cache=True, inline="always")
def _sigma(slope, offset, d):
    return max(0.0, slope * d + offset)


@njit(cache=True, inline="always")
def _chebyshev(x0, y0, x1, y1):
    return max(abs(x1 - x0), abs(y1 - y0))


@njit(cache=True, inline="always")
def _within(x, y, cx, cy, radius_sq):
    dx = x - cx
    dy = y - cy
    return dx * dx + dy * dy <= radius_sq


@njit(cache=True)
def to_fence(x, y, cx, cy, fence):
    """(x, y) if it lies within the fence (radius `fence` cells round (cx, cy)), else the cell where
    the line from (cx, cy) to it meets the fence, rounded towards (cx, cy) so that it lies within."""
    dx = x - cx
    dy = y - cy
    d = math.hypot(dx, dy)
    if d <= fence:
        return x, y
    s = fence / d
    return cx + int(dx * s), cy + int(dy * s)  # int() truncates towards zero: towards the nest


@njit(cache=True)
def _redraw_heading(x, y, width, height, nest_x, nest_y, fenced, fence_sq, state):
    """A search heading drawn again at random until its step stays on the grid (spec §1) and,
    with a fence, within it: (heading, octant). From any cell within the fence the nestward step
    is such a step, so the bound (after which it heads for the nest, as the field's controller
    does after 20 draws) is a guard, not a rule: at the grid's corner 5 of 8 headings leave it,
    and 1000 draws all doing so has probability (5/8)^1000."""
    for _ in range(MAX_REDRAWS):
        h = rng.uniform(state) * TWO_PI
        o = _octant(h)
        nx = x + DX[o]
        ny = y + DY[o]
        if 0 <= nx < width and 0 <= ny < height and (not fenced or _within(nx, ny, nest_x, nest_y, fence_sq)):
            return h, o
    h = math.atan2(nest_y - y, nest_x - x) % TWO_PI
    return h, _octant(h)


@njit(cache=True)
def _edge_point(cx, cy, h, width, height):
    """Where a ray from (cx, cy) with heading h meets the grid's edge."""
    dx = math.cos(h)
    dy = math.sin(h)
    s = 1e18
    if dx > 1e-12:
        s = min(s, (width - 1 - cx) / dx)
    elif dx < -1e-12:
        s = min(s, -cx / dx)
    if dy > 1e-12:
        s = min(s, (height - 1 - cy) / dy)
    elif dy < -1e-12:
        s = min(s, -cy / dy)
    return (_clip(int(round(cx + s * dx)), width - 1), _clip(int(round(cy + s * dy)), height - 1))


@njit(cache=True)
def perturb(x, y, d, slope_x, offset_x, slope_y, offset_y, width, height, state):
    """(x, y) displaced by N(0, σ(d)) on each axis, rounded and clipped to the grid (spec §3)."""
    px = _clip(int(round(x + rng.normal(state, _sigma(slope_x, offset_x, d)))), width - 1)
    py = _clip(int(round(y + rng.normal(state, _sigma(slope_y, offset_y, d)))), height - 1)
    return px, py


@njit(cache=True)
def survey(grid, x, y, p_neighbour, state):
    """The density survey after a find at (x, y): 1 + the neighbours detected (each with p)."""
    width, height = grid.shape
    seen = 0
    for dx in range(-1, 2):
        for dy in range(-1, 2):
            xx = x + dx
            yy = y + dy
            if (dx != 0 or dy != 0) and 0 <= xx < width and 0 <= yy < height:
                if grid[xx, yy] != 0 and rng.uniform(state) < p_neighbour:
                    seen += 1
    return 1 + seen


@njit(cache=True)
def survey_ring(grid, x, y, fx, heading, p_neighbour, state):
    """The survey with the field's footprint (sim.field_effects): 1 + the cells of the ring round the
    robot's centre, behind a find by a robot heading `heading` (radians, [0, 2π)), detected (each
    with p times the chance that it lies in the ring)."""
    width, height = grid.shape
    direction = int(heading / TWO_PI * FOOT_DIRS + 0.5) % FOOT_DIRS
    base = FX_FOOT + direction * FOOT_STRIDE
    seen = 0
    for i in range(int(fx[base])):
        xx = x + int(fx[base + 1 + 3 * i])
        yy = y + int(fx[base + 2 + 3 * i])
        if 0 <= xx < width and 0 <= yy < height and grid[xx, yy] != 0 and \
                rng.uniform(state) < p_neighbour * fx[base + 3 + 3 * i]:
            seen += 1
    return 1 + seen


@njit(cache=True, inline="always")
def _ticks(carry, r, cost):
    """Whole ticks of a cost in ticks, the fraction carried to the robot's next cost."""
    total = carry[r] + cost
    n = int(total)
    carry[r] = total - n
    return n


@njit(cache=True)
def poisson(state, mu):
    """A Poisson draw of mean mu (inversion; the normal approximation above 30)."""
    if mu > 30.0:
        return max(0, int(round(mu + rng.normal(state, math.sqrt(mu)))))
    u = rng.uniform(state)
    p = math.exp(-mu)
    c = p
    k = 0
    while u > c and k < 1000:
        k += 1
        p *= mu / k
        c += p
    return k


@njit(cache=True)
def _zone_mark(zone_delta, zone_a, zone_b, r, t, a, b, n_zone, limit):
    """Robot r is in the nest's zone over ticks [a, b) (a ≥ t, the present tick): counted at once
    when a is now, else from tick a; returns the count of robots in the zone now."""
    if b > limit:
        b = limit
    if a > limit:
        a = limit
    zone_a[r] = a
    zone_b[r] = b
    if b > a:
        if a <= t:
            n_zone += 1
        else:
            zone_delta[a] += 1
        zone_delta[b] -= 1
    return n_zone


@njit(cache=True)
def _depart_meetings(x, y, next_t, carry, zone_delta, zone_a, zone_b, seg_start, waited, r, t, nest_x, nest_y,
                     zone_r, fx, n_robots, n_zone, limit, state):
    """A leg out of the nest (robot r at its end, due at next_t[r]) meets the others now in the zone
    while it crosses it, and every other robot beyond (the congestion rates of sim.field_effects).
    A meeting ends the leg where it happens, as the field's robots end theirs (they avoid, then
    search there): the robot is put there, and its time is the leg's up to it and the avoidance.
    Its first part, to the zone's edge or the meeting, is marked in the zone. Returns the count in
    the zone now."""
    seg_start[r] = t
    waited[r] = True  # this leg's meetings are drawn here, not at its end
    ex = x[r]
    ey = y[r]
    reach = math.hypot(ex - nest_x, ey - nest_y)
    span = next_t[r] - t
    z = span
    if reach > zone_r:
        z = int(math.ceil(span * zone_r / reach))
    inside = fx[FX_ZONE_RATE] * n_zone
    outside = fx[FX_OUTSIDE_RATE] * (n_robots - 1)
    mu = inside * z + outside * (span - z)
    if mu > 0.0 and span > 0 and rng.uniform(state) < -math.expm1(-mu):  # at least one meeting
        u = rng.uniform(state) * mu  # where the first meeting falls, by the exposure
        cut = u / inside if u < inside * z else z + (u - inside * z) / outside
        part = min(1.0, cut / span)
        x[r] = nest_x + int(round(part * (ex - nest_x)))
        y[r] = nest_y + int(round(part * (ey - nest_y)))
        next_t[r] = t + _ticks(carry, r, cut + fx[FX_AVOID])
        z = min(z, next_t[r] - t)
    return _zone_mark(zone_delta, zone_a, zone_b, r, t, t, t + z, n_zone, limit)


@njit(cache=True)
def _zone_return(zone_delta, zone_a, zone_b, r, t, n, x, y, nest_x, nest_y, zone_r, drive, at_nest, n_zone, limit):
    """A return of n ticks from (x, y), `drive` of them driving and `at_nest` at the nest: its
    last part lies in the zone."""
    reach = math.hypot(x - nest_x, y - nest_y)
    z = n
    if reach > zone_r:
        z = min(n, int(math.ceil(drive * zone_r / reach + at_nest)))
    return _zone_mark(zone_delta, zone_a, zone_b, r, t, t + n - z, t + n, n_zone, limit)


@njit(cache=True)
def _return_cost(x, y, nest_x, nest_y, motion, localising, fx):
    """Ticks of the way home from (x, y) with the field's motion and localisation (sim.field_effects)
    and the ticks of it spent driving."""
    if motion:
        drive = math.hypot(x - nest_x, y - nest_y) / fx[FX_TRAVEL]
        stop = fx[FX_NEST_STOP] / fx[FX_TRAVEL]
    else:
        drive = float(_chebyshev(x, y, nest_x, nest_y))
        stop = fx[FX_NEST_STOP]
    if localising:
        drive = max(0.0, drive - stop)
        return drive + fx[FX_FIX] + fx[FX_NEST], drive
    return drive, drive


@njit(cache=True)
def prune_pheromones(ph_t, head, n_ph, t, lifetime):
    """The new start of the live waypoints: those laid more than `lifetime` ticks before t are
    gone. Waypoints are in time order and share one decay rate, so the dead form a prefix."""
    while head < n_ph and t - ph_t[head] > lifetime:
        head += 1
    return head


@njit(cache=True)
def _perimeter_point(u, width, height):
    """The point at fraction u of the way round the grid's edge."""
    w = width - 1
    hh = height - 1
    s = u * (2 * w + 2 * hh)
    if s < w:
        ex, ey = s, 0.0
    elif s < w + hh:
        ex, ey = float(w), s - w
    elif s < 2 * w + hh:
        ex, ey = s - w - hh, float(hh)
    else:
        ex, ey = 0.0, s - 2 * w - hh
    return _clip(int(round(ex)), w), _clip(int(round(ey)), hh)


@njit(cache=True)
def _trace(trace, n_trace, t, r, x, y, kind):
    if n_trace < trace.shape[0]:
        trace[n_trace, 0] = t
        trace[n_trace, 1] = r
        trace[n_trace, 2] = x
        trace[n_trace, 3] = y
        trace[n_trace, 4] = kind
        return n_trace + 1
    return n_trace


@njit(cache=True)
def simulate(params, grid, nest_x, nest_y, n_robots, ticks, err, flags, state, stats, trace, fence=0.0, fx=None):
    """Runs one hour on grid (resources placed; it is consumed). Returns resources delivered.

    params: the 7 CPFA parameters in registry order; err: ErrorModel.as_array(); flags: the
    switches (FLAG_*); state: the run's xoshiro256** state; stats: N_STATS counters (filled),
    or N_STATS_DISPERSAL to keep the dispersal counters too (they draw nothing, so the hour is
    the same either way); trace: (capacity, 5) int64 rows (TR_*), capacity 0 for none;
    fence: the radius in cells of a circular fence round the nest, 0 for none (the paper's
    model). The fence is kept as the field's robots keep theirs (host.robot.controller): an
    uninformed traveller stops at it and searches there, a search step that would cross it is
    drawn again (as one that would leave the grid), and a remembered or pheromone target beyond
    it is travelled to only up to it. It draws nothing while no robot meets it, so a fence
    beyond every cell of the grid gives the hour of no fence.
    fx: the field's effects (sim.field_effects.FieldEffects.as_array(); None or all zeros: none, the
    paper's model): each changes only the costs and the survey it names, and with every one off
    the hour is the hour without them, draw for draw.
    Returns (delivered, rows).
    """
    # the parameter vector in the registry's order, under the registry's names (harvester_common.params)
    probability_switch_to_search = params[0]
    probability_return_to_nest = params[1]
    uninformed_search_variation = params[2]
    rate_informed_search_decay = params[3]
    rate_site_fidelity = params[4]
    rate_laying_pheromone = params[5]
    rate_pheromone_decay = params[6]
    width, height = grid.shape
    site_fidelity_on = flags[FLAG_SITE_FIDELITY] != 0
    pheromones_on = flags[FLAG_PHEROMONES] != 0
    draw_without_find = flags[FLAG_FIDELITY_DRAW_WITHOUT_FIND] != 0
    wrap_turn = flags[FLAG_WRAP_TURN] != 0
    p_detect = err[ERR_RESOURCE_DETECTION]
    p_neighbour = err[ERR_NEIGHBOUR_DETECTION]
    log_q_switch = math.log1p(-probability_switch_to_search) if 0.0 < probability_switch_to_search < 1.0 else 0.0
    # a waypoint is gone once older than its lifetime (strength below PHEROMONE_FLOOR)
    pheromone_life = pheromone_lifetime(rate_pheromone_decay)
    dispersal = stats.shape[0] >= N_STATS_DISPERSAL
    fenced = fence > 0.0
    fence_sq = fence * fence
    for i in range(stats.shape[0]):
        stats[i] = 0
    if fx is None:
        fxa = np.zeros(N_FX)
    else:
        fxa = fx
    congestion = fxa[FX_CONGESTION] != 0.0
    motion = fxa[FX_MOTION] != 0.0
    localising = fxa[FX_LOCALISATION] != 0.0
    footprint = fxa[FX_FOOTPRINT] != 0.0
    # search: the field's reads while searching, its own cell with p_detect (q0) and each cell beside
    # the step with p_side (sim.field_effects, `search`); off: the model's rate, nothing beside
    p_side = 0.0
    if fxa[FX_SEARCH] != 0.0 and fxa[FX_SEARCH_READS] > 0.0 and fxa[FX_SEARCH_CALIBRATED] > 0.0:
        scale = p_detect / fxa[FX_SEARCH_CALIBRATED]
        w = fxa[FX_SEARCH_READS] * scale  # every read a visit, the cell's own and beside it
        own = fxa[FX_SEARCH_CELL] * scale if fxa[FX_SEARCH_CELL] > 0.0 else w
        p_detect = min(1.0, own)
        p_side = min(1.0, max(0.0, (w - p_detect) / 2.0))
    timed = motion or localising  # a cost in fractions of a tick: carried per robot
    speed = fxa[FX_TRAVEL]
    zone_r = fxa[FX_ZONE]
    zone_sq = zone_r * zone_r
    carry = np.zeros(n_robots)
    # congestion: robots in the nest's zone now, the changes to come (by tick), robot-ticks in the
    # zone before each tick, and per robot the zone part [a, b) and start of its present segment
    horizon = ticks + 2 if congestion else 1
    zone_delta = np.zeros(horizon, dtype=np.int64)
    occupied = np.zeros(horizon, dtype=np.int64)
    zone_a = np.zeros(n_robots, dtype=np.int64)
    zone_b = np.zeros(n_robots, dtype=np.int64)
    seg_start = np.zeros(n_robots, dtype=np.int64)
    waited = np.zeros(n_robots, dtype=np.bool_)
    n_zone = 0
    limit = horizon - 1

    x = np.full(n_robots, nest_x, dtype=np.int64)
    y = np.full(n_robots, nest_y, dtype=np.int64)
    heading = np.zeros(n_robots)
    next_t = np.zeros(n_robots, dtype=np.int64)
    event = np.full(n_robots, EV_FIRST_TRIP, dtype=np.int64)
    informed = np.zeros(n_robots, dtype=np.bool_)
    steps = np.zeros(n_robots, dtype=np.int64)
    carrying = np.zeros(n_robots, dtype=np.bool_)
    find_c = np.zeros(n_robots, dtype=np.int64)
    find_x = np.zeros(n_robots, dtype=np.int64)
    find_y = np.zeros(n_robots, dtype=np.int64)

    # The shared pheromone list. Waypoints are appended in time order and all decay at one
    # rate, so the dead ones are always a prefix [0, head): pruning is moving head.
    cap = 64
    ph_x = np.empty(cap, dtype=np.int64)
    ph_y = np.empty(cap, dtype=np.int64)
    ph_t = np.empty(cap, dtype=np.int64)
    ph_strength = np.empty(cap)
    head = 0
    n_ph = 0
    n_trace = 0
    delivered = 0
    spare_normal = 0.0  # Box–Muller gives normals in pairs: keep the second for the next turn
    have_spare = False

    for t in range(ticks):
        if congestion:
            n_zone += zone_delta[t]
        for r in range(n_robots):
            while next_t[r] == t:
                if congestion:
                    if waited[r]:
                        waited[r] = False
                    else:
                        # the meetings of the segment now ended: in the zone, with the others there;
                        # outside it, with every other robot
                        a = zone_a[r]
                        b = zone_b[r]
                        inside = (occupied[b] - occupied[a]) - (b - a)
                        outside = (t - seg_start[r]) - (b - a)
                        mu = fxa[FX_ZONE_RATE] * inside + fxa[FX_OUTSIDE_RATE] * outside * (n_robots - 1)
                        if mu > 0.0:
                            k = poisson(state, mu)
                            if k > 0:  # it stands avoiding, then goes on with the event
                                d = _ticks(carry, r, k * fxa[FX_AVOID])
                                seg_start[r] = t
                                zone_a[r] = t
                                zone_b[r] = t
                                if d > 0 and _within(x[r], y[r], nest_x, nest_y, zone_sq):
                                    n_zone = _zone_mark(zone_delta, zone_a, zone_b, r, t, t, t + d, n_zone, limit)
                                waited[r] = True
                                next_t[r] = t + d
                                continue
                ev = event[r]
                if ev == EV_FIRST_TRIP or ev == EV_AT_NEST:
                    go = -1
                    tx = 0
                    ty = 0
                    if ev == EV_AT_NEST:
                        n_trace = _trace(trace, n_trace, t, r, x[r], y[r], TR_NEST)
                        found = carrying[r]
                        if found:
                            delivered += 1
                            carrying[r] = False
                            if pheromones_on and lays_pheromone(float(find_c[r]), rate_laying_pheromone, rng.uniform(state)):
                                if n_ph == cap:  # make room: drop the dead prefix, else grow
                                    live = n_ph - head
                                    if live > cap // 2:
                                        cap *= 2
                                    nx_ = np.empty(cap, dtype=np.int64)
                                    ny_ = np.empty(cap, dtype=np.int64)
                                    nt_ = np.empty(cap, dtype=np.int64)
                                    nx_[:live] = ph_x[head:n_ph]
                                    ny_[:live] = ph_y[head:n_ph]
                                    nt_[:live] = ph_t[head:n_ph]
                                    ph_x = nx_
                                    ph_y = ny_
                                    ph_t = nt_
                                    ph_strength = np.empty(cap)
                                    head = 0
                                    n_ph = live
                                ph_x[n_ph] = find_x[r]
                                ph_y[n_ph] = find_y[r]
                                ph_t[n_ph] = t
                                n_ph += 1
                                stats[ST_PHEROMONES_LAID] += 1
                                n_trace = _trace(trace, n_trace, t, -1, find_x[r], find_y[r], TR_PHEROMONE)
                        live = 0
                        if pheromones_on:
                            head = prune_pheromones(ph_t, head, n_ph, t, pheromone_life)
                            live = n_ph - head
                        u_fidelity = rng.uniform(state)
                        go = nest_decision(found and site_fidelity_on, float(find_c[r]), rate_site_fidelity,
                                           live > 0, u_fidelity, draw_without_find and site_fidelity_on)
                        if go == GO_SITE_FIDELITY:
                            tx = find_x[r]
                            ty = find_y[r]
                        elif go == GO_PHEROMONE:
                            for i in range(live):
                                ph_strength[i] = pheromone_strength(rate_pheromone_decay, t - ph_t[head + i])
                            k = head + weighted_choice(ph_strength, live, rng.uniform(state))
                            tx = ph_x[k]
                            ty = ph_y[k]
                    stats[ST_TRIPS] += 1
                    n_trace = _trace(trace, n_trace, t, r, nest_x, nest_y, TR_DEPART)
                    if go == GO_SITE_FIDELITY or go == GO_PHEROMONE:
                        # informed travel: the cell reached misses the target by the travel error
                        stats[ST_SITE_FIDELITY_TRIPS if go == GO_SITE_FIDELITY else ST_PHEROMONE_TRIPS] += 1
                        if fenced:  # a target beyond the fence is travelled to only up to it
                            tx, ty = to_fence(tx, ty, nest_x, nest_y, fence)
                        d = math.hypot(tx - nest_x, ty - nest_y)
                        ax, ay = perturb(tx, ty, d, err[ERR_TRAVEL_SLOPE_X], err[ERR_TRAVEL_OFFSET_X],
                                         err[ERR_TRAVEL_SLOPE_Y], err[ERR_TRAVEL_OFFSET_Y], width, height, state)
                        if fenced:  # and the travel error does not carry it past the fence
                            ax, ay = to_fence(ax, ay, nest_x, nest_y, fence)
                        n = _chebyshev(nest_x, nest_y, ax, ay)
                        heading[r] = (math.atan2(ay - nest_y, ax - nest_x) % TWO_PI) if n > 0 else rng.uniform(state) * TWO_PI
                        x[r] = ax
                        y[r] = ay
                        informed[r] = True
                        if motion:
                            n = _ticks(carry, r, math.hypot(ax - nest_x, ay - nest_y) / speed + fxa[FX_DEPART])
                        next_t[r] = t + n
                    else:
                        # uninformed travel toward the edge: first trip a uniform point on the
                        # perimeter, later a uniform heading; switch to search with p_s a tick
                        stats[ST_UNINFORMED_TRIPS] += 1
                        if ev == EV_FIRST_TRIP:
                            ex, ey = _perimeter_point(rng.uniform(state), width, height)
                            heading[r] = math.atan2(ey - nest_y, ex - nest_x) % TWO_PI
                        else:
                            heading[r] = rng.uniform(state) * TWO_PI
                            ex, ey = _edge_point(nest_x, nest_y, heading[r], width, height)
                        if fenced:  # the leg ends at the fence, where it searches anyway
                            ex, ey = to_fence(ex, ey, nest_x, nest_y, fence)
                        n = _chebyshev(nest_x, nest_y, ex, ey)
                        k = rng.failures_before_success(state, probability_switch_to_search, log_q_switch)
                        if motion:  # k ticks at the field's speed along the line, the turn to it first
                            reach = math.hypot(ex - nest_x, ey - nest_y)
                            span = reach / speed
                            part = 1.0 if (k < 0 or k >= span) else k * speed / reach
                            x[r] = nest_x + int(round(part * (ex - nest_x)))
                            y[r] = nest_y + int(round(part * (ey - nest_y)))
                            k = _ticks(carry, r, part * span + fxa[FX_DEPART])
                        else:
                            if k < 0 or k > n:
                                k = n
                            if n > 0:
                                x[r] = nest_x + int(round(k * (ex - nest_x) / n))
                                y[r] = nest_y + int(round(k * (ey - nest_y) / n))
                        informed[r] = False
                        next_t[r] = t + k
                    event[r] = EV_BEGIN_SEARCH
                    if congestion:
                        n_zone = _depart_meetings(x, y, next_t, carry, zone_delta, zone_a, zone_b, seg_start, waited,
                                                  r, t, nest_x, nest_y, zone_r, fxa, n_robots, n_zone, limit, state)
                    continue

                if ev == EV_ARRIVE_CELL:
                    if grid[x[r], y[r]] != 0:
                        stats[ST_RESOURCE_VISITS] += 1
                    found = grid[x[r], y[r]] != 0 and rng.uniform(state) < p_detect
                    if not found and p_side > 0.0:  # a tag beside the step, in the camera's window
                        o = _octant(heading[r])
                        for k in (2, 6):
                            sx = x[r] + DX[(o + k) % 8]
                            sy = y[r] + DY[(o + k) % 8]
                            if 0 <= sx < width and 0 <= sy < height and grid[sx, sy] != 0 \
                                    and rng.uniform(state) < p_side:
                                x[r] = sx  # aligned onto it
                                y[r] = sy
                                found = True
                                break
                    if found:
                        grid[x[r], y[r]] = 0
                        if footprint:
                            find_c[r] = survey_ring(grid, x[r], y[r], fxa, heading[r], p_neighbour, state)
                        else:
                            find_c[r] = survey(grid, x[r], y[r], p_neighbour, state)
                        # the find's location as the robot records it (localisation error)
                        d = math.hypot(x[r] - nest_x, y[r] - nest_y)
                        find_x[r], find_y[r] = perturb(x[r], y[r], d, err[ERR_LOC_SLOPE_X], err[ERR_LOC_OFFSET_X],
                                                       err[ERR_LOC_SLOPE_Y], err[ERR_LOC_OFFSET_Y],
                                                       width, height, state)
                        carrying[r] = True
                        stats[ST_FINDS] += 1
                        if dispersal:
                            stats[ST_FIND_DISTANCE] += int(round(d * DISTANCE_SCALE))
                        n_trace = _trace(trace, n_trace, t, r, x[r], y[r], TR_FIND)
                        event[r] = EV_SURVEY_DONE
                        next_t[r] = t + (_ticks(carry, r, fxa[FX_SURVEY]) if motion else SURVEY_TICKS)
                        if congestion:
                            seg_start[r] = t
                            zone_a[r] = t
                            zone_b[r] = t
                            if _within(x[r], y[r], nest_x, nest_y, zone_sq):
                                n_zone = _zone_mark(zone_delta, zone_a, zone_b, r, t, t, next_t[r], n_zone, limit)
                        continue
                elif ev == EV_SURVEY_DONE:
                    if timed or congestion:
                        cost, drive = _return_cost(x[r], y[r], nest_x, nest_y, motion, localising, fxa)
                        n = _ticks(carry, r, cost) if timed else int(cost)
                        if congestion:
                            seg_start[r] = t
                            n_zone = _zone_return(zone_delta, zone_a, zone_b, r, t, n, x[r], y[r], nest_x, nest_y,
                                                  zone_r, drive, fxa[FX_NEST] if localising else 0.0, n_zone, limit)
                    else:
                        n = _chebyshev(x[r], y[r], nest_x, nest_y)
                    x[r] = nest_x
                    y[r] = nest_y
                    event[r] = EV_AT_NEST
                    next_t[r] = t + n
                    continue
                else:  # EV_BEGIN_SEARCH
                    steps[r] = 0
                    n_trace = _trace(trace, n_trace, t, r, x[r], y[r], TR_SEARCH_START)
                    if dispersal:
                        stats[ST_SEARCH_STARTS] += 1
                        stats[ST_SEARCH_DISTANCE] += int(round(math.hypot(x[r] - nest_x, y[r] - nest_y)
                                                               * DISTANCE_SCALE))

                # One step of the correlated random walk (after a begin or a fruitless arrival).
                if rng.uniform(state) < probability_return_to_nest:
                    stats[ST_GIVE_UPS] += 1
                    # at least a tick, so a robot giving up at the nest cannot loop within a tick
                    if timed or congestion:
                        cost, drive = _return_cost(x[r], y[r], nest_x, nest_y, motion, localising, fxa)
                        n = max(1, _ticks(carry, r, cost) if timed else int(cost))
                        if congestion:
                            seg_start[r] = t
                            n_zone = _zone_return(zone_delta, zone_a, zone_b, r, t, n, x[r], y[r], nest_x, nest_y,
                                                  zone_r, drive, fxa[FX_NEST] if localising else 0.0, n_zone, limit)
                    else:
                        n = max(1, _chebyshev(x[r], y[r], nest_x, nest_y))
                    x[r] = nest_x
                    y[r] = nest_y
                    event[r] = EV_AT_NEST
                    next_t[r] = t + n
                    continue
                if informed[r]:
                    sigma = informed_sigma(uninformed_search_variation, rate_informed_search_decay, float(steps[r]))
                else:
                    sigma = uninformed_search_variation
                if have_spare:
                    z = spare_normal
                    have_spare = False
                else:
                    z, spare_normal = rng.normal_pair(state)
                    have_spare = True
                dtheta = bound_turn(sigma * z, wrap_turn)
                h = heading[r] + dtheta  # |dθ| ≤ π, so one wrap keeps h in [0, 2π)
                if h >= TWO_PI:
                    h -= TWO_PI
                elif h < 0.0:
                    h += TWO_PI
                o = _octant(h)
                nx = x[r] + DX[o]
                ny = y[r] + DY[o]
                # a heading whose step would leave the grid, or cross the fence, is drawn again
                # (out of line: the common step pays only this test)
                turn = dtheta
                if nx < 0 or nx >= width or ny < 0 or ny >= height or \
                        (fenced and not _within(nx, ny, nest_x, nest_y, fence_sq)):
                    h, o = _redraw_heading(x[r], y[r], width, height, nest_x, nest_y, fenced, fence_sq, state)
                    nx = x[r] + DX[o]
                    ny = y[r] + DY[o]
                    turn = (h - heading[r] + math.pi) % TWO_PI - math.pi  # the turn the robot makes
                heading[r] = h
                x[r] = nx
                y[r] = ny
                steps[r] += 1
                stats[ST_SEARCH_STEPS] += 1
                if trace.shape[0] > 0:
                    n_trace = _trace(trace, n_trace, t, r, nx, ny, TR_STEP)
                event[r] = EV_ARRIVE_CELL
                if motion:
                    next_t[r] = t + _ticks(carry, r, fxa[FX_STEP_BASE] + fxa[FX_STEP_PER_RAD] * abs(turn))
                else:
                    next_t[r] = t + turning_ticks(dtheta) + 1
                if congestion:
                    seg_start[r] = t
                    zone_a[r] = t
                    zone_b[r] = t
                    if _within(nx, ny, nest_x, nest_y, zone_sq):
                        n_zone = _zone_mark(zone_delta, zone_a, zone_b, r, t, t, next_t[r], n_zone, limit)
        if congestion:
            occupied[t + 1] = occupied[t] + n_zone
    stats[ST_COLLECTED] = delivered
    return delivered, n_trace


@njit(cache=True, nogil=True)
def run_batch(params, layout_states, behaviour_states, width, height, nest_x, nest_y,
              pile_sizes, off_x, off_y, n_robots, ticks, err, flags, counts, stats, fence=0.0, fx=None):
    """Runs len(params) hours, each on its own layout; fills counts and stats (rows per job).
    fence, fx: as simulate's (0, None: none).

    Releases the GIL, so threads run batches in parallel. A job whose layout cannot be placed
    gets count −1 (the caller turns that into an error).
    """
    grid = np.zeros((width, height), dtype=np.uint8)
    no_trace = np.zeros((0, TRACE_COLUMNS), dtype=np.int64)
    for j in range(params.shape[0]):
        grid[:, :] = 0
        lstate = layout_states[j].copy()
        if place_resources(grid, nest_x, nest_y, pile_sizes, off_x, off_y, lstate) < 0:
            counts[j] = -1
            continue
        bstate = behaviour_states[j].copy()
        delivered, _ = simulate(params[j], grid, nest_x, nest_y, n_robots, ticks, err, flags,
                                bstate, stats[j], no_trace, fence, fx)
        counts[j] = delivered
