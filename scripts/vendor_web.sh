#!/usr/bin/env bash
# Copy the three.js modules the web page imports from node_modules/three into api/static/vendor/,
# following their relative imports, so the page needs no CDN at run time. Idempotent: files are
# rewritten only when their content changed. Needs `npm ci` (or `npm install`) to have run.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SRC="$ROOT/node_modules/three"
DEST="$ROOT/api/static/vendor/three"

if [ ! -f "$SRC/build/three.module.js" ]; then
  echo "vendor_web: $SRC is missing; run 'npm ci' in $ROOT first" >&2
  exit 1
fi

# Entry points, relative to node_modules/three. The bare specifier 'three' is mapped to
# build/three.module.js by the import map in index.html.
ENTRIES=(
  build/three.module.js
  examples/jsm/loaders/GLTFLoader.js
  examples/jsm/loaders/OBJLoader.js
  examples/jsm/loaders/PLYLoader.js
  examples/jsm/controls/OrbitControls.js
)

SRC="$SRC" DEST="$DEST" node --input-type=module - "${ENTRIES[@]}" <<'JS'
import fs from 'node:fs';
import path from 'node:path';

const src = process.env.SRC;
const dest = process.env.DEST;
// Static imports and re-exports: `import ... from './x.js'`, `export ... from './x.js'`, `import './x.js'`.
const importPattern = /(?:^|[\s;])(?:import|export)\s*(?:[^'";]*?\sfrom\s*)?['"](\.{1,2}\/[^'"]+)['"]/g;

const seen = new Set();
const queue = process.argv.slice(2);
let written = 0;
while (queue.length) {
  const rel = path.normalize(queue.pop());
  if (seen.has(rel)) continue;
  seen.add(rel);
  const text = fs.readFileSync(path.join(src, rel), 'utf8');
  for (const match of text.matchAll(importPattern)) {
    queue.push(path.join(path.dirname(rel), match[1]));
  }
  const target = path.join(dest, rel);
  if (!fs.existsSync(target) || fs.readFileSync(target, 'utf8') !== text) {
    fs.mkdirSync(path.dirname(target), { recursive: true });
    fs.writeFileSync(target, text);
    written += 1;
  }
}
fs.copyFileSync(path.join(src, 'LICENSE'), path.join(dest, 'LICENSE'));
const version = JSON.parse(fs.readFileSync(path.join(src, 'package.json'), 'utf8')).version;
fs.writeFileSync(path.join(dest, 'VERSION'), version + '\n');
console.log(`vendor_web: three ${version}: ${seen.size} modules (${written} updated) in ${dest}`);
JS
