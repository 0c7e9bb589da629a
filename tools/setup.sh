#!/usr/bin/env bash
# Sets up everything harvester needs on a fresh Debian machine, idempotently:
#   tools/setup.sh demo   the simulator and the CLI (a virtual environment in .venv)
#   tools/setup.sh test   also what the test suite needs (firmware toolchain, emulator, browser)
# Debian packages are installed with apt-get when running as root; Python packages go into
# .venv. Each part of the project adds its own steps as tools/setup.d/NN-name.sh, which are
# sourced in order with PURPOSE, ROOT, VENV and the helper apt_install available.
set -euo pipefail
PURPOSE="${1:-test}"
case "$PURPOSE" in demo|test) ;; *) echo "usage: tools/setup.sh demo|test" >&2; exit 2;; esac
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
export PURPOSE ROOT VENV

# apt_install PKG...: installs the Debian packages that are missing (root only).
apt_install() {
  local missing=()
  for p in "$@"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
  [ ${#missing[@]} -eq 0 ] && return 0
  if [ "$(id -u)" -ne 0 ]; then
    echo "setup: missing Debian packages (install them as root): ${missing[*]}" >&2
    return 1
  fi
  echo "setup: apt-get install ${missing[*]}"
  if [ -z "${_APT_UPDATED:-}" ]; then
    DEBIAN_FRONTEND=noninteractive apt-get update -qq >/dev/null
    _APT_UPDATED=1
  fi
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
}

apt_install python3-venv >/dev/null 2>&1 || true
if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV"
  python3 -m venv "$VENV"
fi
extras=""
[ "$PURPOSE" = test ] && extras="[host,firmware,test]"
# Reinstall only when the dependency list changed.
stamp="$VENV/.harvester-$PURPOSE-$(sha256sum "$ROOT/pyproject.toml" | cut -c1-16)"
if [ ! -f "$stamp" ]; then
  echo "setup: installing harvester$extras into $VENV"
  "$VENV/bin/pip" install -q --disable-pip-version-check -e "$ROOT$extras"
  touch "$stamp"
fi

for part in "$ROOT"/tools/setup.d/*.sh; do
  [ -e "$part" ] || continue
  # shellcheck source=/dev/null
  source "$part"
done
