#!/usr/bin/env node
// Runs the Khronos glTF validator (npm package gltf-validator) on each file given and prints one
// JSON line per file: {"file": f, "errors": n, "warnings": n, "infos": n, "messages": [...]}
// (messages lists errors and warnings). Exit code: 0 = no file has errors, 1 = some file has
// errors, 2 = the validator could not run.
// Usage: node validate_gltf.js <file.glb|file.gltf>...  (finds the package through NODE_PATH or
// the usual node_modules lookup).
'use strict';
const fs = require('fs');
const path = require('path');

let validator;
try {
  validator = require('gltf-validator');
} catch (e) {
  console.log(JSON.stringify({ error: 'gltf-validator not found: ' + e.message }));
  process.exit(2);
}

const files = process.argv.slice(2);
if (files.length === 0) {
  console.log(JSON.stringify({ error: 'usage: validate_gltf.js <file>...' }));
  process.exit(2);
}

async function check(file) {
  const bytes = new Uint8Array(fs.readFileSync(file));
  const report = await validator.validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 200,
    externalResourceFunction: (uri) =>
      new Promise((resolve, reject) => {
        fs.readFile(path.resolve(path.dirname(file), decodeURIComponent(uri)), (err, data) =>
          err ? reject(err.toString()) : resolve(new Uint8Array(data)));
      }),
  });
  const issues = report.issues;
  const messages = issues.messages
    .filter((m) => m.severity <= 1)
    .map((m) => `${m.severity === 0 ? 'error' : 'warning'} ${m.code} ${m.pointer || ''}: ${m.message}`);
  console.log(JSON.stringify({
    file, errors: issues.numErrors, warnings: issues.numWarnings, infos: issues.numInfos, messages,
  }));
  return issues.numErrors;
}

(async () => {
  let failed = 0;
  for (const f of files) {
    try {
      if ((await check(f)) > 0) failed++;
    } catch (e) {
      console.log(JSON.stringify({ file: f, error: String(e) }));
      process.exit(2);
    }
  }
  process.exit(failed === 0 ? 0 : 1);
})();
