// The page's client of the service's /v1 API (same origin): the stored key, requests, error
// answers, artifact URLs, server-sent events, and where an error is shown on the page.

export const KEY_STORAGE = 'sketch2motion.apiKey';
export const TERMINAL = new Set(['succeeded', 'failed', 'canceled']);
export const $ = (selector, root = document) => root.querySelector(selector);

/** An error answer of the API, carrying its `{code, message, field}` body. */
export class ApiProblem extends Error {
  constructor(status, body, retryAfter) {
    super(body.message || `HTTP ${status}`);
    this.status = status;
    this.code = body.code || 'http_error';
    this.field = body.field || null;
    this.retryAfter = retryAfter;
  }
}

export function storedKey() {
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

export async function api(path, { method = 'GET', body, headers = {}, signal } = {}) {
  const key = storedKey();
  const allHeaders = { Accept: 'application/json', ...headers };
  if (key) allHeaders.Authorization = `Bearer ${key}`;
  const response = await fetch(path, { method, body, headers: allHeaders, signal });
  if (!response.ok) throw await problemFrom(response);
  return response;
}

export async function apiJson(path, options) {
  const response = await api(path, options);
  return response.status === 204 ? null : response.json();
}

export function jobId(job) {
  return String(job.id);
}

/** The URL of a job's artifact: the link the API gave (`links.artifacts`), else its route. */
export function artifactUrl(job, name) {
  const links = (job.links && job.links.artifacts) || {};
  const listed = Array.isArray(job.artifacts) ? job.artifacts.find((a) => a.name === name) : null;
  return links[name] || (listed && listed.url)
    || `/v1/jobs/${encodeURIComponent(jobId(job))}/artifacts/${encodeURIComponent(name)}`;
}

/** `GET /v1/jobs` answers `{data: [job...], next_cursor}`. */
export function listItems(page) {
  return { items: page.data || [], next: page.next_cursor || null };
}

/** Parse a `text/event-stream` body; yields `{event, data, id}` per dispatched event. */
export async function* serverSentEvents(response) {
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

export function newIdempotencyKey() {
  if (crypto.randomUUID) return crypto.randomUUID();
  const bytes = crypto.getRandomValues(new Uint8Array(16));
  return Array.from(bytes, (b) => b.toString(16).padStart(2, '0')).join('');
}


/** The service's upload limits and option defaults (`GET /limits`, public); null when the
 * service cannot be reached (the service still checks everything itself). */
export async function fetchLimits() {
  try {
    const response = await fetch('/limits', { headers: { Accept: 'application/json' } });
    return response.ok ? await response.json() : null;
  } catch {
    return null;
  }
}

/** Fetch an artifact (or any /v1 path) as a Blob, with the key. */
export async function fetchBlob(path) {
  return (await api(path)).blob();
}

// Field errors: an API error's `field` ("sketch", "prompt", "options.frames", ...) is shown next to
// the element whose data-field lists it, or its nearest listed parent path.

export function clearErrors(root = document) {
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
export function showProblem(problem, fallback) {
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
