"""What the simulator (sim/) and the robot and nest software (host/) both rely on, written once:

- errors: UserError, the one exception for bad user input (one line, exit status 2);
- storage: atomic writes (write beside the target, then rename over it);
- trace: the kinds of rows in a simulated hour's trace, as the kernel writes them;
- params: the registry of the seven CPFA parameters;
- units: the world's units and constants (the cell, the tick, the arena, the fence, the beacon's
  and the robot's radii, the speed);
- rules: the CPFA's decision rules, the shared rules (the simulator's kernel, the robot's
  controller and the nest call the same functions);
- hour_picture: one hour drawn from its trace rows (the simulator's render, the nest's export);
- firmware: the firmware's files as Python reads them (board.h, the command and error-code
  tables, the CRC-8), for the host and the firmware's generators alike;
- __version__: the toolkit's version, which the CLI and the nest report.

It imports nothing of sim/ or host/. Only the rules import a compiler (numba, when installed:
without it they are plain Python) and only hour_picture draws (matplotlib), so the rest stays
cheap to import for either side.
"""

__version__ = "0.1.0"
