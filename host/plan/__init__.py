"""The field plan: where a trial's tags lie (layout), what the plan was made from (origin: plan.json),
the map an operator lays it from (planmap: plan.pdf), and the plan's folder written whole (folder).

It stands below the field and calibration, which both take plans from it, and above the robot
(the tags' ids and sheet, the robots' fence margin) and the simulator (its generator lays the tags).
"""
