"""harvester's simulator: the CPFA of Hecker & Moses (2015) on a grid, its error model and GA."""

__version__ = "0.1.0"
