// The Sketch2Motion web page: upload a drawing or a mesh with a prompt, follow the job's stages
// live, and play the animated result. Talks only to the service's own /v1 API (same origin).

import { CropBox } from './crop.js';
import { Viewer, webglAvailable } from './viewer.js';

const TERMINAL = new Set(['succeeded', 'failed', 'canceled']);
const KEY_STORAGE = 'sketch2motion.apiKey';
const POLL_MS = 1500;
const PAGE_SIZE = 20;
const IMAGE_EXTENSIONS = ['png', 'jpg', 'jpeg', 'webp', 'heic', 'heif'];
const MESH_EXTENSIONS = ['glb', 'gltf', 'obj', 'ply'];

const $ = (selector, root = document) => root.querySelector(selector);

// ---------------------------------------------------------------------------------------------
// API client

/** An error answer of the API, carrying its `{code, message, field}` body. */
class ApiProblem extends Error {
  constructor(status, body, retryAfter) {
    super(body.message || `HTTP ${status}`);
    this.status = status;
    this.code = body.code || 'http_error';
    this.field = body.field || null;
    this.retryAfter = retryAfter;
  }
}

function storedKey() {
  try {
    return localStorage.getItem(KEY_STORAGE) || '';
  } catch {
    return '';
  }
}

async function problemFrom(response) {
  let body = {};
  try {
    body = await response.json();
  } catch {
    body = { message: response.statusText };
  }
  if (typeof body !== 'object' || body === null) body = { message: String(body) };
  // FastAPI's own shape, in case a proxy in front answers it.
  if (!body.message && typeof body.detail === 'string') body.message = body.detail;
  return new ApiProblem(response.status, body, response.headers.get('Retry-After'));
}

async function api(path, { method = 'GET', body, headers = {}, signal } = {}) {
  const key = storedKey();
  const allHeaders = { Accept: 'application/json', ...headers };
  if (key) allHeaders.Authorization = `Bearer ${key}`;
  const response = await fetch(path, { method, body, headers: allHeaders, signal });
  if (!response.ok) throw await problemFrom(response);
  return response;
}

async function apiJson(path, options) {
  const response = await api(path, options);
  return response.status === 204 ? null : response.json();
}

function jobId(job) {
  return String(job.id);
}

/** The URL of a job's artifact: the link the API gave (`links.artifacts`), else its route. */
function artifactUrl(job, name) {
  const links = (job.links && job.links.artifacts) || {};
  const listed = Array.isArray(job.artifacts) ? job.artifacts.find((a) => a.name === name) : null;
  return links[name] || (listed && listed.url)
    || `/v1/jobs/${encodeURIComponent(jobId(job))}/artifacts/${encodeURIComponent(name)}`;
}

/** `GET /v1/jobs` answers `{data: [job...], next_cursor}`. */
function listItems(page) {
  return { items: page.data || [], next: page.next_cursor || null };
}

/** Parse a `text/event-stream` body; yields `{event, data, id}` per dispatched event. */
async function* serverSentEvents(response) {
  const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = '';
  let event = { event: 'message', data: [], id: null };
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer += value;
    // A trailing '\r' may be half of a '\r\n' split across chunks: hold it for the next round.
    const held = buffer.endsWith('\r') ? '\r' : '';
    const lines = (held ? buffer.slice(0, -1) : buffer).split(/\r\n|\n|\r/);
    buffer = lines.pop() + held;
    for (const line of lines) {
      if (line === '') {
        if (event.data.length) yield { event: event.event, data: event.data.join('\n'), id: event.id };
        event = { event: 'message', data: [], id: null };
      } else if (!line.startsWith(':')) {
        const colon = line.indexOf(':');
        const name = colon < 0 ? line : line.slice(0, colon);
        const text = colon < 0 ? '' : line.slice(colon + 1).replace(/^ /, '');
        if (name === 'data') event.data.push(text);
        else if (name === 'event') event.event = text;
        else if (name === 'id') event.id = text;
      }
    }
  }
}

function newIdempotencyKey() {
  if (crypto.randomUUID) return crypto.randomUUID();
  const bytes = crypto.getRandomValues(new Uint8Array(16));
  return Array.from(bytes, (b) => b.toString(16).padStart(2, '0')).join('');
}

// ---------------------------------------------------------------------------------------------
// Field errors: an API error's `field` ("sketch", "prompt", "options.frames", ...) is shown next to
// the element whose data-field lists it, or its nearest listed parent path.

function clearErrors(root = document) {
  root.querySelectorAll('.field-error').forEach((el) => { el.textContent = ''; });
  root.querySelectorAll('[aria-invalid="true"]').forEach((el) => el.removeAttribute('aria-invalid'));
}

function fieldContainer(field) {
  let path = field;
  while (path) {
    const match = document.querySelector(`[data-field~="${CSS.escape(path)}"]`);
    if (match) return match;
    path = path.includes('.') ? path.slice(0, path.lastIndexOf('.')) : '';
  }
  return null;
}

function errorText(problem) {
  let text = problem.message;
  if (problem.status === 429 && problem.retryAfter) text += ` (try again in ${problem.retryAfter} s)`;
  return text;
}

/** Show an error next to its field (or at the form's foot) and move focus there. */
function showProblem(problem, fallback) {
  let container = null;
  if (problem.status === 401) container = fieldContainer('authorization');
  else if (problem.field) container = fieldContainer(problem.field);
  const slot = container
    ? [...container.querySelectorAll('.field-error')].pop()
    : fallback;
  slot.textContent = errorText(problem);
  slot.dataset.code = problem.code || '';
  if (!container) return;
  const details = container.closest('details');
  if (details) details.open = true;
  // A group (the advanced options) has no one input at fault: focus its heading instead.
  const input = container.classList.contains('field') ? container.querySelector('input, textarea, select') : null;
  if (input) {
    input.setAttribute('aria-invalid', 'true');
    input.focus();
  } else if (details) {
    details.querySelector('summary').focus();
  }
}

// ---------------------------------------------------------------------------------------------
// API key

function setupKeyForm(onChange) {
  const form = $('#key-form');
  const input = $('#api-key');
  const state = $('#api-key-state');
  const show = () => {
    const key = storedKey();
    state.textContent = key
      ? `Saved in this browser (…${key.slice(-4)}).`
      : 'Needed to create and see jobs; an operator makes one with `sketch2motion keys create`.';
    document.body.dataset.hasKey = key ? 'true' : 'false';
    $('#key-forget').hidden = !key;
  };
  input.value = storedKey();
  form.addEventListener('submit', (event) => {
    event.preventDefault();
    clearErrors(form);
    const key = input.value.trim();
    if (!key) {
      $('#api-key-error').textContent = 'Paste the API key you were given.';
      input.setAttribute('aria-invalid', 'true');
      input.focus();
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

// ---------------------------------------------------------------------------------------------
// Upload and preview

function extensionOf(name) {
  const dot = name.lastIndexOf('.');
  return dot < 0 ? '' : name.slice(dot + 1).toLowerCase();
}

/** `sketch` for images, `mesh` for 3D files, by extension then by MIME type. */
function uploadKind(file) {
  const ext = extensionOf(file.name);
  if (IMAGE_EXTENSIONS.includes(ext)) return 'sketch';
  if (MESH_EXTENSIONS.includes(ext)) return 'mesh';
  return file.type.startsWith('image/') ? 'sketch' : 'mesh';
}

class UploadField {
  constructor() {
    this.input = $('#upload');
    this.zone = $('#dropzone');
    this.previewUrl = null;
    this.meshViewer = null;
    this.generation = 0;   // a newer choice of file wins over a slower preview of an older one
    this.input.addEventListener('change', () => this.update());
    for (const type of ['dragenter', 'dragover']) {
      this.zone.addEventListener(type, (event) => {
        event.preventDefault();
        this.zone.classList.add('dragging');
      });
    }
    for (const type of ['dragleave', 'drop']) {
      this.zone.addEventListener(type, () => this.zone.classList.remove('dragging'));
    }
    this.zone.addEventListener('drop', (event) => {
      event.preventDefault();
      const file = event.dataTransfer.files[0];
      if (!file) return;
      const transfer = new DataTransfer();
      transfer.items.add(file);
      this.input.files = transfer.files;
      this.update();
    });
  }

  get file() {
    return this.input.files[0] || null;
  }

  async update() {
    const generation = ++this.generation;
    const file = this.file;
    const image = $('#preview-image');
    const meshBox = $('#preview-mesh');
    $('#upload-error').textContent = '';
    this.input.removeAttribute('aria-invalid');
    if (this.previewUrl) URL.revokeObjectURL(this.previewUrl);
    this.previewUrl = null;
    image.hidden = true;
    meshBox.hidden = true;
    if (this.meshViewer) this.meshViewer.clear();
    $('#upload-preview').hidden = !file;
    if (!file) return;

    const kind = uploadKind(file);
    $('#mask-field').hidden = kind !== 'sketch';
    $('#upload-name').textContent = `${file.name} — ${(file.size / 1024).toFixed(0)} KB, ${kind === 'sketch' ? 'drawing' : 'mesh'}`;
    if (kind === 'sketch') {
      this.previewUrl = URL.createObjectURL(file);
      image.src = this.previewUrl;
      image.hidden = false;
      return;
    }
    await this.previewMesh(file, meshBox, generation);
  }

  async previewMesh(file, meshBox, generation) {
    const note = $('#upload-name');
    if (!webglAvailable()) {
      note.textContent += ' (no 3D preview: WebGL is unavailable)';
      return;
    }
    meshBox.hidden = false;
    this.meshViewer ||= new Viewer(meshBox);
    try {
      const ext = extensionOf(file.name);
      const data = ext === 'obj' || ext === 'gltf' ? await file.text() : await file.arrayBuffer();
      if (generation !== this.generation) return;
      if (ext === 'obj') this.meshViewer.loadObj(data);
      else if (ext === 'ply') this.meshViewer.loadPly(data);
      else {
        // The service rejects external references, and the browser could not resolve them anyway.
        if (ext === 'gltf' && /"uri"\s*:\s*"(?!data:)/.test(data)) throw new Error('it refers to external files');
        await this.meshViewer.loadGltf(data, { autoplay: false });   // a still preview costs no CPU
      }
    } catch (error) {
      if (generation !== this.generation) return;
      meshBox.hidden = true;
      note.textContent += ` (no preview: ${error.message})`;
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Options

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
// Jobs: list, live progress, cancel

function formatSeconds(seconds) {
  if (seconds == null || !Number.isFinite(Number(seconds))) return '';
  const s = Number(seconds);
  return s < 60 ? `${s.toFixed(1)} s` : `${Math.floor(s / 60)} min ${Math.round(s % 60)} s`;
}

/** Per-stage state `{name, label, state, fraction, seconds}` of a job record.
 *
 * The stages, their labels, states and fractions are the API's (`stage_progress`: every stage of
 * the pipeline in order); the seconds are those of each stage's finished attempt. */
function stageStates(job) {
  const timings = job.timings || {};
  const attempts = Array.isArray(job.stages) ? job.stages : [];
  const stages = Array.isArray(job.stage_progress) ? job.stage_progress : [];
  return stages.map((stage) => {
    const last = attempts.filter((run) => run.stage === stage.stage).pop();
    const seconds = timings[stage.stage] ?? (last ? last.seconds : null);
    const fraction = Math.min(Math.max(Number(stage.fraction) || 0, 0), 1);
    return { name: stage.stage, label: stage.label || stage.stage, state: stage.state, fraction, seconds };
  });
}

/** The card's row of `stage`, made on first sight (the stages come with the job record). */
function stageItem(card, stage) {
  const stages = $('.stages', card);
  let item = $(`[data-stage="${stage.name}"]`, stages);
  if (!item) {
    item = document.createElement('li');
    item.className = 'stage';
    item.dataset.stage = stage.name;
    item.innerHTML = '<span class="stage-name"></span><progress max="1" value="0"></progress><span class="stage-time"></span>';
    $('.stage-name', item).textContent = stage.label;
    $('progress', item).setAttribute('aria-label', `${stage.label} stage`);
    stages.append(item);
  }
  return item;
}

function stageNote(stage) {
  if (stage.state === 'done') return formatSeconds(stage.seconds) || 'done';
  if (stage.state === 'running') return `${Math.round(stage.fraction * 100)}%`;
  if (stage.state === 'failed' || stage.state === 'canceled') return stage.state;
  return '';
}

class JobList {
  constructor({ onOpen }) {
    this.list = $('#jobs');
    this.jobs = new Map();       // id -> job record
    this.watchers = new Map();   // id -> AbortController
    this.onOpen = onOpen;
    this.followed = null;        // the job whose result opens when it succeeds
    this.nextCursor = null;
    $('#jobs-refresh').addEventListener('click', () => this.refresh());
    $('#jobs-more').addEventListener('click', () => this.loadMore());
  }

  showPage(page) {
    for (const job of page.items) this.upsert(job, { append: true });
    for (const job of page.items) if (!TERMINAL.has(job.status)) this.watch(jobId(job));
    this.nextCursor = page.next;
    $('#jobs-more').hidden = !page.next;
  }

  async loadMore() {
    if (!this.nextCursor) return;
    try {
      this.showPage(listItems(await apiJson(`/v1/jobs?limit=${PAGE_SIZE}&cursor=${encodeURIComponent(this.nextCursor)}`)));
    } catch (problem) {
      this.showListProblem(problem);
    }
  }

  stopAll() {
    for (const controller of this.watchers.values()) controller.abort();
    this.watchers.clear();
  }

  async refresh() {
    $('#jobs-error').textContent = '';
    if (!storedKey()) {
      this.stopAll();
      this.jobs.clear();
      this.list.replaceChildren();
      $('#jobs-more').hidden = true;
      this.updateEmpty();
      return;
    }
    try {
      const page = listItems(await apiJson(`/v1/jobs?limit=${PAGE_SIZE}`));
      this.stopAll();
      this.jobs.clear();
      this.list.replaceChildren();
      this.showPage(page);
    } catch (problem) {
      this.showListProblem(problem);
    }
    this.updateEmpty();
  }

  showListProblem(problem) {
    if (problem instanceof ApiProblem) showProblem(problem, $('#jobs-error'));
    else $('#jobs-error').textContent = `Could not reach the service: ${problem.message}`;
  }

  updateEmpty() {
    $('#jobs-empty').hidden = this.jobs.size > 0;
  }

  /** Add or update a job card; `patch` may be a partial record (an event's payload). */
  upsert(patch, { append = false } = {}) {
    const id = jobId(patch);
    const previous = this.jobs.get(id);
    const job = { ...(previous || {}), ...patch };
    this.jobs.set(id, job);
    // Screen readers hear status changes, not every progress tick.
    if (previous && previous.status !== job.status) {
      $('#announcer').textContent = `Job “${job.prompt || id.slice(0, 8)}” ${job.status}.`;
    }
    let card = this.list.querySelector(`[data-job-id="${CSS.escape(id)}"]`);
    if (!card) {
      card = this.createCard(id);
      if (append) this.list.append(card);
      else this.list.prepend(card);
    }
    this.render(card, job);
    this.updateEmpty();
    return job;
  }

  createCard(id) {
    const card = $('#job-template').content.firstElementChild.cloneNode(true);
    card.dataset.jobId = id;
    $('.job-open', card).addEventListener('click', () => this.onOpen(this.jobs.get(id)));
    $('.job-cancel', card).addEventListener('click', () => this.cancel(id));
    return card;
  }

  render(card, job) {
    card.dataset.status = job.status || '';
    card.dataset.stage = job.stage || '';
    $('.job-prompt', card).textContent = job.prompt || '(no prompt)';
    const created = job.created_at ? new Date(job.created_at) : null;
    const meta = [created && !Number.isNaN(created.getTime()) ? created.toLocaleString() : '',
      job.input_kind === 'mesh' ? 'mesh' : 'drawing', `id ${jobId(job).slice(0, 8)}`].filter(Boolean);
    $('.job-meta', card).textContent = meta.join(' · ');
    const badge = $('.badge', card);
    badge.textContent = job.status === 'running'
      ? `running ${Math.round((Number(job.progress) || 0) * 100)}%`
      : job.status || 'unknown';
    badge.className = `badge badge-${job.status || 'unknown'}`;

    for (const stage of stageStates(job)) {
      const item = stageItem(card, stage);
      item.dataset.state = stage.state;
      const bar = $('progress', item);
      bar.value = stage.fraction;
      bar.setAttribute('aria-valuetext', `${stage.label}: ${stage.state}, ${Math.round(stage.fraction * 100)}%`);
      $('.stage-time', item).textContent = stageNote(stage);
    }
    // A failed job's error and a finished job's stage times say more than the last message.
    let message = TERMINAL.has(job.status) ? '' : job.message || '';
    if (job.status === 'queued' && job.queue_position != null) message = `Queued — position ${job.queue_position}`;
    $('.job-message', card).textContent = message;
    const error = job.error ? `${job.error.message || ''} (${job.error.code})` : 'The job failed.';
    $('.job-error', card).textContent = job.status === 'failed' ? error : '';
    $('.job-open', card).hidden = job.status !== 'succeeded';
    $('.job-cancel', card).hidden = TERMINAL.has(job.status);
    this.showThumbnail(card, job);
  }

  async showThumbnail(card, job) {
    const img = $('.job-thumb', card);
    if (job.status !== 'succeeded' || img.dataset.loaded) return;
    img.dataset.loaded = 'pending';
    try {
      const blob = await (await api(artifactUrl(job, 'thumbnail.png'))).blob();
      img.src = URL.createObjectURL(blob);
      img.hidden = false;
    } catch {
      img.hidden = true;   // a thumbnail is decoration; the job card still says everything
    }
  }

  /** Follow a job until it ends: server-sent events first, polling when they are unavailable. */
  watch(id) {
    if (this.watchers.has(id)) return;
    const controller = new AbortController();
    this.watchers.set(id, controller);
    this.follow(id, controller.signal)
      .catch((error) => {
        if (!controller.signal.aborted) $('#jobs-error').textContent = `Lost track of job ${id.slice(0, 8)}: ${error.message}`;
      })
      .finally(() => {
        if (this.watchers.get(id) === controller) this.watchers.delete(id);
      });
  }

  async follow(id, signal) {
    const card = () => this.list.querySelector(`[data-job-id="${CSS.escape(id)}"]`);
    try {
      const response = await api(`/v1/jobs/${encodeURIComponent(id)}/events`, {
        headers: { Accept: 'text/event-stream' }, signal,
      });
      if (card()) card().dataset.transport = 'sse';
      for await (const message of serverSentEvents(response)) {
        if (message.event === 'error') break;   // e.g. the job is gone: polling reports it
        this.applyEvent(id, message);
        if (TERMINAL.has(this.jobs.get(id)?.status)) break;
      }
    } catch (error) {
      if (signal.aborted) return;
      // No event stream (a proxy that buffers, an older server): poll instead.
    }
    if (TERMINAL.has(this.jobs.get(id)?.status) || signal.aborted) return this.finished(id);
    if (card()) card().dataset.transport = 'polling';
    while (!signal.aborted) {
      const job = await apiJson(`/v1/jobs/${encodeURIComponent(id)}`, { signal });
      this.upsert(job);
      if (TERMINAL.has(job.status)) break;
      await new Promise((resolve) => setTimeout(resolve, POLL_MS));
    }
    if (!signal.aborted) this.finished(id);
  }

  applyEvent(id, message) {
    let data;
    try {
      data = JSON.parse(message.data);
    } catch {
      return;   // keep-alive text or a comment-like payload
    }
    // `progress` and `status` events carry a snapshot: status, stage, progress, message, error.
    if (typeof data === 'object' && data !== null && data.status) this.upsert({ ...data, id });
  }

  async finished(id) {
    // The final event may omit fields (timings, artifact links): read the whole record once.
    let job = this.jobs.get(id);
    try {
      job = this.upsert(await apiJson(`/v1/jobs/${encodeURIComponent(id)}`));
    } catch (problem) {
      this.showListProblem(problem);
    }
    if (this.followed === id && job && job.status === 'succeeded') {
      this.followed = null;
      this.onOpen(job);
    }
  }

  async cancel(id) {
    try {
      const response = await api(`/v1/jobs/${encodeURIComponent(id)}`, { method: 'DELETE' });
      if (response.status !== 204) {
        const body = await response.json().catch(() => null);
        if (body && body.id) this.upsert(body);
      }
    } catch (problem) {
      this.showListProblem(problem);
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Result: the 3D viewer, the video and the downloads

const percent = (x) => `${Math.round(Number(x) * 100)}%`;
const fixed = (digits) => (x) => Number(x).toFixed(digits);
// What the result panel lists from report.json: [label, path in the report, format].
const REPORT_ROWS = [
  ['Body type', 'morphology', String],
  ['Body type confidence', 'morphology_confidence', percent],
  ['Action', 'action', String],
  ['Joints', 'joints', String],
  ['Vertices', 'vertices', String],
  ['Frames', 'frames', String],
  ['Frames per second', 'fps', String],
  ['Duration (s)', 'duration_s', fixed(2)],
  ['Guidance', 'guidance', String],
  ['Loop seam error (rad)', 'metrics.loop_seam_error', fixed(3)],
  ['Foot skating', 'metrics.foot_skating', fixed(3)],
  ['Penetration, max (m)', 'metrics.penetration_max', fixed(3)],
];

// Artifacts linked below the result when the job wrote them: name → link id.
const EXTRA_DOWNLOADS = {
  'preview.gif': 'download-gif',
  'sprites.png': 'download-sprites',
  'sprites.json': 'download-sprites-json',
  'preview.webm': 'download-webm',
};

function reportRows(report) {
  const rows = [];
  for (const [label, path, format] of REPORT_ROWS) {
    const value = path.split('.').reduce((node, key) => (node == null ? undefined : node[key]), report);
    if (value != null && typeof value !== 'object') rows.push([label, format(value)]);
  }
  const timings = report.timings && typeof report.timings === 'object' ? Object.values(report.timings) : [];
  if (timings.length) rows.push(['Compute time', formatSeconds(timings.reduce((a, b) => a + Number(b), 0))]);
  return rows;
}

class ResultPanel {
  constructor() {
    this.viewerBox = $('#viewer');
    this.viewer = null;
    this.urls = [];
    this.current = null;
    this.playButton = $('#play-toggle');
    this.scrub = $('#scrub');
    this.playButton.addEventListener('click', () => this.togglePlay());
    this.scrub.addEventListener('input', () => {
      if (!this.viewer) return;
      this.viewer.seek(Number(this.scrub.value) * this.viewer.duration);
      this.showPlaying();
    });
    $('#reset-view').addEventListener('click', () => this.viewer && this.viewer.resetView());
    this.clipSelect = $('#clip-select');
    this.clipSelect.addEventListener('change', () => {
      if (!this.viewer) return;
      this.viewer.selectClip(Number(this.clipSelect.value));
      this.viewerBox.dataset.activeClip = this.clipSelect.selectedOptions[0].textContent;
      this.viewer.play();
      this.showPlaying();
    });
  }

  /** The animation picker: one option per glTF animation, shown when there are several. */
  showClips(names) {
    const options = names.map((name, i) => {
      const option = document.createElement('option');
      option.value = String(i);
      option.textContent = name;
      return option;
    });
    this.clipSelect.replaceChildren(...options);
    this.clipSelect.hidden = names.length < 2;
    this.viewerBox.dataset.clipNames = JSON.stringify(names);
    this.viewerBox.dataset.activeClip = names[0] || '';
  }

  togglePlay() {
    if (!this.viewer) return;
    if (this.viewer.playing) this.viewer.pause();
    else this.viewer.play();
    this.showPlaying();
  }

  showPlaying() {
    const playing = Boolean(this.viewer && this.viewer.playing);
    this.playButton.textContent = playing ? 'Pause' : 'Play';
    this.playButton.setAttribute('aria-pressed', String(playing));
  }

  onTime(time, duration) {
    $('#clock').textContent = `${time.toFixed(2)} / ${duration.toFixed(2)} s`;
    if (document.activeElement !== this.scrub) this.scrub.value = duration ? String(time / duration) : '0';
  }

  reset() {
    for (const url of this.urls) URL.revokeObjectURL(url);
    this.urls = [];
    $('#result-error').textContent = '';
    $('#report-summary').replaceChildren();
    this.showClips([]);
    for (const id of ['download-glb', 'download-mp4', 'download-report', ...Object.values(EXTRA_DOWNLOADS)]) {
      const link = $(`#${id}`);
      link.removeAttribute('href');
      link.setAttribute('aria-disabled', 'true');
    }
    const video = $('#preview-video');
    video.removeAttribute('src');
    video.load();
    if (this.viewer) this.viewer.clear();
    Object.assign(this.viewerBox.dataset, { state: 'idle', jobId: '', jointCount: '', animationDuration: '' });
  }

  /** Back to the empty panel (when the API key changes, another key's results must go). */
  close() {
    this.current = null;
    this.reset();
    $('#result-empty').hidden = false;
    $('#result-body').hidden = true;
  }

  async show(job) {
    const id = jobId(job);
    this.current = id;
    this.reset();
    $('#result-empty').hidden = true;
    $('#result-body').hidden = false;
    $('#result-caption').textContent = `“${job.prompt || ''}” — job ${id.slice(0, 8)}`;
    this.viewerBox.dataset.jobId = id;
    $('#result').scrollIntoView({ behavior: 'smooth', block: 'start' });
    const results = await Promise.allSettled([this.showGlb(job), this.showVideo(job), this.showReport(job),
                                              this.linkDownloads(job)]);
    if (this.current !== id) return;
    const failures = results.filter((r) => r.status === 'rejected').map((r) => r.reason.message);
    $('#result-error').textContent = failures.join(' ');
  }

  /** Download an artifact and point its download link at it; null once another job is shown. */
  async fetchArtifact(job, name, linkId) {
    const blob = await (await api(artifactUrl(job, name))).blob();
    if (this.current !== jobId(job)) return null;
    const url = URL.createObjectURL(blob);
    this.urls.push(url);
    const link = $(`#${linkId}`);
    link.href = url;
    link.removeAttribute('aria-disabled');
    return { blob, url };
  }

  async showGlb(job) {
    const id = jobId(job);
    this.viewerBox.dataset.state = 'loading';
    try {
      const artifact = await this.fetchArtifact(job, 'animation.glb', 'download-glb');
      if (!artifact) return;
      if (!webglAvailable()) throw new Error('This browser cannot show 3D (WebGL is unavailable); the video and downloads still work.');
      this.viewer ||= new Viewer(this.viewerBox, { onTime: (t, d) => this.onTime(t, d) });
      const facts = await this.viewer.loadGltf(await artifact.blob.arrayBuffer());
      if (this.current !== id) return;
      Object.assign(this.viewerBox.dataset, {
        state: 'ready',
        jointCount: String(facts.jointCount),
        animationDuration: facts.duration.toFixed(6),
        clipCount: String(facts.clipCount),
        vertexCount: String(facts.vertexCount),
      });
      this.showClips(facts.clipNames || []);
      this.showPlaying();
    } catch (error) {
      if (this.current !== id) return;
      this.viewerBox.dataset.state = 'error';
      throw new Error(`3D viewer: ${error.message}`);
    }
  }

  /** Download links for the other formats the job wrote (GIF, sprite sheet, WebM). */
  async linkDownloads(job) {
    const listed = new Set((job.artifacts || []).map((a) => a.name));
    await Promise.all(Object.entries(EXTRA_DOWNLOADS)
      .filter(([name]) => listed.has(name))
      .map(([name, linkId]) => this.fetchArtifact(job, name, linkId)));
  }

  async showVideo(job) {
    const artifact = await this.fetchArtifact(job, 'preview.mp4', 'download-mp4');
    if (!artifact) return;
    const video = $('#preview-video');
    video.src = artifact.url;
    video.play().catch(() => {});   // autoplay may be refused; the controls remain
  }

  async showReport(job) {
    const artifact = await this.fetchArtifact(job, 'report.json', 'download-report');
    if (!artifact) return;
    let report;
    try {
      report = JSON.parse(await artifact.blob.text());
    } catch {
      return;
    }
    const summary = $('#report-summary');
    for (const [label, value] of reportRows(report)) {
      const term = document.createElement('dt');
      term.textContent = label;
      const detail = document.createElement('dd');
      detail.textContent = value;
      summary.append(term, detail);
    }
  }
}

// ---------------------------------------------------------------------------------------------
// The form

function setupJobForm(upload, jobs, crop) {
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
    const kind = uploadKind(file);
    const body = new FormData();
    body.append(kind, file, file.name);
    const mask = $('#mask').files[0];
    if (mask && kind === 'sketch') body.append('mask', mask, mask.name);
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
      jobs.upsert(job);
      jobs.followed = jobId(job);
      if (TERMINAL.has(job.status)) jobs.finished(jobId(job));
      else jobs.watch(jobId(job));
    } catch (problem) {
      if (problem instanceof ApiProblem) {
        idempotencyKey = null;
        showProblem(problem, $('#form-error'));
      } else {
        $('#form-error').textContent = `Could not reach the service (${problem.message}). Press Animate to retry.`;
      }
    } finally {
      submit.disabled = false;
      submit.textContent = 'Animate';
    }
  });
}

function main() {
  const result = new ResultPanel();
  const jobs = new JobList({ onOpen: (job) => result.show(job) });
  const upload = new UploadField();
  const crop = new CropBox($('#preview-image'), $('#crop-box'), $('#crop-clear'), $('#crop-note'));
  setupKeyForm(() => {
    result.close();
    jobs.refresh();
  });
  setupJobForm(upload, jobs, crop);
  jobs.refresh();
  document.body.dataset.ready = 'true';
}

main();
