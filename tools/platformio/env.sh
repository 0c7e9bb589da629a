# Sourced (by tools/platformio/pio, the set-up and the tests): points PlatformIO at the
# project-local core directory, where the set-up registered the offline stand-ins, and keeps it
# from calling home (each failed registry request costs 60 s on these machines).
_hv_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
export PLATFORMIO_CORE_DIR="${PLATFORMIO_CORE_DIR:-$_hv_root/.pio-core}"
export PLATFORMIO_DISABLE_UPGRADE_CHECK=true
export PLATFORMIO_SETTING_ENABLE_TELEMETRY=no
export PLATFORMIO_SETTING_CHECK_PLATFORMIO_INTERVAL=36500
export PLATFORMIO_SETTING_CHECK_PRUNE_SYSTEM_THRESHOLD=0
unset _hv_root
