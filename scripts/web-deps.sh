#!/usr/bin/env bash
# Installs the npm packages of web/ (three.js, esbuild, the Khronos glTF validator) from its lock
# file, only when the lock changed since the last install. The tests use the validator and
# rebuild the viewer bundle; the program itself needs neither (it ships the bundle).
set -euo pipefail
cd "$(dirname "$0")/../web"
if ! command -v npm >/dev/null; then
  echo "medideform's tests need npm (Debian packages nodejs and npm)" >&2; exit 1
fi
stamp=node_modules/.medideform-lock
if [[ -f $stamp ]] && cmp -s package-lock.json "$stamp"; then exit 0; fi
echo "installing npm packages of web/ (package-lock.json)"
npm ci --no-audit --no-fund --loglevel=error
cp package-lock.json "$stamp"
