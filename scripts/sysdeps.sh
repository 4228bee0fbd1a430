#!/usr/bin/env bash
# Install the Debian libraries that Qt's offscreen platform (PySide6) and SDL (pygame)
# load at run time, but only those that are missing, so a warm machine costs nothing.
set -u
command -v apt-get >/dev/null 2>&1 || exit 0
need=()
for pkg in libgl1 libegl1 libxkbcommon0 libfontconfig1 libdbus-1-3 libglib2.0-0 fonts-dejavu-core; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
[ ${#need[@]} -eq 0 ] && exit 0
echo "Installing system libraries: ${need[*]}"
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
$SUDO apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
