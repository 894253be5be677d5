#!/usr/bin/env bash
# Rebuild src/twistcap/data/report/three.min.js from the npm registry's three.js (versions pinned
# in package.json here): one classic script defining the global THREE, for the run report.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="$here/../../src/twistcap/data/report"
cd "$here"
npm install --no-audit --no-fund --silent
version="$(node -p 'require("three/package.json").version')"
./node_modules/.bin/esbuild three_entry.js --bundle --minify --format=iife --global-name=THREE \
  --legal-comments=none --outfile="$out/three.min.js" \
  --banner:js="/* three.js $version (npm: three), with OrbitControls and GLTFLoader from its addons, bundled by tools/js/build_three.sh. MIT licence: LICENSE.three.md beside this file. */"
