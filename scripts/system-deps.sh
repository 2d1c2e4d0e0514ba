#!/usr/bin/env bash
# Installs the Debian packages the program needs (a virtual X screen, the GL and xcb libraries
# PyQt5 and VTK load, ffmpeg), only when something is missing. `system-deps.sh test` adds what
# only the tests use: Blender (+ the numpy its glTF importer needs) and Chromium, the independent
# readers of the glTF and the page, and Node.js/npm for the Khronos validator.
# When another apt or dpkg process (unattended-upgrades, a second terminal) holds the dpkg lock,
# apt waits for it up to DPKG_LOCK_WAIT_S seconds (default 600) instead of failing at once.
set -euo pipefail
pkgs=(xvfb xauth libxcb-icccm4 libxcb-keysyms1 libxcb-xinerama0 libxcb-image0 libxcb-render-util0
      libxkbcommon-x11-0 libgl1 libegl1 libglu1-mesa ffmpeg)
if [[ ${1:-} == test ]]; then
  pkgs+=(blender python3-numpy chromium)
  # Node.js may come from elsewhere (its own npm included): ask Debian only when npm is missing.
  command -v npm >/dev/null || pkgs+=(nodejs npm)
fi
wait_s="${DPKG_LOCK_WAIT_S:-600}"
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[[ ${#missing[@]} -eq 0 ]] && exit 0
if [[ $(id -u) -eq 0 ]]; then SUDO=""; elif command -v sudo >/dev/null; then SUDO="sudo"; else
  echo "medideform needs these Debian packages: ${missing[*]} (install them as root)" >&2; exit 1
fi
echo "installing Debian packages: ${missing[*]} (waiting up to ${wait_s} s for the dpkg lock if another apt runs)"
lock=(-o "DPkg::Lock::Timeout=${wait_s}")
$SUDO apt-get "${lock[@]}" update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get "${lock[@]}" install -y -qq "${missing[@]}" >/dev/null
