#!/usr/bin/env node
// Validate glTF/GLB files with the Khronos glTF-Validator (npm package gltf-validator).
// Usage: node tools/validate_gltf.js FILE... ; prints one JSON report per line, exits 0.
'use strict';
const fs = require('fs');
const path = require('path');
const validator = require('gltf-validator');

async function validate(file) {
  const bytes = new Uint8Array(fs.readFileSync(file));
  const report = await validator.validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 200,
    // Never resolve external resources: our files are self-contained by construction.
    externalResourceFunction: (uri) => Promise.reject(new Error(`external resource ${uri} refused`)),
  });
  return { file, ...report };
}

(async () => {
  for (const file of process.argv.slice(2)) {
    try {
      process.stdout.write(JSON.stringify(await validate(file)) + '\n');
    } catch (err) {
      process.stdout.write(JSON.stringify({ file, fatal: String(err) }) + '\n');
    }
  }
})();
