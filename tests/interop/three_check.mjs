#!/usr/bin/env node
// Opens GLB files in three.js (GLTFLoader + AnimationMixer) inside headless Chromium driven by
// playwright-core, and reports per file what a three.js user would see: whether it loads, the
// skinned meshes and bones, how many pixels of the rendered model differ from the background,
// and how much the bone matrices and the image change across the clip's times.
//
// Usage: node three_check.mjs [--modules DIR] [--chromium PATH] [--size N] [--shots DIR]
//                             [[--clip I] [--times t0,t1,...] [--frames N] [--positions] file.glb]...
//   (--clip, --times, --frames and --positions apply to the files after them, until changed)
//   --modules   the node_modules holding `three` and `playwright-core` (default: $PUP_NODE_MODULES,
//               else the nearest node_modules above the working directory)
//   --chromium  the browser (default: $PUP_CHROMIUM, else /usr/bin/chromium, chromium-browser, ...)
//   --times     seconds to pose the clip at (default or `auto`: --frames evenly spaced over the
//               clip, 5)
//   --positions also print every skinned vertex (world space, as three.js skins it) at each time
//               (--no-positions: not)
//   --shots     write each rendered frame as DIR/<file stem>_<k>.png
// Output, one line each:
//   R {json}                  the summary of a file (flat fields; "error" when it did not load)
//   F <file#> <k> {json}      frame k: t, nonbg, coverage, changed, bone_delta
//   P <file#> <k> <t> x y z x y z ...   with --positions
// Exit codes: 0 every file was examined (the caller judges the numbers), 2 the harness failed,
// 4 skipped: the browser or an npm package is missing.
import fs from 'node:fs';
import path from 'node:path';
import { createRequire } from 'node:module';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const args = process.argv.slice(2);
const opt = { files: [], per: [], size: 256, clip: 0, frames: 5, times: null, positions: false, shots: null };
for (let i = 0; i < args.length; i++) {
  const a = args[i];
  const val = () => {
    if (i + 1 >= args.length) fail(`${a} needs a value`);
    return args[++i];
  };
  if (a === '--modules') opt.modules = val();
  else if (a === '--chromium') opt.chromium = val();
  else if (a === '--size') opt.size = parseInt(val(), 10);
  else if (a === '--clip') opt.clip = parseInt(val(), 10);
  else if (a === '--frames') opt.frames = parseInt(val(), 10);
  else if (a === '--times') {
    const v = val();
    opt.times = v === 'auto' ? null : v.split(',').map(Number);
  }
  else if (a === '--positions') opt.positions = true;
  else if (a === '--no-positions') opt.positions = false;
  else if (a === '--shots') opt.shots = val();
  else if (a.startsWith('--')) fail(`unknown option ${a}`);
  else {
    // Options are sticky: each file takes the values given before it.
    opt.files.push(path.resolve(a));
    opt.per.push({ clip: opt.clip, frames: opt.frames, times: opt.times, positions: opt.positions });
  }
}

function fail(msg) {
  console.log('R ' + JSON.stringify({ harness_error: msg }));
  process.exit(2);
}
function skip(msg) {
  console.log('R ' + JSON.stringify({ skip: msg }));
  process.exit(4);
}

function findModules() {
  if (opt.modules) return path.resolve(opt.modules);
  if (process.env.PUP_NODE_MODULES) return path.resolve(process.env.PUP_NODE_MODULES);
  for (let d = process.cwd(); ; d = path.dirname(d)) {
    if (fs.existsSync(path.join(d, 'node_modules', 'three'))) return path.join(d, 'node_modules');
    if (path.dirname(d) === d) return null;
  }
}
function findChromium() {
  const named = opt.chromium || process.env.PUP_CHROMIUM;
  if (named) return fs.existsSync(named) ? named : null;  // a browser asked for by name, or none
  const list = ['/usr/bin/chromium', '/usr/bin/chromium-browser', '/usr/bin/google-chrome', '/usr/bin/google-chrome-stable'];
  return list.find((p) => fs.existsSync(p)) || null;
}

if (opt.files.length === 0) fail('no input files');
const modules = findModules();
if (!modules || !fs.existsSync(path.join(modules, 'three', 'build', 'three.module.js')))
  skip('npm package three not found (npm install --prefix <build> three)');
let chromium;
try {
  chromium = createRequire(path.join(modules, 'noop.js'))('playwright-core').chromium;
} catch (e) {
  skip('npm package playwright-core not found (npm install --prefix <build> playwright-core)');
}
const exe = findChromium();
if (!exe) skip('no Chromium executable (apt-get install chromium, or set PUP_CHROMIUM)');

const origin = 'http://pup.test';
const types = { '.js': 'text/javascript', '.mjs': 'text/javascript', '.html': 'text/html', '.glb': 'model/gltf-binary',
  '.json': 'application/json', '.png': 'image/png', '.jpg': 'image/jpeg', '.bin': 'application/octet-stream' };

// Everything is served from memory/disk by a route on a fake origin: no server, no file:// CORS.
function resolveUrl(url) {
  const u = new URL(url);
  if (u.origin !== origin) return null;
  const p = decodeURIComponent(u.pathname);
  if (p === '/index.html') return path.join(here, 'three_page.html');
  if (p.startsWith('/three/')) return path.join(modules, 'three', path.normalize(p.slice(7)));
  const m = /^\/model\/(\d+)\/(.*)$/.exec(p);
  if (m) {
    const f = opt.files[+m[1]];
    return m[2] === 'model.glb' ? f : path.join(path.dirname(f), path.normalize(m[2]));
  }
  return null;
}

const t0 = Date.now();
let browser;
try {
  browser = await chromium.launch({
    executablePath: exe,
    headless: true,
    args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist',
      '--disable-dev-shm-usage'],
  });
} catch (e) {
  fail('could not launch ' + exe + ': ' + String(e.message || e).split('\n')[0]);
}
let code = 0;
try {
  const page = await browser.newPage({ viewport: { width: opt.size, height: opt.size } });
  let messages = [];
  page.on('console', (m) => {
    if (m.type() === 'warning' || m.type() === 'error') messages.push(`${m.type()}: ${m.text()}`);
  });
  page.on('pageerror', (e) => messages.push('pageerror: ' + String(e.message || e)));
  await page.route(origin + '/**', async (route) => {
    const f = resolveUrl(route.request().url());
    if (!f || !fs.existsSync(f) || !fs.statSync(f).isFile()) return route.fulfill({ status: 404, body: 'not found' });
    return route.fulfill({ status: 200, body: fs.readFileSync(f),
      headers: { 'content-type': types[path.extname(f).toLowerCase()] || 'application/octet-stream' } });
  });
  await page.goto(origin + '/index.html');
  await page.waitForFunction(() => window.pupReady === true, null, { timeout: 20000 });
  const launchMs = Date.now() - t0;
  for (let n = 0; n < opt.files.length; n++) {
    const file = opt.files[n];
    messages = [];
    const start = Date.now();
    const r = await page.evaluate(([url, o]) => window.pupCheck(url, o),
      [`${origin}/model/${n}/model.glb`, { size: opt.size, shots: !!opt.shots, ...opt.per[n] }]);
    const frames = r.frames || [];
    delete r.frames;
    frames.forEach((f, k) => {
      if (f.png && opt.shots) {
        fs.mkdirSync(opt.shots, { recursive: true });
        const stem = path.basename(file, path.extname(file));
        fs.writeFileSync(path.join(opt.shots, `${stem}_${k}.png`), Buffer.from(f.png.split(',')[1], 'base64'));
      }
      const { positions, png, ...rest } = f;
      console.log(`F ${n} ${k} ${JSON.stringify(rest)}`);
      if (positions) console.log(`P ${n} ${k} ${f.t} ${positions.map((x) => x.toPrecision(7)).join(' ')}`);
    });
    console.log('R ' + JSON.stringify({ file, ...r, messages, ms: Date.now() - start, launch_ms: n === 0 ? launchMs : 0 }));
  }
} catch (e) {
  console.log('R ' + JSON.stringify({ harness_error: String(e.message || e).split('\n')[0] }));
  code = 2;
} finally {
  await browser.close();
}
process.exit(code);
