// The Sketch2Motion web page: upload a drawing or a mesh with a prompt, follow the job's stages
// live, check and correct the rig, and play, share and download the animated result. Talks only
// to the service's own /v1 API (same origin).
//
// Modules: api.js (requests, errors), upload.js (the file field), jobs.js (the jobs list),
// result.js (the result panel), review.js (rig corrections), gallery.js (the examples), crop.js
// and viewer.js (the 3D view). This file wires them together: the key, the form, the job URL.

import { $, ApiProblem, apiJson, fetchLimits, jobId, newIdempotencyKey, showProblem, storedKey,
  clearErrors, KEY_STORAGE } from './api.js';
import { CropBox } from './crop.js';
import { Gallery } from './gallery.js';
import { JobList } from './jobs.js';
import { ResultPanel } from './result.js';
import { ReviewEditor } from './review.js';
import { UploadField, megabytes, uploadKind } from './upload.js';

const JOB_ROUTE = /^#\/jobs\/([0-9a-fA-F-]{36})$/;

/** An API problem as the person should read it: a too-large body names the limit in MB. */
function readable(problem, limits) {
  if (problem.code === 'upload_too_large' && limits) {
    return new ApiProblem(problem.status, {
      code: problem.code, field: 'sketch',
      message: `The upload is larger than the ${megabytes(limits.max_upload_bytes)} the service accepts; use a smaller file.`,
    });
  }
  return problem;
}

// ---------------------------------------------------------------------------------------------
// API key: checked with the service before it is kept

const KEY_HINT = 'Paste the key you were given to make and see your animations. It is kept in this browser only.';

function setupKeyForm(onChange) {
  const form = $('#key-form');
  const input = $('#api-key');
  const state = $('#api-key-state');
  const show = () => {
    const key = storedKey();
    state.textContent = key ? `Saved in this browser (…${key.slice(-4)}).` : KEY_HINT;
    document.body.dataset.hasKey = key ? 'true' : 'false';
    $('#key-forget').hidden = !key;
  };
  const refuse = (message) => {
    $('#api-key-error').textContent = message;
    input.setAttribute('aria-invalid', 'true');
    input.focus();
  };
  input.value = storedKey();
  form.addEventListener('submit', async (event) => {
    event.preventDefault();
    clearErrors(form);
    const key = input.value.trim();
    if (!key) {
      refuse('Paste the API key you were given.');
      return;
    }
    state.textContent = 'Checking the key…';
    const verdict = await checkKey(key);
    if (verdict) {
      show();
      refuse(verdict);
      return;
    }
    localStorage.setItem(KEY_STORAGE, key);
    show();
    onChange();
  });
  $('#key-forget').addEventListener('click', () => {
    localStorage.removeItem(KEY_STORAGE);
    input.value = '';
    show();
    onChange();
  });
  show();
}

/** Why the service refuses `key`, or '' when it accepts it. */
async function checkKey(key) {
  try {
    const response = await fetch('/v1/jobs?limit=1', { headers: { Authorization: `Bearer ${key}`, Accept: 'application/json' } });
    if (response.ok) return '';
    if (response.status === 401) return 'This key was not accepted: check that you pasted all of it, or ask for a new one.';
    if (response.status === 429) return 'Too many tries with wrong keys: wait a minute, then try again.';
    return `The key could not be checked (the service answered ${response.status}); try again shortly.`;
  } catch {
    return 'The key could not be checked: the service did not answer. Try again shortly.';
  }
}

// ---------------------------------------------------------------------------------------------
// Options: the placeholders show the service's own defaults

function showDefaults(defaults) {
  for (const input of document.querySelectorAll('input[data-option][data-type="int"]')) {
    const value = input.dataset.option.split('.').reduce((node, key) => (node == null ? undefined : node[key]), defaults);
    if (typeof value === 'number') input.placeholder = String(value);
  }
}

/** The advanced options the user filled in, as the nested object `AnimateOptions` expects. */
function collectOptions(form) {
  const options = {};
  for (const input of form.querySelectorAll('[data-option]')) {
    let value;
    if (input.dataset.type === 'bool') {
      if (!input.checked) continue;
      value = true;
    } else {
      const raw = input.value.trim();
      if (raw === '') continue;
      value = input.dataset.type === 'int' ? Number(raw) : raw;
      if (input.dataset.type === 'int' && !Number.isFinite(value)) value = raw;
    }
    const path = input.dataset.option.split('.');
    let node = options;
    for (const part of path.slice(0, -1)) node = node[part] ||= {};
    node[path[path.length - 1]] = value;
  }
  return options;
}

// ---------------------------------------------------------------------------------------------
// The form

function setupJobForm(upload, jobs, crop, onSubmitted) {
  const form = $('#job-form');
  const submit = $('#submit');
  let idempotencyKey = null;   // kept across retries of a request that got no answer
  form.addEventListener('input', () => { idempotencyKey = null; });
  for (const chip of document.querySelectorAll('.chip')) {
    chip.addEventListener('click', () => {
      $('#prompt').value = chip.dataset.prompt;
      idempotencyKey = null;
      $('#prompt').focus();
    });
  }

  form.addEventListener('submit', async (event) => {
    event.preventDefault();
    clearErrors(form);
    if (!storedKey()) {
      showProblem(new ApiProblem(401, { code: 'unauthorized', message: 'Save your API key first.' }), $('#form-error'));
      return;
    }
    const file = upload.file;
    if (!file) {
      showProblem(new ApiProblem(0, { code: 'missing_upload', message: 'Choose a drawing or a mesh first.', field: 'sketch' }), $('#form-error'));
      return;
    }
    if (!upload.check()) {
      $('#upload').focus();
      return;
    }
    const kind = uploadKind(file);
    const body = new FormData();
    body.append(kind, file, file.name);
    const mask = $('#mask').files[0];
    if (mask && kind === 'sketch') {
      if (uploadKind(mask) !== 'sketch') {
        showProblem(new ApiProblem(0, { code: 'unsupported_format', field: 'mask',
          message: 'The mask must be a picture: a PNG, JPEG, WebP or HEIC image, white where the character is.' }), $('#form-error'));
        return;
      }
      body.append('mask', mask, mask.name);
    }
    body.append('prompt', $('#prompt').value.trim());
    const options = collectOptions(form);
    if (kind === 'sketch' && crop.crop) options.crop = crop.crop;
    if (Object.keys(options).length) body.append('options', JSON.stringify(options));

    idempotencyKey ||= newIdempotencyKey();
    submit.disabled = true;
    submit.textContent = 'Uploading…';
    try {
      const job = await apiJson('/v1/jobs', { method: 'POST', body, headers: { 'Idempotency-Key': idempotencyKey } });
      idempotencyKey = null;
      onSubmitted();
      jobs.add(job);
    } catch (problem) {
      if (problem instanceof ApiProblem) {
        idempotencyKey = null;
        showProblem(readable(problem, upload.limits), $('#form-error'));
      } else {
        $('#form-error').textContent = `Could not reach the service (${problem.message}). Press Animate to retry.`;
      }
    } finally {
      submit.disabled = false;
      submit.textContent = 'Animate';
    }
  });
}


// ---------------------------------------------------------------------------------------------
// Same character, another prompt: a remix of the shown job (`from_job`)

function setupRemixForm(result, jobs) {
  $('#remix-form').addEventListener('submit', async (event) => {
    event.preventDefault();
    clearErrors($('#remix-form'));
    const job = result.job;
    const prompt = $('#remix-prompt').value.trim();
    if (!job) return;
    if (!prompt) {
      $('#remix-error').textContent = 'Say what the character should do this time.';
      $('#remix-prompt').focus();
      return;
    }
    const body = new FormData();
    body.append('from_job', jobId(job));
    body.append('prompt', prompt);
    $('#remix-submit').disabled = true;
    try {
      jobs.add(await apiJson('/v1/jobs', { method: 'POST', body, headers: { 'Idempotency-Key': newIdempotencyKey() } }));
      $('#remix-prompt').value = '';
    } catch (problem) {
      $('#remix-error').textContent = problem.message;
    } finally {
      $('#remix-submit').disabled = false;
    }
  });
}

// ---------------------------------------------------------------------------------------------
// The job's URL (#/jobs/ID): set when a result is shown, read on load and when it changes

async function openFromUrl(result, jobs) {
  const match = JOB_ROUTE.exec(window.location.hash);
  if (!match || !storedKey() || result.current === match[1]) return;
  try {
    const job = await apiJson(`/v1/jobs/${match[1]}`);
    if (job.status === 'succeeded') result.show(job);
    else {
      // Not finished: follow it, and open it when it is.
      jobs.upsert(job);
      jobs.followed = jobId(job);
      jobs.watch(jobId(job));
    }
  } catch (problem) {
    $('#jobs-error').textContent = problem instanceof ApiProblem && problem.status === 404
      ? 'The job in this link does not exist, or belongs to another key.'
      : `Could not open the job in this link: ${problem.message}`;
  }
}

function main() {
  const review = new ReviewEditor({ onCreated: (job) => jobs.add(job) });
  const result = new ResultPanel({
    onShow: (job) => {
      const route = `#/jobs/${jobId(job)}`;
      if (window.location.hash !== route) history.replaceState(null, '', route);
      review.show(job);
    },
  });
  let galleryShown = false;
  const gallery = new Gallery((prompt) => {
    $('#prompt').value = prompt;
    $('#prompt').focus();
  });
  const jobs = new JobList({
    onOpen: (job) => result.show(job),
    onLoaded: (count) => {
      if (galleryShown) return;
      galleryShown = true;
      gallery.update(count > 0);
    },
  });
  const upload = new UploadField();
  const crop = new CropBox($('#preview-image'), $('#crop-box'), $('#crop-clear'), $('#crop-note'));
  setupKeyForm(() => {
    result.close();
    jobs.refresh().then(() => openFromUrl(result, jobs));
  });
  setupJobForm(upload, jobs, crop, () => gallery.show(false));
  setupRemixForm(result, jobs);
  window.addEventListener('hashchange', () => openFromUrl(result, jobs));
  fetchLimits().then((info) => {
    upload.setLimits(info && info.limits);
    if (info) showDefaults(info.defaults);
    if (upload.file) upload.check();
  });
  if (!storedKey()) gallery.update(false);
  jobs.refresh().then(() => openFromUrl(result, jobs));
  document.body.dataset.ready = 'true';
}

main();
