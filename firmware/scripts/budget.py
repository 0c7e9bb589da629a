# PlatformIO post-script: prints the Uno image's flash and static RAM use against the project's
# budgets (custom_flash_budget / custom_ram_budget in platformio.ini) on every build (with the
# size check PlatformIO always runs, which uploads also wait for), and fails past either.
# tests/firmware checks the same figures on the built ELF.
Import("env")  # noqa: F821  (SCons injects it)

import os
import re
import subprocess
import sys


def _sizes(elf, env):
    # The size tool of the platform in use (a registry toolchain is not on the user's PATH).
    sysenv = dict(os.environ, PATH=str(env["ENV"]["PATH"]))
    out = subprocess.run([env.subst("$SIZETOOL") or "avr-size", "-A", "-d", elf], check=True,
                         capture_output=True, text=True, env=sysenv).stdout
    sec = {m.group(1): int(m.group(2))
           for m in re.finditer(r"^(\.\w+)\s+(\d+)", out, re.M)}
    flash = sec.get(".text", 0) + sec.get(".data", 0)
    ram = sec.get(".data", 0) + sec.get(".bss", 0) + sec.get(".noinit", 0)
    return flash, ram


def check_budget(source, target, env):  # noqa: ARG001
    elf = env.subst("$BUILD_DIR/${PROGNAME}${PROGSUFFIX}")
    flash, ram = _sizes(elf, env)
    flash_max = int(env.GetProjectOption("custom_flash_budget"))
    ram_max = int(env.GetProjectOption("custom_ram_budget"))
    print(f"Budget: flash {flash} of {flash_max} B ({100.0 * flash / flash_max:.1f}%), "
          f"static RAM {ram} of {ram_max} B ({100.0 * ram / ram_max:.1f}%)")
    over = [f"{name} {used} B > {limit} B" for name, used, limit in
            (("flash", flash, flash_max), ("static RAM", ram, ram_max)) if used > limit]
    if over:
        sys.stderr.write("Error: over budget: " + ", ".join(over) + "\n")
        env.Exit(1)


env.AddPostAction("checkprogsize",  # noqa: F821
                  env.VerboseAction(check_budget, "Checking the budgets"))  # noqa: F821
