"""The kinds of a trace row (t, robot, x, y, kind): where a robot was when something happened.

The simulator's kernel writes them, the pictures and the nest's export read them.
"""

TR_DEPART = 0
TR_SEARCH_START = 1
TR_STEP = 2
TR_FIND = 3
TR_NEST = 4
TR_PHEROMONE = 5  # robot = −1; x, y: the waypoint laid
TRACE_COLUMNS = 5

# their names, in kind order (the Python API's trace DataFrame)
TRACE_EVENTS = ("depart", "search_start", "step", "find", "nest", "pheromone")
