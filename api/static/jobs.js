// The jobs list: one card per job of this key, followed live (server-sent events, else
// polling) until it ends, with its input thumbnail, stage times, and cancel / retry / remove.

import {
  $, ApiProblem, TERMINAL, api, apiJson, fetchBlob, jobId, artifactUrl, listItems,
  newIdempotencyKey, serverSentEvents, showProblem, storedKey,
} from './api.js';

const POLL_MS = 1500;
const PAGE_SIZE = 20;
// A file name for a job's upload when it is sent again (the service sniffs the content anyway).
const UPLOAD_EXTENSIONS = {
  'image/png': 'png', 'image/jpeg': 'jpg', 'image/webp': 'webp', 'image/heic': 'heic', 'image/heif': 'heif',
  'model/gltf-binary': 'glb', 'model/gltf+json': 'gltf', 'model/obj': 'obj', 'application/ply': 'ply',
};

export function formatSeconds(seconds) {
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
  if (stage.state === 'done') return formatSeconds(stage.seconds) || '✓';
  if (stage.state === 'running') return `${Math.round(stage.fraction * 100)}%`;
  if (stage.state === 'failed' || stage.state === 'canceled') return stage.state;
  return '';
}

export class JobList {
  constructor({ onOpen, onLoaded = () => {} }) {
    this.list = $('#jobs');
    this.onLoaded = onLoaded;    // (number of jobs) after each refresh of the list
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
      this.onLoaded(this.jobs.size);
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
    $('.job-retry', card).addEventListener('click', () => this.retry(id));
    $('.job-remove', card).addEventListener('click', () => this.remove(id));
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
    badge.title = job.status === 'queued' ? 'Waiting for a free worker; nothing has run yet' : '';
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
    if (job.status === 'queued') {
      message = job.queue_position != null
        ? `Waiting for a worker — position ${job.queue_position} in the queue` : 'Waiting for a worker';
    }
    $('.job-message', card).textContent = message;
    const error = job.error ? `${job.error.message || ''} (${job.error.code})` : 'The job failed.';
    $('.job-error', card).textContent = job.status === 'failed' ? error : '';
    $('.job-open', card).hidden = job.status !== 'succeeded';
    $('.job-cancel', card).hidden = TERMINAL.has(job.status);
    const ended = job.status === 'failed' || job.status === 'canceled';
    $('.job-retry', card).hidden = !ended;
    $('.job-remove', card).hidden = !ended;
    this.showThumbnail(card, job);
  }

  /** The drawing the job was made from (whatever became of the job): its small upright copy
   * (`input_thumbnail.png`, else the full-size `input.png` of a job made before there were
   * thumbnails) once the job has one, else the upload itself; a mesh job shows its rendered
   * thumbnail once it has one. */
  async showThumbnail(card, job) {
    const img = $('.job-thumb', card);
    const names = new Set((job.artifacts || []).map((a) => a.name));
    let source = null;
    if (job.input_kind === 'mesh') source = names.has('thumbnail.png') ? artifactUrl(job, 'thumbnail.png') : null;
    else if (names.has('input_thumbnail.png')) source = artifactUrl(job, 'input_thumbnail.png');
    else source = names.has('input.png') ? artifactUrl(job, 'input.png') : `/v1/jobs/${encodeURIComponent(jobId(job))}/input`;
    if (!source || img.dataset.source === source) return;
    img.dataset.source = source;
    try {
      const blob = await fetchBlob(source);
      if (img.src.startsWith('blob:')) URL.revokeObjectURL(img.src);
      img.src = URL.createObjectURL(blob);
      img.alt = job.input_kind === 'mesh' ? 'Rendered thumbnail' : 'The drawing';
      img.hidden = false;
    } catch {
      img.hidden = true;   // a thumbnail is decoration; the job card still says everything
    }
  }

  /** Submit a failed or canceled job again: the same upload (and mask), prompt and options. */
  async retry(id) {
    const job = this.jobs.get(id);
    const card = this.card(id);
    $('.job-error', card).textContent = '';
    try {
      const base = `/v1/jobs/${encodeURIComponent(id)}/input`;
      const upload = await fetchBlob(base);
      const body = new FormData();
      body.append(job.input_kind === 'mesh' ? 'mesh' : 'sketch', upload,
                  `upload.${UPLOAD_EXTENSIONS[upload.type] || 'bin'}`);
      const mask = await fetchBlob(`${base}/mask`).catch(() => null);
      if (mask) body.append('mask', mask, 'mask.png');
      body.append('prompt', job.prompt || '');
      if (job.options) body.append('options', JSON.stringify(job.options));
      const created = await apiJson('/v1/jobs', { method: 'POST', body, headers: { 'Idempotency-Key': newIdempotencyKey() } });
      this.add(created);
    } catch (problem) {
      $('.job-error', card).textContent = `Could not retry: ${problem.message}`;
    }
  }

  /** Remove a finished job and its files from the service, then its card. */
  async remove(id) {
    try {
      await api(`/v1/jobs/${encodeURIComponent(id)}/record`, { method: 'DELETE' });
    } catch (problem) {
      if (!(problem instanceof ApiProblem && problem.status === 404)) {
        this.showListProblem(problem);
        return;
      }
    }
    const card = this.card(id);
    const next = card && (card.nextElementSibling || card.previousElementSibling);
    if (card) card.remove();
    this.jobs.delete(id);
    $('#announcer').textContent = 'Job removed.';
    // Keep the keyboard user in the list rather than at the top of the page.
    if (next) $('button:not([hidden])', next)?.focus();
    this.updateEmpty();
  }

  card(id) {
    return this.list.querySelector(`[data-job-id="${CSS.escape(id)}"]`);
  }

  /** A job just created on this page: its card goes on top and is followed to its end. */
  add(job) {
    this.upsert(job);
    const id = jobId(job);
    this.followed = id;
    if (TERMINAL.has(job.status)) this.finished(id);
    else this.watch(id);
    // On a phone the form is above the list: bring the new card into view.
    if (window.matchMedia('(max-width: 959px)').matches) {
      this.card(id).scrollIntoView({ behavior: 'smooth', block: 'center' });
    }
    return id;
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
