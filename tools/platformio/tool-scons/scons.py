# PlatformIO starts its build through <tool-scons>/scons.py; this stand-in runs the SCons that
# pip installed into the same virtual environment (pinned in pyproject.toml).
import SCons.Script

SCons.Script.main()
