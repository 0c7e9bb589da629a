# PlatformIO pre-script: refuses to build with a cpfa_params.h that carries anything but values.
# The header is generated from strategy files, which travel between labs; a define it should not
# have (say HEARTBEAT_DEFAULT_MS, which robot.cpp would see after board.h) could change the
# firmware's safety settings. Every line outside comments must be one of the header's own forms
# (#ifndef/#define/#endif of a known name, each value of its own kind); anything else fails the
# build naming the line. The names are sim/header.py's DEFINES (tests/firmware checks the two
# lists agree); the seven parameters' are the registry's (harvester_common/params.py,
# Parameter.c_macro), read from the dispatch header gen_commands.py generates from it, since the
# build runs in PlatformIO's Python, which need not have the project's packages.
# Also runs alone: python firmware/scripts/check_params.py [FILE]
import os
import re
import sys

try:
    Import("env")  # noqa: F821  (SCons injects it)
except NameError:  # run alone, or loaded by the tests
    env = None
    _INCLUDE_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "include")
else:
    _INCLUDE_DIR = env.subst("$PROJECT_INCLUDE_DIR")  # noqa: F821


def parameter_macros(include_dir=_INCLUDE_DIR):
    """The CPFA parameters' macro names: the registry's c_macro, as gen_commands.py wrote them into
    commands.h's PARAMS_VALUES (one a line, `  CPFA_NAME, /* key */`)."""
    with open(os.path.join(include_dir, "commands.h"), encoding="utf-8") as f:
        text = f.read()
    block = text.split("PARAMS_VALUES[PARAMS_KEY_COUNT] PROGMEM = {", 1)[1].split("};", 1)[0]
    return tuple(re.findall(r"^\s*(CPFA_[A-Z_]+), /\*", block, re.M))


PARAMETERS = parameter_macros()
FLOAT = r"-?[0-9]+(?:\.[0-9]*)?(?:e[-+]?[0-9]+)?f"
NAME = r'"[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}"'
# name -> the form of its value (None: defined without a value)
DEFINES = {"HARVESTER_CPFA_PARAMS_H": None, "CPFA_PARAMS_FORMAT": r"[0-9]{1,3}",
           **{p: FLOAT for p in PARAMETERS},
           "CPFA_EVOLVED_DISTRIBUTION": NAME, "CPFA_EVOLVED_ROBOTS": r"[0-9]{1,6}",
           "CPFA_EVOLVED_ERROR": NAME, "CPFA_EVOLVED_INFORMATION": r'"(?:on|off)"',
           "CPFA_EVOLVED_FITNESS": FLOAT, "CPFA_EVOLVED_SEED": r"[0-9]{1,10}|[0-9]{10,20}ULL",
           "CPFA_PARAMS_HASH": r'"[0-9a-f]{8}"', "CPFA_PARAMS_HASH_U32": r"0x[0-9a-f]{8}UL"}
GUARDS = ("HARVESTER_CPFA_PARAMS_H", *PARAMETERS)  # the names an #ifndef may test


def problems(text):
    """What is wrong with a header's text, one line each; empty when it carries values only."""
    out = []
    if "\\\n" in text or "??" in text:  # a continued line or a trigraph could hide a directive
        out.append("line continuations and trigraphs are not allowed")
    # Comments first (as the preprocessor does), keeping the line count for the messages.
    code = re.sub(r"/\*.*?\*/", lambda m: " " + "\n" * m.group(0).count("\n"), text, flags=re.S)
    if "/*" in code or "//" in code:
        out.append("an unterminated or line comment")
    seen = set()
    depth = 0
    for number, line in enumerate(code.split("\n"), 1):
        line = line.strip()
        if not line:
            continue
        m = re.fullmatch(r"#\s*(ifndef|define|endif)(?:\s+(\S+))?(?:\s+(.*?))?", line)
        if m is None:
            out.append(f"line {number}: {line[:60]!r} is not a #ifndef, #define or #endif")
            continue
        kind, name, value = m.groups()
        depth += {"ifndef": 1, "endif": -1}.get(kind, 0)
        if depth < 0:
            out.append(f"line {number}: an #endif without its #ifndef")
            depth = 0
        if kind == "endif":
            if name is not None or value is not None:
                out.append(f"line {number}: #endif takes nothing after it")
        elif kind == "ifndef":
            if name not in GUARDS or value is not None:
                out.append(f"line {number}: #ifndef of {name!r}, which is not a parameter")
        elif name not in DEFINES:
            out.append(f"line {number}: defines {name!r}, which is not one of the header's names")
        elif name in seen:
            out.append(f"line {number}: defines {name} twice")
        else:
            seen.add(name)
            form = DEFINES[name]
            if (value is None) != (form is None) or (form is not None and not re.fullmatch(form, value)):
                out.append(f"line {number}: {name} has the value {value!r}, not one of its kind")
    if depth:
        out.append("an #ifndef without its #endif")
    missing = [n for n in DEFINES if n not in seen]
    if missing:
        out.append(f"missing: {', '.join(missing)}")
    return out


def check(path):
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as exc:
        return [f"cannot read it: {exc}"]
    return problems(text)


def _report(path, found):
    for p in found:
        sys.stderr.write(f"Error: {path}: {p}\n")
    if found:
        sys.stderr.write(f"Error: {path} must carry values only: regenerate it with "
                         "harvester header STRATEGY.json -o firmware/include/cpfa_params.h\n")


if env is None:
    if __name__ == "__main__":
        target = sys.argv[1] if len(sys.argv) > 1 else "firmware/include/cpfa_params.h"
        found = check(target)
        _report(target, found)
        sys.exit(1 if found else 0)
else:
    _header = os.path.join(_INCLUDE_DIR, "cpfa_params.h")
    _found = check(_header)
    if _found:
        _report(_header, _found)
        env.Exit(1)
