/* cpfa_params.h: a CPFA strategy for the iAnt firmware, written by harvester 0.1.0.
 * Canonical text hashed by CPFA_PARAMS_HASH: 0.0806396074,0,0.184040651,0.845586375,15.0642692,0.76598343,0.0466072019;distribution=clustered;robots=6;error=robot;information=on;fitness=639;seed=1
 * Regenerate with: harvester header STRATEGY.json -o firmware/include/cpfa_params.h */
#ifndef HARVESTER_CPFA_PARAMS_H
#define HARVESTER_CPFA_PARAMS_H

#define CPFA_PARAMS_FORMAT 1

#ifndef CPFA_PROBABILITY_SWITCH_TO_SEARCH
#define CPFA_PROBABILITY_SWITCH_TO_SEARCH 0.0806396074f /* p_s: per-tick probability that an uninformed traveller starts searching [1/tick] */
#endif
#ifndef CPFA_PROBABILITY_RETURN_TO_NEST
#define CPFA_PROBABILITY_RETURN_TO_NEST 0.0f /* p_r: per-step probability of giving up a search and returning to the nest [1/step] */
#endif
#ifndef CPFA_UNINFORMED_SEARCH_VARIATION
#define CPFA_UNINFORMED_SEARCH_VARIATION 0.184040651f /* ω: standard deviation of the turning angle of an uninformed random walk [rad] */
#endif
#ifndef CPFA_RATE_INFORMED_SEARCH_DECAY
#define CPFA_RATE_INFORMED_SEARCH_DECAY 0.845586375f /* λ_id: how fast an informed search relaxes from 4π turning towards ω [1/step] */
#endif
#ifndef CPFA_RATE_SITE_FIDELITY
#define CPFA_RATE_SITE_FIDELITY 15.0642692f /* λ_sf: Poisson rate of returning to the last find's site, given its density c [-] */
#endif
#ifndef CPFA_RATE_LAYING_PHEROMONE
#define CPFA_RATE_LAYING_PHEROMONE 0.76598343f /* λ_lp: Poisson rate of laying a pheromone waypoint at a find, given its density c [-] */
#endif
#ifndef CPFA_RATE_PHEROMONE_DECAY
#define CPFA_RATE_PHEROMONE_DECAY 0.0466072019f /* λ_pd: exponential decay rate of a pheromone waypoint's strength [1/tick] */
#endif

#define CPFA_EVOLVED_DISTRIBUTION "clustered"
#define CPFA_EVOLVED_ROBOTS 6
#define CPFA_EVOLVED_ERROR "robot"
#define CPFA_EVOLVED_INFORMATION "on"
#define CPFA_EVOLVED_FITNESS 639.0f
#define CPFA_EVOLVED_SEED 1

#define CPFA_PARAMS_HASH "592dbc08"
#define CPFA_PARAMS_HASH_U32 0x592dbc08UL

#endif /* HARVESTER_CPFA_PARAMS_H */
