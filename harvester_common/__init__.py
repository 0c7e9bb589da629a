"""What the simulator (sim/) and the robot and nest software (host/) both rely on, written once:

- errors: UserError, the one exception for bad user input (one line, exit status 2);
- storage: atomic writes (write beside the target, then rename over it);
- trace: the kinds of rows in a simulated hour's trace, as the kernel writes them;
- params: the registry of the seven CPFA parameters.

It imports nothing of sim/ or host/ and no compiler (numba), so either side can import it cheaply.
"""
