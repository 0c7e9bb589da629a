"""The CPFA's decision rules as the simulator names them: the shared rules of
harvester_common/rules.py (the same compiled functions the robot and the nest call), which the
kernel compiles into itself."""

from harvester_common.rules import (FOUR_PI, GO_PHEROMONE, GO_SITE_FIDELITY, GO_UNINFORMED,  # noqa: F401
                                    PHEROMONE_FLOOR, TURN_QUANTUM, TWO_PI, bound_turn, clip_turn,
                                    informed_sigma, lays_pheromone, nest_decision, pheromone_lifetime,
                                    pheromone_strength, poisson_cdf, rule, turning_ticks, weighted_choice,
                                    wrap_turn)
