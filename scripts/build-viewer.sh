#!/usr/bin/env bash
# Rebuilds medideform/viewer/three-viewer.min.js (three.js + GLTFLoader + OrbitControls as one
# script) from the npm packages locked in web/, and copies three.js's licence beside it.
# Run it after changing web/package.json or web/src; tests/io/test_page.py checks that the
# committed bundle is exactly what this script builds.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/web-deps.sh"
out="${1:-$root/medideform/viewer/three-viewer.min.js}"
cd "$root/web"
version=$(node -p "JSON.parse(require('fs').readFileSync('node_modules/three/package.json')).version")
./node_modules/.bin/esbuild src/viewer-lib.js --bundle --minify --format=iife \
  --global-name=MDV --target=es2020 --legal-comments=none --log-level=warning \
  --banner:js="/* three.js $version (MIT licence: THREE-LICENSE.txt), GLTFLoader and OrbitControls from its examples, bundled by scripts/build-viewer.sh */" \
  --outfile="$out"
cp node_modules/three/LICENSE "$(dirname "$out")/THREE-LICENSE.txt"
