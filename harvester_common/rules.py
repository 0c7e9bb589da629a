"""The CPFA's decision rules (spec §2), free of any simulation internals: the shared rules.

The simulator's kernel compiles these very functions with numba (sim.decisions is its name for
them); the robot's controller and the nest (pheromone strength and lifetime, the weighted choice
of a waypoint) call the same ones. numba is optional here: without it they run as plain Python.
Randomness comes in as arguments (uniform draws u in [0, 1)), so the caller owns its random
stream.
"""

from __future__ import annotations

import math

try:  # numba compiles the rules for the simulator; without it they are plain Python.
    from numba import njit as _njit

    def rule(fn):
        return _njit(cache=True, nogil=True)(fn)
except ImportError:  # pragma: no cover - exercised by the host app on small computers
    def rule(fn):
        return fn

TWO_PI = 2.0 * math.pi
FOUR_PI = 4.0 * math.pi
# A turn of dθ costs floor(|dθ| / TURN_QUANTUM) + 1 ticks (spec §1).
TURN_QUANTUM = math.pi / 4.0 + 0.001
# A pheromone waypoint whose strength falls below this is removed (spec §2.7).
PHEROMONE_FLOOR = 0.001

# What a robot does on leaving the nest.
GO_UNINFORMED = 0
GO_SITE_FIDELITY = 1
GO_PHEROMONE = 2


@rule
def poisson_cdf(k, lam):
    """Pois(k, λ) = e^−λ Σ_{i=0..⌊k⌋} λ^i / i!, the lower-tail Poisson CDF; 0 for k < 0."""
    if k < 0.0:
        return 0.0
    n = int(math.floor(k))
    term = math.exp(-lam)
    total = term
    for i in range(1, n + 1):
        term *= lam / i
        total += term
    return min(total, 1.0)


@rule
def informed_sigma(omega, rate_informed_search_decay, steps):
    """σ = ω + (4π − ω)·e^(−λ_id·t) after t steps of an informed search."""
    return omega + (FOUR_PI - omega) * math.exp(-rate_informed_search_decay * steps)


@rule
def turning_ticks(dtheta):
    """Ticks of standing still that a turn of dθ costs: floor(|dθ|/(π/4 + 0.001)) + 1."""
    return int(math.floor(abs(dtheta) / TURN_QUANTUM)) + 1


@rule
def clip_turn(dtheta):
    """The random-walk turn N(0, σ) is clipped to [−π, π]."""
    if dtheta > math.pi:
        return math.pi
    if dtheta < -math.pi:
        return -math.pi
    return dtheta


@rule
def wrap_turn(dtheta):
    """The random-walk turn N(0, σ) wrapped into [−π, π) (the authors' ARGoS code), not clipped."""
    return (dtheta + math.pi) % TWO_PI - math.pi


@rule
def bound_turn(dtheta, wrap):
    """The turn kept within [−π, π]: wrapped with wrap (a reading), else clipped (the default)."""
    return wrap_turn(dtheta) if wrap else clip_turn(dtheta)


@rule
def pheromone_strength(rate_pheromone_decay, age_ticks):
    """γ = e^(−λ_pd·t), t in ticks since the waypoint was laid."""
    return math.exp(-rate_pheromone_decay * age_ticks)


@rule
def pheromone_lifetime(rate_pheromone_decay):
    """Ticks after which a waypoint's strength first falls below PHEROMONE_FLOOR."""
    if rate_pheromone_decay <= 0.0:
        return math.inf
    return -math.log(PHEROMONE_FLOOR) / rate_pheromone_decay


@rule
def weighted_choice(strengths, count, u):
    """Index in strengths[:count] chosen with probability ∝ strength, from u ~ U(0, 1); −1 if none."""
    total = 0.0
    for i in range(count):
        total += strengths[i]
    if count == 0 or total <= 0.0:
        return -1
    target = u * total
    acc = 0.0
    for i in range(count):
        acc += strengths[i]
        if target < acc:
            return i
    return count - 1


@rule
def lays_pheromone(c, rate_laying_pheromone, u):
    """Lay a waypoint at the find if Pois(c, λ_lp) > U(0, 1)."""
    return poisson_cdf(c, rate_laying_pheromone) > u


@rule
def nest_decision(found, c, rate_site_fidelity, has_pheromone, u_fidelity, fidelity_draw_without_find):
    """Where a robot at the nest goes next (spec §2.6): GO_SITE_FIDELITY, GO_PHEROMONE or GO_UNINFORMED.

    found: it brought a resource from a find with density c. Without a find it follows a
    pheromone if there is one; with fidelity_draw_without_find (iAnt-Sim's reading) it first
    draws site fidelity with c = 0, and a pass blocks pheromone following.
    """
    if found:
        if poisson_cdf(c, rate_site_fidelity) > u_fidelity:
            return GO_SITE_FIDELITY
    elif fidelity_draw_without_find:
        if poisson_cdf(0.0, rate_site_fidelity) > u_fidelity:
            return GO_UNINFORMED
    if has_pheromone:
        return GO_PHEROMONE
    return GO_UNINFORMED
