#!/usr/bin/env bash
# Registers the offline stand-ins in the project-local PlatformIO core directory:
#   tool-scons (starts the pip-installed SCons), the platforms `atmelavr` and `native`.
# Idempotent and quick when already done. Links record absolute paths, so a moved or fresh
# clone registers again (the stamp holds the path and a hash of the stand-ins).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
# shellcheck source=/dev/null
source "$here/env.sh"
core="$PLATFORMIO_CORE_DIR"
pio="$root/.venv/bin/pio"
digest="$( (echo "$here"; find "$here" -type f -not -name '*.pyc' | sort | xargs cat) | sha256sum | cut -c1-16)"
stamp="$core/.harvester-standins-$digest"
[ -f "$stamp" ] && exit 0
mkdir -p "$core/packages" "$core/platforms"
rm -f "$core"/.harvester-standins-*

# tool-scons: PlatformIO asks for platformio/tool-scons@~4.41101.0 (its .piopm names the owner).
scons_dir="$core/packages/tool-scons"
rm -rf "$scons_dir"
cp -r "$here/tool-scons" "$scons_dir"
cat > "$scons_dir/.piopm" <<JSON
{"type": "tool", "name": "tool-scons", "version": "4.41101.0",
 "spec": {"owner": "platformio", "id": null, "name": "tool-scons", "requirements": null, "uri": null}}
JSON

for platform in atmelavr native; do
  "$pio" pkg uninstall -g -p "symlink://$here/$platform" >/dev/null 2>&1 || true
  rm -f "$core/platforms/$platform.pio-link"
  "$pio" pkg install -g -p "symlink://$here/$platform" >/dev/null
done
touch "$stamp"
