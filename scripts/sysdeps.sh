#!/usr/bin/env bash
# Install the Debian libraries that Qt (PySide6) and SDL (pygame) load at run time, but only
# those that are missing, so a warm machine costs nothing.
#
#   scripts/sysdeps.sh                    before the venv exists: what the offscreen platform needs
#   scripts/sysdeps.sh --python PY        also what PySide6's xcb / wayland / offscreen platform
#                                         plugins need, derived with ldd (app/ui/qt_platform.py)
#   scripts/sysdeps.sh --test [...]       also Xvfb and xdotool, for the test that runs the app on
#                                         a real X server (tests/ui/test_real_display.py)
set -u
cd "$(dirname "$0")/.." || exit 1
command -v apt-get >/dev/null 2>&1 || exit 0
python=""
want=(libgl1 libegl1 libxkbcommon0 libfontconfig1 libdbus-1-3 libglib2.0-0 fonts-dejavu-core)
while [ $# -gt 0 ]; do
  case "$1" in
    --python) python="$2"; shift 2 ;;
    --test) want+=(xvfb xdotool); shift ;;
    *) echo "sysdeps.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
if [ -n "$python" ] && [ -x "$python" ]; then
  # Libraries the platform plugins link against and the loader cannot find (ldd "not found").
  read -r -a derived <<<"$("$python" -m app.ui.qt_platform --missing-packages xcb wayland offscreen 2>/dev/null)"
  want+=("${derived[@]}")
fi
need=()
for pkg in "${want[@]}"; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
[ ${#need[@]} -eq 0 ] && exit 0
echo "Installing system libraries: ${need[*]}"
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
if [ -n "$SUDO" ] && ! command -v sudo >/dev/null 2>&1; then
  echo "cannot install without root; run as root: apt-get install -y ${need[*]}" >&2
  exit 0
fi
$SUDO apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null \
  || echo "could not install ${need[*]}; install them with: $SUDO apt-get install -y ${need[*]}" >&2
exit 0
