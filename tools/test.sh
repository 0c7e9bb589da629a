#!/usr/bin/env bash
# Sets everything up, then runs every test (Python, firmware desktop tests, emulator tests) on
# every core: pytest-xdist's workers, one per core (HARVESTER_TEST_WORKERS=N for another number),
# shared out as tests/scheduling.py says.
#   tools/test.sh            everything (CI: .ci/run)
#   tools/test.sh --quick    the tests not marked slow, for a developer's loop
# Other arguments go to pytest (e.g. tools/test.sh tests/nest -x; -n 0 runs in one process).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/tools/setup.sh" test
cd "$ROOT"
args=()
for arg in "$@"; do
  if [ "$arg" = --quick ]; then args+=(-m "not slow"); else args+=("$arg"); fi
done
# pytest rewrites the asserts of every plugin module (hypothesis, schemathesis: about 460) in each
# of its processes unless the rewritten code is cached; with bytecode writing turned off, the
# cache goes to build/pycache instead of beside the sources.
if [ -n "${PYTHONDONTWRITEBYTECODE:-}" ]; then
  unset PYTHONDONTWRITEBYTECODE
  export PYTHONPYCACHEPREFIX="${PYTHONPYCACHEPREFIX:-$ROOT/build/pycache}"
fi
# The simulator's kernel is compiled once into numba's cache before the workers start, or each
# process that needs it first would compile it again (tests/numba_warm.py; about 2 s when warm).
"$ROOT/.venv/bin/python" tests/numba_warm.py || echo "test.sh: the kernel did not compile; the tests will say why" >&2
exec "$ROOT/.venv/bin/python" -m pytest -n "${HARVESTER_TEST_WORKERS:-auto}" --dist loadgroup ${args[@]+"${args[@]}"}
