// The result panel of one finished job: what the prompt became, the 3D viewer with its
// playback controls, the video, a download for every artifact the job has (named after the
// prompt), the report's summary, and the link that reopens the job.

import { $, api, artifactUrl, jobId } from './api.js';
import { formatSeconds } from './jobs.js';
import { Viewer, webglAvailable } from './viewer.js';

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

// Every artifact a person may want, in the order the downloads are listed:
// [artifact name, link id, label, file name suffix after the prompt's slug].
const DOWNLOADS = [
  ['animation.glb', 'download-glb', 'GLB (3D)', '.glb'],
  ['preview.mp4', 'download-mp4', 'MP4 video', '.mp4'],
  ['preview.gif', 'download-gif', 'GIF', '.gif'],
  ['preview.webm', 'download-webm', 'WebM video', '.webm'],
  ['sprites.png', 'download-sprites', 'Sprite sheet', '-sprites.png'],
  ['sprites.json', 'download-sprites-json', 'Sprite frames (JSON)', '-sprites.json'],
  ['animation.bvh', 'download-bvh', 'BVH motion', '.bvh'],
  ['rig.glb', 'download-rig', 'Rig only (GLB)', '-rig.glb'],
  ['report.json', 'download-report', 'Report (JSON)', '-report.json'],
];
const ARTICLES = new Set(['a', 'an', 'the']);

/** "a cat jumping!" → "cat-jumping": lower-case words without accents or articles; the job's
 * id when the prompt has no such word. */
export function slugFor(job) {
  const words = (job.prompt || '').normalize('NFKD').replace(/[\u0300-\u036f]/g, '').toLowerCase()
    .split(/[^a-z0-9]+/).filter((word) => word && !ARTICLES.has(word));
  const slug = words.slice(0, 8).join('-').slice(0, 60).replace(/-+$/, '');
  return slug || `job-${jobId(job).slice(0, 8)}`;
}

function valueAt(report, path) {
  return path.split('.').reduce((node, key) => (node == null ? undefined : node[key]), report);
}

function reportRows(report) {
  const rows = [];
  for (const [label, path, format] of REPORT_ROWS) {
    const value = valueAt(report, path);
    if (value != null && typeof value !== 'object') rows.push([label, format(value)]);
  }
  const timings = report.timings && typeof report.timings === 'object' ? Object.values(report.timings) : [];
  if (timings.length) rows.push(['Compute time', formatSeconds(timings.reduce((a, b) => a + Number(b), 0))]);
  return rows;
}

function fillList(list, rows) {
  list.replaceChildren();
  for (const [label, value] of rows) {
    const term = document.createElement('dt');
    term.textContent = label;
    const detail = document.createElement('dd');
    if (Array.isArray(value)) {
      const items = document.createElement('ul');
      for (const text of value) {
        const item = document.createElement('li');
        item.textContent = text;
        items.append(item);
      }
      detail.append(items);
    } else {
      detail.textContent = value;
    }
    list.append(term, detail);
  }
}

/** The note that says the prompt was not understood, or null. `read`: the job body's reading
 * by the word rules; `report`: what the job performed (its notes say what was substituted). */
export function misreadNote(read, report) {
  const note = report && (report.notes || []).find((text) => /not understood/i.test(text));
  if (note) return `The prompt was not understood, so a default motion was used: ${note}. Try a verb such as walk, jump, wave or dance.`;
  if (read && read.understood === false && !report) {
    return 'No motion word was recognised in the prompt; the service will guess one. Try a verb such as walk, jump, wave or dance.';
  }
  return null;
}

/** The rows of "What the prompt became". */
export function interpretationRows(read, report) {
  const rows = [];
  const performed = report && report.interpretation;
  const text = (performed && performed.text) || (read && read.text);
  if (text) rows.push(['Read as', text]);
  if (report && report.action) {
    const confidence = report.confidence != null ? `confidence ${percent(report.confidence)}` : '';
    // The program's own verb first when the single-action class differs ("sits down slowly":
    // verb sit, class idle), so the row says what the character does.
    const verb = performed && performed.main_verb;
    rows.push(['Action', verb && verb !== report.action
      ? `${verb} (single-action class ${report.action}${confidence ? `, ${confidence}` : ''})`
      : `${report.action}${confidence ? ` (${confidence})` : ''}`]);
  } else if (read && read.main_action) {
    rows.push(['Action', read.main_action]);
  }
  const unused = (performed && performed.unused_words) || (read && read.unused_words) || [];
  rows.push(['Words not used', unused.length ? unused.join(', ') : 'none']);
  if (performed && performed.negated && performed.negated.length) rows.push(['Ruled out', performed.negated.join(', ')]);
  const notes = ((report && report.notes) || []).filter((note) => !/not understood/i.test(note));
  if (notes.length) rows.push(['Notes', notes]);
  // A job of several clips: what each clip's prompt became.
  const clips = (report && Array.isArray(report.clips)) ? report.clips : [];
  if (clips.length > 1) {
    for (const clip of clips) {
      const reading = (clip.interpretation && clip.interpretation.text) || clip.action || '';
      rows.push([`Clip “${clip.name}”`, clip.prompt ? `“${clip.prompt}” → ${reading}` : reading]);
    }
  }
  return rows;
}

export class ResultPanel {
  constructor({ onShow = () => {} } = {}) {
    this.viewerBox = $('#viewer');
    this.viewer = null;
    this.urls = [];
    this.current = null;
    this.job = null;
    this.onShow = onShow;        // (job) once the panel shows a job
    this.playButton = $('#play-toggle');
    this.scrub = $('#scrub');
    this.playButton.addEventListener('click', () => this.togglePlay());
    this.scrub.addEventListener('input', () => {
      if (!this.viewer) return;
      this.viewer.seek(Number(this.scrub.value) * this.viewer.duration);
      this.showPlaying();
    });
    $('#reset-view').addEventListener('click', () => this.viewer && this.viewer.resetView());
    $('#speed-select').addEventListener('change', (event) => this.setSpeed(Number(event.target.value)));
    $('#clip-select').addEventListener('change', (event) => this.selectClip(Number(event.target.value)));
    $('#auto-rotate').addEventListener('click', () => this.toggleAutoRotate());
    $('#fullscreen').addEventListener('click', () => this.toggleFullscreen());
    document.addEventListener('fullscreenchange', () => {
      $('#fullscreen').textContent = document.fullscreenElement ? 'Exit full screen' : 'Full screen';
    });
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

  setSpeed(speed) {
    if (!this.viewer) return;
    this.viewer.setSpeed(speed);
    this.viewerBox.dataset.speed = String(speed);
  }

  toggleAutoRotate() {
    if (!this.viewer) return;
    this.viewer.setAutoRotate(!this.viewer.autoRotate);
    $('#auto-rotate').setAttribute('aria-pressed', String(this.viewer.autoRotate));
  }

  async toggleFullscreen() {
    // The figure goes full screen with its controls, so playback stays reachable.
    const figure = this.viewerBox.closest('figure');
    try {
      if (document.fullscreenElement) await document.exitFullscreen();
      else await figure.requestFullscreen();
    } catch (error) {
      $('#result-error').textContent = `Full screen is not available here (${error.message}).`;
    }
  }

  selectClip(index) {
    if (!this.viewer) return;
    this.viewer.selectClip(index);
    this.viewerBox.dataset.clip = String(index);
    this.viewerBox.dataset.animationDuration = this.viewer.duration.toFixed(6);
    if (!this.viewer.playing) this.viewer.play();
    this.showPlaying();
  }

  onTime(time, duration) {
    this.viewerBox.dataset.cameraHeight = this.viewer.cameraHeight.toFixed(4);
    $('#clock').textContent = `${time.toFixed(2)} / ${duration.toFixed(2)} s`;
    if (document.activeElement !== this.scrub) this.scrub.value = duration ? String(time / duration) : '0';
  }

  reset() {
    for (const url of this.urls) URL.revokeObjectURL(url);
    this.urls = [];
    $('#result-error').textContent = '';
    $('#report-summary').replaceChildren();
    $('#downloads').replaceChildren();
    $('#interpretation-facts').replaceChildren();
    $('#misread-note').hidden = true;
    $('#clip-field').hidden = true;
    $('#auto-rotate').setAttribute('aria-pressed', 'false');
    const video = $('#preview-video');
    video.removeAttribute('src');
    video.load();
    if (this.viewer) {
      this.viewer.clear();
      this.viewer.setAutoRotate(false);
    }
    Object.assign(this.viewerBox.dataset, { state: 'idle', jobId: '', jointCount: '', animationDuration: '', clip: '' });
  }

  /** Back to the empty panel (when the API key changes, another key's results must go). */
  close() {
    this.current = null;
    this.job = null;
    this.reset();
    $('#result-empty').hidden = false;
    $('#result-body').hidden = true;
  }

  async show(job) {
    const id = jobId(job);
    this.current = id;
    this.job = job;
    this.reset();
    $('#result-empty').hidden = true;
    $('#result-body').hidden = false;
    $('#result-caption').textContent = `“${job.prompt || ''}” — job ${id.slice(0, 8)}`;
    const link = $('#result-link');
    link.href = `#/jobs/${encodeURIComponent(id)}`;
    link.textContent = new URL(link.href, window.location.href).href;
    this.viewerBox.dataset.jobId = id;
    this.showInterpretation(job, null);
    this.listDownloads(job);
    this.onShow(job);
    $('#result').scrollIntoView({ behavior: 'smooth', block: 'start' });
    const results = await Promise.allSettled([this.showGlb(job), this.showVideo(job), this.showReport(job)]);
    if (this.current !== id) return;
    const failures = results.filter((r) => r.status === 'rejected').map((r) => r.reason.message);
    $('#result-error').textContent = failures.join(' ');
  }

  showInterpretation(job, report) {
    const note = misreadNote(job.interpretation, report);
    $('#misread-note').textContent = note || '';
    $('#misread-note').hidden = !note;
    fillList($('#interpretation-facts'), interpretationRows(job.interpretation, report));
  }

  /** One link per artifact the job has; each file is fetched when first needed. */
  listDownloads(job) {
    const names = new Set((job.artifacts || []).map((a) => a.name));
    const slug = slugFor(job);
    for (const [name, id, label, suffix] of DOWNLOADS) {
      if (!names.has(name)) continue;
      const link = document.createElement('a');
      Object.assign(link, { id, className: 'button secondary', textContent: label, download: `${slug}${suffix}` });
      link.dataset.artifact = name;
      link.dataset.fetched = 'false';   // fetched with the key on the first press (or when shown)
      link.href = '#';
      link.addEventListener('click', (event) => this.download(event, job, link));
      $('#downloads').append(link);
    }
  }

  async download(event, job, link) {
    if (link.dataset.fetched === 'true') return;   // the file is here: the browser saves it
    event.preventDefault();
    try {
      if (await this.fetchArtifact(job, link.dataset.artifact)) link.click();
    } catch (error) {
      $('#result-error').textContent = `Could not download ${link.dataset.artifact}: ${error.message}`;
    }
  }

  /** Download an artifact and point its download link at it; null once another job is shown. */
  async fetchArtifact(job, name) {
    const blob = await (await api(artifactUrl(job, name))).blob();
    if (this.current !== jobId(job)) return null;
    const url = URL.createObjectURL(blob);
    this.urls.push(url);
    const link = $(`#downloads [data-artifact="${name}"]`);
    if (link) {
      link.href = url;
      link.dataset.fetched = 'true';
    }
    return { blob, url };
  }

  async showGlb(job) {
    const id = jobId(job);
    this.viewerBox.dataset.state = 'loading';
    try {
      const artifact = await this.fetchArtifact(job, 'animation.glb');
      if (!artifact) return;
      if (!webglAvailable()) throw new Error('This browser cannot show 3D (WebGL is unavailable); the video and downloads still work.');
      this.viewer ||= new Viewer(this.viewerBox, { onTime: (t, d) => this.onTime(t, d) });
      this.setSpeed(Number($('#speed-select').value));
      const facts = await this.viewer.loadGltf(await artifact.blob.arrayBuffer());
      if (this.current !== id) return;
      this.showClipPicker(facts.clipNames);
      Object.assign(this.viewerBox.dataset, {
        state: 'ready',
        jointCount: String(facts.jointCount),
        animationDuration: facts.duration.toFixed(6),
        clipCount: String(facts.clipCount),
        clip: '0',
        vertexCount: String(facts.vertexCount),
      });
      this.showPlaying();
    } catch (error) {
      if (this.current !== id) return;
      this.viewerBox.dataset.state = 'error';
      throw new Error(`3D viewer: ${error.message}`);
    }
  }

  /** The animation picker, shown when the GLB has several clips. */
  showClipPicker(names) {
    const select = $('#clip-select');
    select.replaceChildren(...names.map((name, index) => new Option(name, String(index))));
    $('#clip-field').hidden = names.length < 2;
  }

  async showVideo(job) {
    const artifact = await this.fetchArtifact(job, 'preview.mp4');
    if (!artifact) return;
    const video = $('#preview-video');
    video.src = artifact.url;
    video.play().catch(() => {});   // autoplay may be refused; the controls remain
  }

  async showReport(job) {
    const artifact = await this.fetchArtifact(job, 'report.json');
    if (!artifact) return;
    let report;
    try {
      report = JSON.parse(await artifact.blob.text());
    } catch {
      throw new Error('The report of this job could not be read.');
    }
    this.report = report;
    this.showInterpretation(job, report);
    fillList($('#report-summary'), reportRows(report));
  }
}
