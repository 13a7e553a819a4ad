// Drives the web page in headless Chromium (playwright-core, Debian's /usr/bin/chromium) through
// one user session and prints what it observed as one JSON line; tests/e2e/test_web.py starts
// the servers, runs this and asserts on the result.
//
// Config (JSON in $WEB_CHECK_CONFIG): baseUrl, apiKey, drawing, invalidUpload, prompt,
// options {frames, fps, iterations, renderSize, supersample}, outDir, jobTimeoutMs, chromium,
// clips (a list of {name, prompt} submitted through the API at the end).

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
  await page.evaluate(() => document.activeElement && document.activeElement.blur());
  await page.mouse.click(1, 1);
  const seen = [];
  for (let i = 0; i < presses; i++) {
    await page.keyboard.press('Tab');
    seen.push(await page.evaluate(() => {
      const el = document.activeElement;
      return el ? el.id || `${el.tagName.toLowerCase()}.${el.className}` : '';
    }));
  }
  return seen;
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

/** Submit the drawing and cancel the job from its card at once. */
async function cancelJob(page) {
  step('cancel');
  await page.setInputFiles('#upload', config.drawing);
  await page.fill('#prompt', config.prompt);
  const jobId = await submitJob(page);
  await page.click(`#jobs .job[data-job-id="${jobId}"] .job-cancel`);
  await page.waitForSelector(`#jobs .job[data-job-id="${jobId}"][data-status="canceled"]`, { timeout: 30000 });
  result.canceled = await page.evaluate((id) => {
    const card = document.querySelector(`#jobs .job[data-job-id="${id}"]`);
    return {
      id, status: card.dataset.status, badge: card.querySelector('.badge').textContent,
      cancelHidden: card.querySelector('.job-cancel').hidden, openHidden: card.querySelector('.job-open').hidden,
      announced: document.querySelector('#announcer').textContent,
    };
  }, jobId);
}

async function fillOptions(page) {
  await page.click('#advanced summary');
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
  await page.unroute(events);
}

async function inspectResult(page) {
  result.viewer = await page.evaluate(() => ({ ...document.querySelector('#viewer').dataset }));
  if (result.viewer.state !== 'ready') {
    result.resultError = await page.textContent('#result-error');
    return null;
  }
  step('video');
  try {
    await page.waitForFunction(() => document.querySelector('#preview-video').readyState >= 2, null, { timeout: 20000 });
  } catch {
    // Reported through readyState below.
  }
  result.video = await page.evaluate(() => {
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
  await page.waitForTimeout(400);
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

  step('downloads');
  result.downloads = await page.evaluate(async () => {
    const out = {};
    for (const id of ['download-glb', 'download-mp4', 'download-report', 'download-gif',
      'download-sprites', 'download-sprites-json', 'download-webm']) {
      const link = document.getElementById(id);
      const blob = await (await fetch(link.href)).blob();
      out[id] = { download: link.download, size: blob.size, disabled: link.getAttribute('aria-disabled') };
    }
    return out;
  });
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

/** Submit a job of several clips through the API (the form sends one prompt), open it from its
 * card and play each clip through the animation picker, with a screenshot at two times of each. */
async function clipSession(page) {
  step('clips job');
  await page.setViewportSize(DESKTOP);
  const form = new FormData();
  form.append('sketch', new Blob([fs.readFileSync(config.drawing)], { type: 'image/png' }), 'person.png');
  form.append('clips', JSON.stringify(config.clips));
  form.append('options', JSON.stringify({
    frames: config.options.frames, optimize: { iterations: config.options.iterations },
    render: { size: config.options.renderSize, supersample: config.options.supersample },
  }));
  const response = await fetch(new URL('v1/jobs', config.baseUrl), {
    method: 'POST', headers: { Authorization: `Bearer ${config.apiKey}` }, body: form,
  });
  const job = await response.json();
  if (response.status !== 202) throw new Error(`clips job refused: ${response.status} ${JSON.stringify(job)}`);
  step(`clips job ${job.id} created`);
  await page.click('#jobs-refresh');
  await page.waitForSelector(`#jobs .job[data-job-id="${job.id}"][data-status="succeeded"]`, { timeout: config.jobTimeoutMs });
  await page.click(`#jobs .job[data-job-id="${job.id}"] .job-open`);
  await page.waitForFunction((id) => {
    const viewer = document.querySelector('#viewer').dataset;
    return viewer.jobId === id && viewer.state === 'ready';
  }, job.id, { timeout: 30000 });
  const seen = { id: job.id, picker: await page.evaluate(() => {
    const select = document.querySelector('#clip-select');
    return { hidden: select.hidden, options: [...select.options].map((o) => o.textContent) };
  }), clips: [] };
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
  result.clipJob = seen;
}

async function phoneSession(page, jobId, glbPath) {
  step('phone width, reload');
  await page.setViewportSize(PHONE);
  await page.reload();
  await page.waitForSelector('body[data-ready="true"]');
  await page.waitForSelector(`#jobs .job[data-job-id="${jobId}"][data-status="succeeded"]`, { timeout: 20000 });
  result.afterReload = {
    keyKept: (await page.inputValue('#api-key')) === config.apiKey,
    jobCards: await page.locator('#jobs .job').count(),
  };
  await page.click(`#jobs .job[data-job-id="${jobId}"] .job-open`);
  await page.waitForSelector('#viewer[data-state="ready"]', { timeout: 30000 });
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
  await submitMesh(page, glbPath);
  await cancelJob(page);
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
    await page.fill('#api-key', config.apiKey);
    await page.click('#key-save');
    await submitInvalid(page);
    const jobId = await submitValid(page);
    const glbPath = await inspectResult(page);
    result.tabOrder = await tabOrder(page, 40);
    step('desktop screenshot');
    await page.evaluate(() => { document.activeElement.blur(); window.scrollTo(0, 0); });
    await page.waitForTimeout(300);
    await page.screenshot({ path: path.join(config.outDir, 'desktop.png'), fullPage: true });
    if (glbPath) await phoneSession(page, jobId, glbPath);
    if (glbPath && config.clips) await clipSession(page);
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
