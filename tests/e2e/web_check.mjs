// Drives the web page in headless Chromium (playwright-core, Debian's /usr/bin/chromium) through
// one user session and prints what it observed as one JSON line; tests/e2e/test_web.py starts
// the servers, runs this and asserts on the result.
//
// Config (JSON in $WEB_CHECK_CONFIG): baseUrl, apiKey, drawing, invalidUpload, prompt,
// misreadPrompt, options {frames, fps, iterations, renderSize, supersample}, maxUploadBytes,
// outDir, jobTimeoutMs, chromium, clips (a list of {name, prompt} submitted through the API),
// meshClips {glb, clips} (a rigged GLB uploaded with those clips, last).

import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';

const config = JSON.parse(process.env.WEB_CHECK_CONFIG);
const DESKTOP = { width: 1280, height: 900 };
const PHONE = { width: 390, height: 844 };
const result = { console: [], pageErrors: [], steps: [] };
const workDir = fs.mkdtempSync(path.join(os.tmpdir(), 's2m-web-check-'));

function step(name) {
  result.steps.push({ name, at: Date.now() });
  process.stderr.write(`web_check: ${name}\n`);
}

async function launch() {
  const userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), 's2m-chromium-'));
  const context = await chromium.launchPersistentContext(userDataDir, {
    executablePath: config.chromium || '/usr/bin/chromium',
    headless: true,
    viewport: DESKTOP,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync',
      '--autoplay-policy=no-user-gesture-required'],
  });
  return { context, userDataDir };
}

function watchConsole(page) {
  page.on('console', (message) => {
    if (message.type() === 'error' || message.type() === 'warning') {
      result.console.push({ type: message.type(), text: message.text(), url: message.location().url || '' });
    }
  });
  page.on('pageerror', (error) => result.pageErrors.push(String(error.stack || error)));
}

/** Ids (or tag names) of the elements Tab visits, starting from the top of the page. */
async function tabOrder(page, presses) {
  await page.evaluate(() => { if (document.activeElement) document.activeElement.blur(); window.scrollTo(0, 0); });
  await page.mouse.click(1, 1);
  const seen = [];
  for (let i = 0; i < presses; i++) {
    await page.keyboard.press('Tab');
    seen.push(await page.evaluate(() => {
      const el = document.activeElement;
      if (!el) return '';
      return el.id || (el.dataset.index != null ? `joint-${el.dataset.index}` : `${el.tagName.toLowerCase()}.${el.getAttribute('class') || ''}`);
    }));
  }
  return seen;
}

/** Before any key: the welcome says what you get, and the three example results play. */
async function firstVisit(page) {
  step('first visit');
  await page.waitForFunction(() => document.querySelectorAll('#gallery .viewer[data-state="ready"]').length === 3,
    null, { timeout: 30000 }).catch(() => {});
  result.firstVisit = await page.evaluate(() => ({
    welcomeVisible: !document.querySelector('#welcome').hidden,
    text: document.querySelector('.welcome-text').textContent.replace(/\s+/g, ' ').trim(),
    examples: [...document.querySelectorAll('#gallery .gallery-item')].map((item) => ({
      name: item.dataset.example, prompt: item.querySelector('.gallery-prompt').textContent,
      state: item.querySelector('.viewer').dataset.state, clipCount: item.querySelector('.viewer').dataset.clipCount,
    })),
    keyHint: document.querySelector('#api-key-state').textContent,
    iterationsPlaceholder: document.querySelector('#opt-iterations').placeholder,
    uploadLimit: document.querySelector('#upload-limit').textContent,
  }));
  // The examples play: their clocks advance, and two pictures of the running dog differ.
  const times = () => page.evaluate(() => [...document.querySelectorAll('#gallery .viewer')].map((v) => Number(v.dataset.time)));
  result.firstVisit.timesA = await times();
  const dog = page.locator('#gallery .viewer >> nth=1');
  await dog.screenshot({ path: path.join(config.outDir, 'example-a.png') });
  await page.waitForTimeout(450);
  await dog.screenshot({ path: path.join(config.outDir, 'example-b.png') });
  result.firstVisit.timesB = await times();
  await page.screenshot({ path: path.join(config.outDir, 'first-visit-desktop.png'), fullPage: true });
  await page.setViewportSize(PHONE);
  await page.waitForTimeout(400);
  await page.screenshot({ path: path.join(config.outDir, 'first-visit-phone.png'), fullPage: true });
  result.firstVisit.phoneScroll = await page.evaluate(() => [document.documentElement.scrollWidth, document.documentElement.clientWidth]);
  await page.setViewportSize(DESKTOP);
  // "Use this prompt" copies the example's prompt into the form.
  await page.click('#gallery .gallery-use >> nth=1');
  result.firstVisit.usedPrompt = await page.inputValue('#prompt');
  await page.fill('#prompt', '');
}

/** A wrong key is refused and not kept; the right one is. */
async function checkKeys(page) {
  step('keys');
  await page.fill('#api-key', 'not-a-real-key');
  await page.click('#key-save');
  await page.waitForFunction(() => document.querySelector('#api-key-error').textContent !== '', null, { timeout: 10000 });
  result.wrongKey = await page.evaluate(() => ({
    error: document.querySelector('#api-key-error').textContent,
    state: document.querySelector('#api-key-state').textContent,
    stored: localStorage.getItem('sketch2motion.apiKey'),
    invalid: document.querySelector('#api-key').getAttribute('aria-invalid'),
  }));
  await page.fill('#api-key', config.apiKey);
  await page.click('#key-save');
  await page.waitForFunction(() => document.querySelector('#api-key-state').textContent.startsWith('Saved'), null, { timeout: 10000 });
  result.rightKey = await page.evaluate(() => ({
    state: document.querySelector('#api-key-state').textContent,
    stored: localStorage.getItem('sketch2motion.apiKey'),
  }));
}

/** A PDF, a text file and a file over the limit are refused before anything is sent. */
async function checkUploads(page) {
  step('upload checks');
  const posts = [];
  const count = (request) => { if (request.method() === 'POST') posts.push(request.url()); };
  page.on('request', count);
  result.uploadChecks = {};
  const files = {
    pdf: { name: 'drawing.pdf', mimeType: 'application/pdf', buffer: Buffer.from('%PDF-1.4\n%fake\n') },
    text: { name: 'notes.txt', mimeType: 'text/plain', buffer: Buffer.from('a dog running') },
    large: path.join(workDir, 'huge.png'),
  };
  // A file on disk (sparse: no bytes to write), which the browser reads in place: a buffer this
  // large would have to travel through the DevTools protocol.
  fs.closeSync(fs.openSync(files.large, 'w'));
  fs.truncateSync(files.large, config.maxUploadBytes + 1024 * 1024);
  await page.fill('#prompt', 'a dog running');
  for (const [name, file] of Object.entries(files)) {
    await page.setInputFiles('#upload', file);
    const shown = await page.textContent('#upload-error');
    await page.click('#submit');
    await page.waitForTimeout(200);
    result.uploadChecks[name] = {
      shown, afterSubmit: await page.textContent('#upload-error'),
      code: await page.getAttribute('#upload-error', 'data-code'),
      previewHidden: await page.evaluate(() => document.querySelector('#upload-preview').hidden),
      focused: await page.evaluate(() => document.activeElement && document.activeElement.id),
    };
  }
  page.off('request', count);
  result.uploadChecks.posts = posts.length;
  await page.setInputFiles('#upload', []);
  await page.fill('#prompt', '');
}

async function submitInvalid(page) {
  step('invalid upload');
  await page.setInputFiles('#upload', config.invalidUpload);
  await page.click('.chip >> nth=0');
  await page.click('#submit');
  await page.waitForFunction(() => document.querySelector('#upload-error').textContent.trim() !== ''
    || document.querySelector('#form-error').textContent.trim() !== '', null, { timeout: 20000 });
  result.invalid = await page.evaluate(() => ({
    uploadError: document.querySelector('#upload-error').textContent.trim(),
    uploadErrorCode: document.querySelector('#upload-error').dataset.code || '',
    formError: document.querySelector('#form-error').textContent.trim(),
    ariaInvalid: document.querySelector('#upload').getAttribute('aria-invalid'),
    focused: document.activeElement && document.activeElement.id,
    jobCards: document.querySelectorAll('#jobs .job').length,
  }));

  step('option out of range');
  await page.setInputFiles('#upload', config.drawing);
  await page.click('#advanced summary');
  await page.fill('#opt-frames', String(config.badFrames));
  await page.click('#submit');
  await page.waitForFunction(() => document.querySelector('#opt-frames-error').textContent.trim() !== ''
    || document.querySelector('#form-error').textContent.trim() !== '', null, { timeout: 20000 });
  result.invalidOption = await page.evaluate(() => ({
    framesError: document.querySelector('#opt-frames-error').textContent.trim(),
    framesErrorCode: document.querySelector('#opt-frames-error').dataset.code || '',
    formError: document.querySelector('#form-error').textContent.trim(),
    ariaInvalid: document.querySelector('#opt-frames').getAttribute('aria-invalid'),
    focused: document.activeElement && document.activeElement.id,
    jobCards: document.querySelectorAll('#jobs .job').length,
  }));
  await page.fill('#opt-frames', '');
  await page.click('#advanced summary');   // closed again, as a fresh visitor would find it
}

async function fillOptions(page) {
  if (!await page.evaluate(() => document.querySelector('#advanced').open)) await page.click('#advanced summary');
  const values = {
    '#opt-frames': config.options.frames, '#opt-fps': config.options.fps,
    '#opt-iterations': config.options.iterations, '#opt-render-size': config.options.renderSize,
    '#opt-supersample': config.options.supersample,
  };
  for (const [selector, value] of Object.entries(values)) {
    if (value != null) await page.fill(selector, String(value));
  }
}

/** Press Animate; resolves to the id of the job card that appears. */
async function submitJob(page) {
  const before = await page.evaluate(() => [...document.querySelectorAll('#jobs .job')].map((card) => card.dataset.jobId));
  await page.click('#submit');
  const handle = await page.waitForFunction((known) => {
    const card = [...document.querySelectorAll('#jobs .job')].find((c) => !known.includes(c.dataset.jobId));
    return card ? card.dataset.jobId : null;
  }, before, { timeout: 30000 });
  const jobId = await handle.jsonValue();
  step(`job ${jobId} created`);
  return jobId;
}

/** Record the job card's states until the viewer shows this job's result or the job fails. */
async function followJob(page, jobId) {
  const seen = { statuses: [], stages: [], transports: [], messages: [], maxRunningFraction: 0 };
  const deadline = Date.now() + config.jobTimeoutMs;
  for (;;) {
    const snapshot = await page.evaluate((id) => {
      const card = document.querySelector(`#jobs .job[data-job-id="${id}"]`);
      const running = card.querySelector('.stage[data-state="running"] progress');
      const viewer = document.querySelector('#viewer').dataset;
      return {
        status: card.dataset.status, stage: card.dataset.stage, transport: card.dataset.transport || '',
        message: card.querySelector('.job-message').textContent,
        error: card.querySelector('.job-error').textContent,
        runningFraction: running ? Number(running.value) : 0,
        viewer: viewer.jobId === id ? viewer.state : 'other',
      };
    }, jobId);
    for (const [key, list] of [['status', 'statuses'], ['stage', 'stages'], ['transport', 'transports'], ['message', 'messages']]) {
      if (snapshot[key] && seen[list][seen[list].length - 1] !== snapshot[key]) seen[list].push(snapshot[key]);
    }
    seen.maxRunningFraction = Math.max(seen.maxRunningFraction, snapshot.runningFraction);
    if (snapshot.viewer === 'ready' || snapshot.viewer === 'error' || ['failed', 'canceled'].includes(snapshot.status)) {
      seen.final = snapshot;
      break;
    }
    if (Date.now() > deadline) {
      seen.final = { ...snapshot, timedOut: true };
      break;
    }
    await page.waitForTimeout(150);
  }
  seen.messages = seen.messages.slice(0, 40);
  step(`job ended: ${JSON.stringify(seen.final)}`);
  return { id: jobId, ...seen };
}

/** Upload the drawing with small options and follow the job (over server-sent events). */
async function submitValid(page) {
  step('valid upload');
  await page.setInputFiles('#upload', config.drawing);
  await page.waitForFunction(() => {
    const img = document.querySelector('#preview-image');
    return !img.hidden && img.complete && img.naturalWidth > 0;
  }, null, { timeout: 10000 });
  result.preview = await page.evaluate(() => {
    const img = document.querySelector('#preview-image');
    return { width: img.naturalWidth, height: img.naturalHeight, name: document.querySelector('#upload-name').textContent };
  });
  // Draw a crop box over most of the picture: it is sent as options.crop in image pixels.
  await page.locator('#preview-image').scrollIntoViewIfNeeded();
  const picture = await page.locator('#preview-image').boundingBox();
  await page.mouse.move(picture.x + picture.width * 0.05, picture.y + picture.height * 0.05);
  await page.mouse.down();
  await page.mouse.move(picture.x + picture.width * 0.95, picture.y + picture.height * 0.95, { steps: 6 });
  await page.mouse.up();
  const after = await page.locator('#preview-image').boundingBox();
  result.crop = await page.evaluate(([before, moved]) => ({
    before, moved,
    boxHidden: document.querySelector('#crop-box').hidden,
    clearHidden: document.querySelector('#crop-clear').classList.contains('invisible'),
    note: document.querySelector('#crop-note').textContent,
  }), [picture, after]);
  await page.fill('#prompt', config.prompt);
  await fillOptions(page);
  const jobId = await submitJob(page);
  result.job = await followJob(page, jobId);
  return jobId;
}

/** Upload the rigged GLB the first job made, with event streams blocked: the page must poll. */
async function submitMesh(page, glbPath) {
  step('rigged GLB upload, event streams blocked');
  const events = '**/v1/jobs/*/events';
  await page.route(events, (route) => route.abort());
  await page.setInputFiles('#upload', glbPath);
  await page.waitForFunction(() => !document.querySelector('#preview-mesh').hidden
    && document.querySelector('#upload-name').textContent.includes('mesh'), null, { timeout: 15000 });
  await page.waitForTimeout(300);
  result.meshPreview = await page.evaluate(() => ({
    name: document.querySelector('#upload-name').textContent,
    visible: !document.querySelector('#preview-mesh').hidden,
    maskHidden: document.querySelector('#mask-field').hidden,
  }));
  await page.locator('#new-job').screenshot({ path: path.join(config.outDir, 'phone-mesh-preview.png') });
  await page.click('.chip >> nth=4');
  await fillOptions(page);
  const jobId = await submitJob(page);
  result.meshJob = await followJob(page, jobId);
  result.meshJob.viewer = await page.evaluate(() => ({ ...document.querySelector('#viewer').dataset }));
  await page.waitForFunction(() => document.querySelector('#report-summary').children.length > 0, null, { timeout: 10000 }).catch(() => {});
  result.meshJob.interpretation = await readInterpretation(page);
  await page.unroute(events);
}

async function readInterpretation(page) {
  return page.evaluate(() => {
    const facts = {};
    const terms = document.querySelectorAll('#interpretation-facts dt');
    for (const term of terms) facts[term.textContent] = term.nextElementSibling.textContent;
    const summary = {};
    for (const term of document.querySelectorAll('#report-summary dt')) summary[term.textContent] = term.nextElementSibling.textContent;
    const note = document.querySelector('#misread-note');
    return { facts, summary, misreadHidden: note.hidden, misread: note.textContent };
  });
}

/** Speed, auto-rotate, fullscreen, the camera kept above the floor, the canvas's focus ring. */
async function viewerControls(page) {
  step('viewer controls');
  const out = {};
  await page.selectOption('#speed-select', '2');
  out.speed = await page.evaluate(() => document.querySelector('#viewer').dataset.speed);
  await page.selectOption('#speed-select', '1');
  out.clipPickerHidden = await page.evaluate(() => document.querySelector('#clip-field').hidden);
  // Paused, with auto-rotate on, the view still turns.
  await page.evaluate(() => { if (document.querySelector('#play-toggle').getAttribute('aria-pressed') === 'true') document.querySelector('#play-toggle').click(); });
  await page.click('#auto-rotate');
  out.autoRotatePressed = await page.getAttribute('#auto-rotate', 'aria-pressed');
  await page.waitForTimeout(300);
  await page.locator('#viewer').screenshot({ path: path.join(config.outDir, 'rotate-a.png') });
  await page.waitForTimeout(1200);
  await page.locator('#viewer').screenshot({ path: path.join(config.outDir, 'rotate-b.png') });
  await page.click('#auto-rotate');
  // Dragging the view far "under" the floor leaves the camera above it.
  const box = await page.locator('#viewer canvas').boundingBox();
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width / 2, box.y - 600, { steps: 8 });
  await page.mouse.up();
  await page.waitForTimeout(200);
  out.cameraHeight = Number(await page.evaluate(() => document.querySelector('#viewer').dataset.cameraHeight));
  await page.click('#reset-view');
  // The canvas, reached with the keyboard, shows a focus ring.
  await page.focus('#play-toggle');
  await page.keyboard.press('Shift+Tab');
  out.focusRing = await page.evaluate(() => {
    const canvas = document.querySelector('#viewer canvas');
    const style = getComputedStyle(canvas);
    return { focused: document.activeElement === canvas, outline: `${style.outlineStyle} ${style.outlineWidth}` };
  });
  if (out.focusRing.focused) await page.locator('#viewer').screenshot({ path: path.join(config.outDir, 'viewer-focus.png') });
  await page.click('#fullscreen');
  await page.waitForTimeout(400);
  out.fullscreen = await page.evaluate(() => (document.fullscreenElement ? document.fullscreenElement.tagName : null));
  await page.evaluate(() => document.fullscreenElement && document.exitFullscreen());
  await page.waitForTimeout(300);
  result.viewerControls = out;
}

async function inspectResult(page) {
  result.viewer = await page.evaluate(() => ({ ...document.querySelector('#viewer').dataset }));
  if (result.viewer.state !== 'ready') {
    result.resultError = await page.textContent('#result-error');
    return null;
  }
  step('video');
  // The state is read in the same look that finds a decoded frame: readyState can fall back to
  // HAVE_METADATA after it (the short clip loops, and each loop seeks to its start), so a second
  // look may not see the frame the first one found.
  const found = await page.waitForFunction(() => {
    const v = document.querySelector('#preview-video');
    return v.readyState >= 2 && { readyState: v.readyState, duration: v.duration, width: v.videoWidth,
                                  height: v.videoHeight, error: v.error && v.error.message };
  }, null, { timeout: 20000 }).catch(() => null);
  result.video = found ? await found.jsonValue() : await page.evaluate(() => {
    const v = document.querySelector('#preview-video');
    return { readyState: v.readyState, duration: v.duration, width: v.videoWidth, height: v.videoHeight, error: v.error && v.error.message };
  });
  // The test measures how much of this picture the character covers.
  await page.locator('#viewer').screenshot({ path: path.join(config.outDir, 'viewer.png') });

  step('play/pause');
  const clock = () => page.evaluate(() => document.querySelector('#clock').textContent);
  await page.click('#play-toggle');
  const paused = { pressed: await page.getAttribute('#play-toggle', 'aria-pressed'), a: await clock() };
  await page.waitForTimeout(400);
  paused.b = await clock();
  await page.keyboard.press('Enter');   // focus is still on the button: keyboard resumes play
  // Wait for the clock to move, looking at every frame: after a fixed pause it may read the same
  // again, when the short clip has looped round once (or a loaded machine drew no frame yet).
  await page.waitForFunction((stood) => document.querySelector('#clock').textContent !== stood,
    paused.b, { timeout: 5000, polling: 'raf' }).catch(() => {});
  result.playPause = { ...paused, resumedPressed: await page.getAttribute('#play-toggle', 'aria-pressed'), c: await clock() };

  step('scrub');
  // Two poses of the clip: the test checks that the skinned mesh moved between them.
  for (const [fraction, name] of [[0, 'viewer-start.png'], [0.25, 'viewer-quarter.png']]) {
    await page.evaluate((value) => {
      const scrub = document.querySelector('#scrub');
      scrub.value = String(value);
      scrub.dispatchEvent(new Event('input', { bubbles: true }));
    }, fraction);
    await page.waitForTimeout(300);
    await page.locator('#viewer').screenshot({ path: path.join(config.outDir, name) });
  }
  result.scrubbed = { clock: await clock(), pressed: await page.getAttribute('#play-toggle', 'aria-pressed') };
  await page.click('#play-toggle');

  await viewerControls(page);

  step('downloads');
  result.interpretation = await readInterpretation(page);
  result.hash = await page.evaluate(() => window.location.hash);
  result.resultLink = await page.getAttribute('#result-link', 'href');
  result.downloads = await page.evaluate(async () => {
    const out = {};
    for (const link of document.querySelectorAll('#downloads a')) {
      let size = null;
      if (link.dataset.fetched === 'true') size = (await (await fetch(link.href)).blob()).size;
      out[link.id] = { artifact: link.dataset.artifact, download: link.download, size, fetched: link.dataset.fetched };
    }
    return out;
  });
  // A file not fetched yet downloads on the first press, under the prompt's name.
  const lazy = Object.entries(result.downloads).find(([, d]) => d.fetched === 'false');
  if (lazy) {
    const [download] = await Promise.all([page.waitForEvent('download', { timeout: 20000 }), page.click(`#${lazy[0]}`)]);
    result.lazyDownload = { id: lazy[0], suggested: download.suggestedFilename(),
                            size: fs.statSync(await download.path()).size };
  }
  result.summary = await page.evaluate(() => document.querySelector('#report-summary').textContent);
  const glb = await page.evaluate(async () => {
    const bytes = new Uint8Array(await (await fetch(document.getElementById('download-glb').href)).arrayBuffer());
    let text = '';
    for (let i = 0; i < bytes.length; i += 0x8000) text += String.fromCharCode(...bytes.subarray(i, i + 0x8000));
    return btoa(text);
  });
  const glbPath = path.join(workDir, 'downloaded-animation.glb');
  fs.writeFileSync(glbPath, Buffer.from(glb, 'base64'));
  return glbPath;
}

async function phoneSession(page, jobId, glbPath) {
  step('phone width, reload of the job URL');
  await page.setViewportSize(PHONE);
  // The job's URL reopens its result after a reload, without touching anything.
  await page.goto(`${config.baseUrl}#/jobs/${jobId}`);
  await page.reload();
  await page.waitForSelector('body[data-ready="true"]');
  await page.waitForSelector(`#jobs .job[data-job-id="${jobId}"][data-status="succeeded"]`, { timeout: 20000 });
  await page.waitForSelector(`#viewer[data-state="ready"][data-job-id="${jobId}"]`, { timeout: 30000 });
  await page.waitForFunction((id) => {
    const card = document.querySelector(`#jobs .job[data-job-id="${id}"]`);
    const img = card.querySelector('.job-thumb');
    return !img.hidden && img.complete && img.naturalWidth > 0;
  }, jobId, { timeout: 10000 }).catch(() => {});
  result.afterReload = await page.evaluate((id) => {
    const card = document.querySelector(`#jobs .job[data-job-id="${id}"]`);
    const img = card.querySelector('.job-thumb');
    return {
      keyKept: document.querySelector('#api-key').value !== '',
      jobCards: document.querySelectorAll('#jobs .job').length,
      openedJob: document.querySelector('#viewer').dataset.jobId,
      hash: window.location.hash,
      welcomeHidden: document.querySelector('#welcome').hidden,
      thumb: { hidden: img.hidden, width: img.naturalWidth, source: img.dataset.source },
      stageTimes: [...card.querySelectorAll('.stage')].map((item) => [item.dataset.stage, item.querySelector('.stage-time').textContent]),
    };
  }, jobId);
  result.afterReload.keyKept = (await page.inputValue('#api-key')) === config.apiKey;
  await page.waitForFunction(() => document.querySelector('#preview-video').readyState >= 2, null, { timeout: 20000 }).catch(() => {});
  result.phone = await page.evaluate(() => ({
    scrollWidth: document.documentElement.scrollWidth,
    clientWidth: document.documentElement.clientWidth,
    jointCount: document.querySelector('#viewer').dataset.jointCount,
  }));
  await page.waitForTimeout(500);
  await page.evaluate(() => window.scrollTo(0, 0));
  await page.screenshot({ path: path.join(config.outDir, 'phone.png'), fullPage: true });
  await page.locator('#result').screenshot({ path: path.join(config.outDir, 'phone-result.png') });
  if (await page.waitForSelector('#review:not([hidden]) .joint', { timeout: 10000 }).catch(() => null)) {
    await page.locator('#review').screenshot({ path: path.join(config.outDir, 'phone-review.png') });
  }
  await submitMesh(page, glbPath);
  await queueCancelRetryRemove(page);
}

// The cancel flow's jobs optimise this long, so that none ends before it is canceled.
const CANCEL_FLOW_ITERATIONS = 3000;

/** Two jobs at once on a phone: the new card comes into view, the second waits (queued); both
 * are canceled; a canceled job is retried (same input and prompt), then removed. */
async function queueCancelRetryRemove(page) {
  step('queue, cancel, retry, remove');
  await page.evaluate(() => window.scrollTo(0, 0));
  await page.setInputFiles('#upload', config.drawing);
  await page.fill('#prompt', config.prompt);
  // Long optimisations keep both jobs (and the retry) unfinished until they are canceled: a
  // default job can end in a few seconds, before its Cancel button is clicked.
  if (!await page.evaluate(() => document.querySelector('#advanced').open)) await page.click('#advanced summary');
  await page.fill('#opt-iterations', String(CANCEL_FLOW_ITERATIONS));
  const first = await submitJob(page);
  const second = await submitJob(page);
  await page.waitForTimeout(600);   // the smooth scroll
  result.queued = await page.evaluate(([a, b]) => {
    const card = (id) => document.querySelector(`#jobs .job[data-job-id="${id}"]`);
    const rect = card(b).getBoundingClientRect();
    return {
      first: { status: card(a).dataset.status, badge: card(a).querySelector('.badge').textContent,
               message: card(a).querySelector('.job-message').textContent },
      second: { status: card(b).dataset.status, badge: card(b).querySelector('.badge').textContent,
                message: card(b).querySelector('.job-message').textContent },
      inView: rect.top >= 0 && rect.bottom <= window.innerHeight,
    };
  }, [first, second]);
  await page.screenshot({ path: path.join(config.outDir, 'phone-queued.png') });
  for (const id of [second, first]) {
    await page.click(`#jobs .job[data-job-id="${id}"] .job-cancel`);
    await page.waitForSelector(`#jobs .job[data-job-id="${id}"][data-status="canceled"]`, { timeout: 30000 });
  }
  result.canceled = await page.evaluate((id) => {
    const card = document.querySelector(`#jobs .job[data-job-id="${id}"]`);
    return {
      id, status: card.dataset.status, badge: card.querySelector('.badge').textContent,
      cancelHidden: card.querySelector('.job-cancel').hidden, openHidden: card.querySelector('.job-open').hidden,
      retryHidden: card.querySelector('.job-retry').hidden, removeHidden: card.querySelector('.job-remove').hidden,
      announced: document.querySelector('#announcer').textContent,
    };
  }, first);
  const before = await page.evaluate(() => [...document.querySelectorAll('#jobs .job')].map((c) => c.dataset.jobId));
  await page.click(`#jobs .job[data-job-id="${first}"] .job-retry`);
  const retried = await (await page.waitForFunction((known) => {
    const card = [...document.querySelectorAll('#jobs .job')].find((c) => !known.includes(c.dataset.jobId));
    return card ? card.dataset.jobId : null;
  }, before, { timeout: 30000 })).jsonValue();
  await page.click(`#jobs .job[data-job-id="${retried}"] .job-cancel`);
  await page.waitForSelector(`#jobs .job[data-job-id="${retried}"][data-status="canceled"]`, { timeout: 30000 });
  result.retried = { from: first, id: retried, iterations: CANCEL_FLOW_ITERATIONS };
  for (const id of [second, first]) {
    await page.click(`#jobs .job[data-job-id="${id}"] .job-remove`);
    await page.waitForSelector(`#jobs .job[data-job-id="${id}"]`, { state: 'detached', timeout: 10000 });
  }
  result.removed = [second, first];
  result.afterRemove = await page.evaluate(() => [...document.querySelectorAll('#jobs .job')].map((c) => c.dataset.jobId));
}

/** The review step of the first job: the overlay shows its joints over the tinted silhouette; a
 * joint dragged with the mouse, one moved with the keyboard, one dragged by touch and a painted
 * stroke go to a corrections job. */
async function reviewRig(page, context) {
  step('review');
  await page.waitForSelector('#review:not([hidden]) .joint', { timeout: 20000 });
  await page.locator('#review').scrollIntoViewIfNeeded();
  // Joints deep inside the silhouette (the mask canvas is opaque there 12 px around them).
  const picked = await page.evaluate(() => {
    const canvas = document.querySelector('#review-mask');
    const data = canvas.getContext('2d').getImageData(0, 0, canvas.width, canvas.height).data;
    const inside = (x, y) => x >= 0 && y >= 0 && x < canvas.width && y < canvas.height
      && data[(Math.round(y) * canvas.width + Math.round(x)) * 4 + 3] > 127;
    const deep = [...document.querySelectorAll('#review-joints .joint')].filter((mark) => {
      const x = Number(mark.dataset.x); const y = Number(mark.dataset.y);
      for (let a = 0; a < 16; a++) {
        const t = (a / 16) * 2 * Math.PI;
        if (!inside(x + 12 * Math.cos(t), y + 12 * Math.sin(t))) return false;
      }
      return true;
    });
    return {
      joints: document.querySelectorAll('#review-joints .joint').length,
      deep: deep.map((mark) => Number(mark.dataset.index)),
      size: [canvas.width, canvas.height],
      tinted: data.filter((_, i) => i % 4 === 3 && data[i] > 127).length,
      labels: [...document.querySelectorAll('#review-joints .joint-label')].map((t) => t.textContent),
    };
  });
  result.review = { before: picked };
  await page.screenshot({ path: path.join(config.outDir, 'desktop-review.png'), fullPage: false });
  await page.locator('#review').screenshot({ path: path.join(config.outDir, 'review.png') });
  const [mouseJoint, keyJoint, touchJoint] = picked.deep;
  const where = (index) => page.evaluate((i) => {
    const mark = document.querySelector(`#review-joints .joint[data-index="${i}"]`);
    const dot = mark.querySelector('circle').getBoundingClientRect();
    return { x: Number(mark.dataset.x), y: Number(mark.dataset.y), cx: dot.x + dot.width / 2, cy: dot.y + dot.height / 2 };
  }, index);
  const scale = await page.evaluate(() => document.querySelector('#review-image').clientWidth / document.querySelector('#review-mask').width);
  result.review.scale = scale;
  // A crop box can be drawn (and is then undone with the rest of a first try).
  await page.check('input[name="review-tool"][value="crop"]');
  const image = await page.locator('#review-image').boundingBox();
  await page.mouse.move(image.x + image.width * 0.1, image.y + image.height * 0.1);
  await page.mouse.down();
  await page.mouse.move(image.x + image.width * 0.9, image.y + image.height * 0.9, { steps: 4 });
  await page.mouse.up();
  result.review.cropStatus = await page.textContent('#review-status');
  await page.click('#review-undo');
  await page.waitForFunction(() => document.querySelector('#review-status').textContent === 'No changes yet.', null, { timeout: 10000 });
  await page.check('input[name="review-tool"][value="joints"]');
  await page.evaluate(() => document.querySelector('#review-stage').scrollIntoView({ block: 'center' }));
  await page.waitForTimeout(300);
  // Mouse: drag a joint 8 screen pixels to the right.
  const a = await where(mouseJoint);
  await page.mouse.move(a.cx, a.cy);
  await page.mouse.down();
  await page.mouse.move(a.cx + 4, a.cy, { steps: 2 });
  await page.mouse.move(a.cx + 8, a.cy, { steps: 2 });
  await page.mouse.up();
  // Keyboard: focus a joint, arrow keys move it (4 screen pixels up).
  const keyBefore = await where(keyJoint);
  await page.focus(`#review-joints .joint[data-index="${keyJoint}"]`);
  for (let i = 0; i < 4; i++) await page.keyboard.press('ArrowUp');
  const focusedAfterKeys = await page.evaluate(() => document.activeElement.dataset.index);
  await page.keyboard.press('Tab');
  const tabbedTo = await page.evaluate(() => document.activeElement.dataset.index);
  // Touch: a finger drags a third joint 6 screen pixels down (real touch events, via CDP).
  let touch = null;
  if (touchJoint != null) {
    const cdp = await context.newCDPSession(page);
    const c = await where(touchJoint);
    await cdp.send('Input.dispatchTouchEvent', { type: 'touchStart', touchPoints: [{ x: c.cx, y: c.cy }] });
    await cdp.send('Input.dispatchTouchEvent', { type: 'touchMove', touchPoints: [{ x: c.cx, y: c.cy + 3 }] });
    await cdp.send('Input.dispatchTouchEvent', { type: 'touchMove', touchPoints: [{ x: c.cx, y: c.cy + 6 }] });
    await cdp.send('Input.dispatchTouchEvent', { type: 'touchEnd', touchPoints: [] });
    touch = { index: touchJoint, before: c, after: await where(touchJoint) };
  }
  // Paint: a stroke on the torso's edge adds silhouette.
  await page.check('input[name="review-tool"][value="paint"]');
  const p = await where(mouseJoint);
  await page.mouse.move(p.cx, p.cy);
  await page.mouse.down();
  await page.mouse.move(p.cx + 40 * scale, p.cy, { steps: 5 });
  await page.mouse.up();
  result.review.after = {
    mouse: { index: mouseJoint, before: a, after: await where(mouseJoint) },
    key: { index: keyJoint, before: keyBefore, after: await where(keyJoint), focusedAfterKeys, tabbedTo },
    touch,
    status: await page.textContent('#review-status'),
    tinted: await page.evaluate(() => {
      const canvas = document.querySelector('#review-mask');
      const data = canvas.getContext('2d').getImageData(0, 0, canvas.width, canvas.height).data;
      return data.filter((_, i) => i % 4 === 3 && data[i] > 127).length;
    }),
  };
  await page.locator('#review').screenshot({ path: path.join(config.outDir, 'review-edited.png') });
  const before = await page.evaluate(() => [...document.querySelectorAll('#jobs .job')].map((card) => card.dataset.jobId));
  await page.click('#review-submit');
  const created = await page.waitForFunction((known) => {
    const card = [...document.querySelectorAll('#jobs .job')].find((c) => !known.includes(c.dataset.jobId));
    return card ? card.dataset.jobId : (document.querySelector('#review-error').textContent || null);
  }, before, { timeout: 30000 });
  const id = await created.jsonValue();
  result.review.error = await page.textContent('#review-error');
  if (result.review.error) return;
  result.review.job = await followJob(page, id);
}

/** Same character, another prompt: a remix of the shown job with a prompt nobody can read. */
async function remixMisread(page) {
  step('remix, misread prompt');
  await page.fill('#remix-prompt', config.misreadPrompt);
  const before = await page.evaluate(() => [...document.querySelectorAll('#jobs .job')].map((card) => card.dataset.jobId));
  await page.click('#remix-submit');
  const created = await page.waitForFunction((known) => {
    const card = [...document.querySelectorAll('#jobs .job')].find((c) => !known.includes(c.dataset.jobId));
    return card ? card.dataset.jobId : (document.querySelector('#remix-error').textContent || null);
  }, before, { timeout: 30000 });
  const id = await created.jsonValue();
  result.misreadJob = await followJob(page, id);
  result.misreadJob.interpretation = await readInterpretation(page);
  await page.locator('#result').screenshot({ path: path.join(config.outDir, 'desktop-misread.png') });
}

/** Submit a job of several clips through the API (the form sends one prompt), wait for it,
 * open it by its URL and play each clip through the animation picker, with a screenshot at
 * the start and the middle of each. */
async function clipSession(page) {
  step('clips job');
  await page.setViewportSize(DESKTOP);
  const headers = { Authorization: `Bearer ${config.apiKey}` };
  const form = new FormData();
  form.append('sketch', new Blob([fs.readFileSync(config.drawing)], { type: 'image/png' }), 'person.png');
  form.append('clips', JSON.stringify(config.clips));
  form.append('options', JSON.stringify({
    frames: config.options.frames, optimize: { iterations: config.options.iterations },
    render: { size: config.options.renderSize, supersample: config.options.supersample },
  }));
  const response = await fetch(new URL('v1/jobs', config.baseUrl), { method: 'POST', headers, body: form });
  let job = await response.json();
  if (response.status !== 202) throw new Error(`clips job refused: ${response.status} ${JSON.stringify(job)}`);
  step(`clips job ${job.id} created`);
  const deadline = Date.now() + config.jobTimeoutMs;
  while (!['succeeded', 'failed', 'canceled'].includes(job.status) && Date.now() < deadline) {
    await page.waitForTimeout(500);
    job = await (await fetch(new URL(`v1/jobs/${job.id}`, config.baseUrl), { headers })).json();
  }
  const seen = { id: job.id, status: job.status, clips: [] };
  result.clipJob = seen;
  if (job.status !== 'succeeded') return;
  await page.goto(`${config.baseUrl}#/jobs/${job.id}`);
  await page.waitForSelector('body[data-ready="true"]', { timeout: 20000 });
  await page.waitForFunction((id) => {
    const viewer = document.querySelector('#viewer').dataset;
    return viewer.jobId === id && viewer.state === 'ready';
  }, job.id, { timeout: 30000 });
  await page.waitForFunction(() => document.querySelector('#report-summary').children.length > 0, null, { timeout: 10000 }).catch(() => {});
  seen.interpretation = await readInterpretation(page);
  seen.picker = await page.evaluate(() => ({
    hidden: document.querySelector('#clip-field').hidden,
    options: [...document.querySelector('#clip-select').options].map((o) => o.textContent),
  }));
  for (let i = 0; i < seen.picker.options.length; i++) {
    await page.selectOption('#clip-select', String(i));
    const shots = [];
    for (const fraction of [0, 0.5]) {
      await page.evaluate((value) => {
        const scrub = document.querySelector('#scrub');
        scrub.value = String(value);
        scrub.dispatchEvent(new Event('input', { bubbles: true }));
      }, fraction);
      await page.waitForTimeout(250);
      const shot = path.join(config.outDir, `clip-${i}-${fraction}.png`);
      await page.locator('#viewer').screenshot({ path: shot });
      shots.push(shot);
    }
    seen.clips.push({ ...await page.evaluate(() => ({ ...document.querySelector('#viewer').dataset })), shots });
  }
}

// What the test reads of three.js itself, from inside the page. The probe wraps
// AnimationMixer#clipAction of the page's own three.js (the module its import map names), so
// every mixer the viewer makes and every action it asks for is on record; `state()` says which
// clips the newest mixer is running and where each bone is. Neither changes what the page does.
async function installMixerProbe(page) {
  await page.evaluate(async () => {
    const THREE = await import('three');
    const proto = THREE.AnimationMixer.prototype;
    const probe = { mixers: [], actions: new Map() };
    probe.state = () => {
      const mixer = probe.mixers[probe.mixers.length - 1];
      if (!mixer) return { mixers: 0, running: [], bones: [] };
      const running = [...probe.actions.get(mixer)].filter((action) => action.isRunning());
      const bones = [];
      mixer.getRoot().traverse((node) => {
        if (node.isBone) bones.push({ name: node.name, position: node.getWorldPosition(new THREE.Vector3()).toArray() });
      });
      return {
        mixers: probe.mixers.length,
        running: running.map((action) => ({ name: action.getClip().name, duration: action.getClip().duration,
                                            time: action.time })),
        bones,
      };
    };
    window.mixerProbe = probe;
    if (proto.clipAction.probed) return;
    const clipAction = proto.clipAction;
    proto.clipAction = function probedClipAction(...args) {
      const action = clipAction.apply(this, args);
      const current = window.mixerProbe;
      if (!current.actions.has(this)) {
        current.mixers.push(this);
        current.actions.set(this, new Set());
      }
      current.actions.get(this).add(action);
      return action;
    };
    proto.clipAction.probed = true;
  });
}

/** In the page, while the clip plays: two looks at the mixer, the second once the clip's clock
 * has moved on by a quarter of the clip (counted round the loop), each taken in an animation
 * frame so that the clock and the pose belong together. */
function sampleWhilePlaying(timeoutMs) {
  const { state } = window.mixerProbe;
  return new Promise((resolve) => {
    const first = state();
    if (first.running.length !== 1) {
      resolve({ first, second: first, advanced: 0 });
      return;
    }
    const duration = first.running[0].duration;
    const started = performance.now();
    const look = () => {
      const now = state();
      const clock = now.running.length === 1 ? now.running[0].time : first.running[0].time;
      const advanced = (clock - first.running[0].time + duration) % duration;
      if (advanced >= duration / 4 || performance.now() - started > timeoutMs) resolve({ first, second: now, advanced });
      else requestAnimationFrame(look);
    };
    requestAnimationFrame(look);
  });
}

/** A 3-clip job made from an uploaded rigged GLB: the page's upload field takes the GLB (the form
 * sends one prompt, so the request with the clips goes from the page with the file it holds),
 * the job's link opens it and the page follows it to the end; then the animation picker plays
 * each clip, and the test reads three.js's mixer and bones at each step. */
async function meshClipSession(page) {
  step('clips job from an uploaded rigged GLB');
  const consoleFrom = result.console.length;
  const pageErrorsFrom = result.pageErrors.length;
  await page.setViewportSize(DESKTOP);
  await installMixerProbe(page);
  await page.setInputFiles('#upload', config.meshClips.glb);
  await page.waitForFunction(() => !document.querySelector('#preview-mesh').hidden
    && document.querySelector('#upload-name').textContent.includes('mesh'), null, { timeout: 15000 });
  const options = {
    frames: config.options.frames, optimize: { iterations: config.options.iterations },
    render: { size: config.options.renderSize, supersample: config.options.supersample },
  };
  const created = await page.evaluate(async ([clips, jobOptions]) => {
    const file = document.querySelector('#upload').files[0];
    const body = new FormData();
    body.append('mesh', file, file.name);
    body.append('clips', JSON.stringify(clips));
    body.append('options', JSON.stringify(jobOptions));
    const response = await fetch('/v1/jobs', {
      method: 'POST', body, headers: { Authorization: `Bearer ${localStorage.getItem('sketch2motion.apiKey')}` },
    });
    return { status: response.status, body: await response.json(), file: file.name };
  }, [config.meshClips.clips, options]);
  if (created.status !== 202) throw new Error(`rigged GLB clips job refused: ${created.status} ${JSON.stringify(created.body)}`);
  const jobId = String(created.body.id);
  step(`rigged GLB clips job ${jobId} created`);
  // The job's link: the page follows the job (its card, its events) and opens it when it ends.
  await page.evaluate((id) => { window.location.hash = `#/jobs/${id}`; }, jobId);
  const ended = await page.waitForFunction((id) => {
    const viewer = document.querySelector('#viewer').dataset;
    const card = document.querySelector(`#jobs .job[data-job-id="${id}"]`);
    if (viewer.jobId === id && ['ready', 'error'].includes(viewer.state)) return viewer.state;
    if (card && ['failed', 'canceled'].includes(card.dataset.status)) return card.dataset.status;
    return null;
  }, jobId, { timeout: config.jobTimeoutMs, polling: 150 });
  const seen = { id: jobId, upload: created.file, ended: await ended.jsonValue(), selections: [] };
  result.meshClipJob = seen;
  step(`rigged GLB clips job ended: ${seen.ended}`);
  if (seen.ended !== 'ready') return;
  await page.waitForFunction(() => document.querySelector('#report-summary').children.length > 0, null, { timeout: 10000 }).catch(() => {});
  seen.viewer = await page.evaluate(() => ({ ...document.querySelector('#viewer').dataset }));
  seen.picker = await page.evaluate(() => ({
    hidden: document.querySelector('#clip-field').hidden,
    options: [...document.querySelector('#clip-select').options].map((o) => o.textContent),
  }));
  seen.loaded = await page.evaluate(() => window.mixerProbe.state());
  await page.locator('#result').scrollIntoViewIfNeeded();
  // Each choice moves the mixer off the clip before it: walk, jump, then back to idle.
  for (const index of [1, 2, 0]) {
    const before = await page.evaluate(() => window.mixerProbe.state());
    await page.selectOption('#clip-select', String(index));
    const pose = await page.evaluate(sampleWhilePlaying, 10000);
    const name = seen.picker.options[index];
    await page.locator('#viewer').screenshot({ path: path.join(config.outDir, `mesh-clip-${name}.png`) });
    seen.selections.push({
      index, before: before.running.map((r) => r.name),
      picked: await page.evaluate(() => ({ clip: document.querySelector('#viewer').dataset.clip,
                                           playing: document.querySelector('#play-toggle').getAttribute('aria-pressed') })),
      ...pose,
    });
  }
  await page.evaluate(() => window.scrollTo(0, 0));
  await page.screenshot({ path: path.join(config.outDir, 'mesh-clips-desktop.png'), fullPage: true });
  await page.setViewportSize(PHONE);
  await page.waitForTimeout(400);   // the layout settles on the new width
  await page.screenshot({ path: path.join(config.outDir, 'mesh-clips-phone.png'), fullPage: true });
  await page.locator('#result').screenshot({ path: path.join(config.outDir, 'mesh-clips-phone-result.png') });
  seen.phone = await page.evaluate(() => ({ scrollWidth: document.documentElement.scrollWidth,
                                            clientWidth: document.documentElement.clientWidth }));
  await page.setViewportSize(DESKTOP);
  seen.console = result.console.slice(consoleFrom);
  seen.pageErrors = result.pageErrors.slice(pageErrorsFrom);
}

async function main() {
  fs.mkdirSync(config.outDir, { recursive: true });
  const { context, userDataDir } = await launch();
  try {
    const page = context.pages()[0] || await context.newPage();
    watchConsole(page);
    step('open page');
    await page.goto(config.baseUrl, { waitUntil: 'load' });
    await page.waitForSelector('body[data-ready="true"]', { timeout: 20000 });
    result.bootErrorVisible = await page.isVisible('#boot-error');
    await firstVisit(page);
    await checkKeys(page);
    await checkUploads(page);
    await submitInvalid(page);
    const jobId = await submitValid(page);
    const glbPath = await inspectResult(page);
    result.tabOrder = await tabOrder(page, 90);
    step('desktop screenshot');
    await page.evaluate(() => { document.activeElement.blur(); window.scrollTo(0, 0); });
    await page.waitForTimeout(300);
    await page.screenshot({ path: path.join(config.outDir, 'desktop.png'), fullPage: true });
    if (glbPath) {
      await reviewRig(page, context);
      await remixMisread(page);
      await phoneSession(page, jobId, glbPath);
      if (config.clips) await clipSession(page);
      if (config.meshClips) await meshClipSession(page);
    }
  } catch (error) {
    result.fatal = String(error.stack || error);
  } finally {
    await context.close();
    fs.rmSync(userDataDir, { recursive: true, force: true });
    fs.rmSync(workDir, { recursive: true, force: true });
  }
  process.stdout.write(`${JSON.stringify(result)}\n`);
}

main();
