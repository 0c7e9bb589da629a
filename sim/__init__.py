"""harvester's simulator: the CPFA of Hecker & Moses (2015) on a grid, its error model and GA."""

from harvester_common import __version__  # noqa: F401 (one version for the toolkit)
