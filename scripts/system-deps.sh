#!/usr/bin/env bash
# Installs the Debian packages the program and its tests need (a virtual X screen, the GL and xcb
# libraries PyQt5 and VTK load, ffmpeg; for the glTF/page tests: Blender (+ the numpy its glTF
# importer needs), Chromium, Node.js and npm), only when something is missing.
set -euo pipefail
pkgs=(xvfb xauth libxcb-icccm4 libxcb-keysyms1 libxcb-xinerama0 libxcb-image0 libxcb-render-util0
      libxkbcommon-x11-0 libgl1 libegl1 libglu1-mesa ffmpeg blender python3-numpy chromium)
# Node.js may come from elsewhere (its own npm included): ask Debian only when npm is missing.
command -v npm >/dev/null || pkgs+=(nodejs npm)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[[ ${#missing[@]} -eq 0 ]] && exit 0
if [[ $(id -u) -eq 0 ]]; then SUDO=""; elif command -v sudo >/dev/null; then SUDO="sudo"; else
  echo "medideform needs these Debian packages: ${missing[*]} (install them as root)" >&2; exit 1
fi
echo "installing Debian packages: ${missing[*]}"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
