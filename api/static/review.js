// The review step of a drawing job: the silhouette (tinted) and the skeleton over the drawing.
// The person drags joints (mouse, touch or arrow keys), paints or erases the silhouette, or
// draws a crop box, then re-animates: a corrections job (`from_job` with `joints` and/or `mask`,
// and `options.crop`), which rigs the drawing again from what they fixed.
//
// Coordinates: everything is kept in the drawing's displayed pixels (joints.json `image`, the
// frame the service reads: EXIF-upright), origin top-left; the screen shows it scaled. It is
// the whole upload, also for a cropped job (input.png and mask.png have its size), so a new
// crop box is drawn and sent in the same pixels; a crop alone rigs the drawing again.

import { $, apiJson, artifactUrl, fetchBlob, jobId, newIdempotencyKey } from './api.js';

// The silhouette's colour; the canvas holds it opaque and CSS shows it translucent, so painting
// over paint does not darken it.
const TINT = [58, 86, 212];
const JOINT_RADIUS_PX = 7;           // on screen
const LABEL_WIDTH_PX = 70;           // a label's room on screen, for decluttering
const LABEL_HEIGHT_PX = 14;
const MIN_CROP = 16;                 // the service refuses a smaller crop

function loadImage(blob) {
  return new Promise((resolve, reject) => {
    const image = new Image();
    image.onload = () => resolve(image);
    image.onerror = () => reject(new Error('the picture could not be decoded'));
    image.src = URL.createObjectURL(blob);
  });
}

const svgElement = (tag, attrs = {}) => {
  const node = document.createElementNS('http://www.w3.org/2000/svg', tag);
  for (const [name, value] of Object.entries(attrs)) node.setAttribute(name, String(value));
  return node;
};

/** A readable joint name: "left hand" for label hand, side left; the joint's own name else. */
function jointTitle(joint) {
  const side = joint.side && joint.side !== 'center' ? `${joint.side} ` : '';
  const label = (joint.label || joint.name || `joint ${joint.index}`).replace(/_/g, ' ');
  return `${side}${label}`;
}

export class ReviewEditor {
  /** @param {{onCreated: (job: object) => void}} hooks  called with the corrections job */
  constructor({ onCreated }) {
    this.onCreated = onCreated;
    this.section = $('#review');
    this.stage = $('#review-stage');
    this.image = $('#review-image');
    this.maskCanvas = $('#review-mask');     // drawing-pixel resolution, tinted where inside
    this.svg = $('#review-joints');
    this.cropBox = $('#review-crop');
    this.job = null;
    this.generation = 0;
    this.stroke = null;                      // the pointer gesture in progress
    this.stage.addEventListener('pointerdown', (event) => this.pointerDown(event));
    this.stage.addEventListener('pointermove', (event) => this.pointerMove(event));
    this.stage.addEventListener('pointerup', (event) => this.pointerUp(event));
    this.stage.addEventListener('pointercancel', (event) => this.pointerUp(event));
    this.svg.addEventListener('keydown', (event) => this.keyDown(event));
    for (const radio of document.querySelectorAll('input[name="review-tool"]')) {
      radio.addEventListener('change', () => this.setTool(radio.value));
    }
    $('#review-submit').addEventListener('click', () => this.submit());
    $('#review-undo').addEventListener('click', () => this.job && this.show(this.job));
    new ResizeObserver(() => this.layout()).observe(this.stage);
  }

  get tool() {
    return document.querySelector('input[name="review-tool"]:checked').value;
  }

  setTool(tool) {
    this.stage.dataset.tool = tool;
  }

  /** Load the job's overlay data; hidden for a mesh job or one without joints.json. */
  async show(job) {
    const generation = ++this.generation;
    const names = new Set((job.artifacts || []).map((a) => a.name));
    this.section.hidden = true;
    this.job = null;
    $('#review-error').textContent = '';
    if (job.input_kind === 'mesh' || !names.has('joints.json') || !names.has('mask.png')) return;
    try {
      const picture = names.has('input.png') ? artifactUrl(job, 'input.png') : `/v1/jobs/${encodeURIComponent(jobId(job))}/input`;
      const [record, mask, drawing] = await Promise.all([
        apiJson(artifactUrl(job, 'joints.json')),
        fetchBlob(artifactUrl(job, 'mask.png')).then(loadImage),
        fetchBlob(picture).then(loadImage),
      ]);
      if (generation !== this.generation) return;
      this.job = job;
      this.record = record;
      this.width = record.image.width;
      this.height = record.image.height;
      this.original = record.joints.map((joint) => [...joint.pixel]);
      this.joints = record.joints.map((joint) => ({ ...joint, pixel: [...joint.pixel] }));
      this.maskEdited = false;
      this.crop = null;
      this.image.src = drawing.src;
      this.drawMask(mask);
      this.drawJoints();
      this.section.hidden = false;
      this.setTool(this.tool);
      this.layout();
      this.showStatus();
    } catch (error) {
      if (generation !== this.generation) return;
      this.section.hidden = false;
      $('#review-error').textContent = `The rig cannot be reviewed: ${error.message}`;
    }
  }

  /** The mask image → the tint canvas at the drawing's size (white inside = tinted). */
  drawMask(mask) {
    const canvas = this.maskCanvas;
    canvas.width = this.width;
    canvas.height = this.height;
    const context = canvas.getContext('2d', { willReadFrequently: true });
    context.drawImage(mask, 0, 0, this.width, this.height);
    const pixels = context.getImageData(0, 0, this.width, this.height);
    const data = pixels.data;
    for (let i = 0; i < data.length; i += 4) {
      const inside = data[i] > 127;
      data[i] = TINT[0];
      data[i + 1] = TINT[1];
      data[i + 2] = TINT[2];
      data[i + 3] = inside ? 255 : 0;
    }
    context.putImageData(pixels, 0, 0);
  }

  drawJoints() {
    this.svg.setAttribute('viewBox', `0 0 ${this.width} ${this.height}`);
    this.svg.replaceChildren();
    const bones = svgElement('g', { class: 'bones' });
    const marks = svgElement('g', { class: 'marks' });
    for (const joint of this.joints) {
      if (joint.parent_index >= 0) {
        bones.append(svgElement('line', { 'data-child': joint.index, class: 'bone' }));
      }
      const mark = svgElement('g', {
        class: 'joint', tabindex: 0, role: 'button', 'data-index': joint.index,
        'aria-roledescription': 'joint',
      });
      mark.append(svgElement('circle', { class: 'joint-dot' }));
      const label = svgElement('text', { class: 'joint-label' });
      label.textContent = jointTitle(joint);
      mark.append(label);
      marks.append(mark);
    }
    this.svg.append(bones, marks);
    this.placeJoints();
  }

  /** Screen pixels per drawing pixel. */
  get scale() {
    return this.image.clientWidth / this.width || 1;
  }

  layout() {
    if (!this.job) return;
    this.placeJoints();
    this.placeCrop();
  }

  placeJoints() {
    const k = this.scale;
    for (const joint of this.joints) {
      const [x, y] = joint.pixel;
      const mark = this.svg.querySelector(`.joint[data-index="${joint.index}"]`);
      const dot = mark.querySelector('circle');
      Object.entries({ cx: x, cy: y, r: JOINT_RADIUS_PX / k }).forEach(([n, v]) => dot.setAttribute(n, v));
      // A character faces the viewer: its right side is on the left, so are the labels.
      const leftward = joint.side === 'right';
      const label = mark.querySelector('text');
      label.setAttribute('text-anchor', leftward ? 'end' : 'start');
      label.setAttribute('x', x + ((leftward ? -1 : 1) * (JOINT_RADIUS_PX + 3)) / k);
      label.setAttribute('y', y + 4 / k);
      label.setAttribute('font-size', 12 / k);
      mark.dataset.x = x.toFixed(1);
      mark.dataset.y = y.toFixed(1);
      mark.setAttribute('aria-label', `${jointTitle(joint)}, at ${Math.round(x)}, ${Math.round(y)}`);
      const moved = this.moved(joint);
      mark.classList.toggle('moved', moved);
      for (const line of this.svg.querySelectorAll(`line[data-child="${joint.index}"]`)) this.placeBone(line);
      for (const child of this.joints.filter((j) => j.parent_index === joint.index)) {
        const line = this.svg.querySelector(`line[data-child="${child.index}"]`);
        if (line) this.placeBone(line);
      }
    }
    this.svg.style.setProperty('--stroke', `${2 / k}px`);
    this.declutterLabels();
  }

  /** Where joints crowd (hands, a spine drawn in short bones), only the first label of a
   * cluster shows; the others appear when their joint is hovered or focused. */
  declutterLabels() {
    const k = this.scale;
    const shown = [];
    for (const joint of this.joints) {
      const [x, y] = joint.pixel.map((v) => v * k);
      const side = joint.side === 'right' ? -1 : 1;   // which way its label runs
      const crowded = shown.some(([sx, sy, sside]) => sside === side
        && Math.abs(sx - x) < LABEL_WIDTH_PX && Math.abs(sy - y) < LABEL_HEIGHT_PX);
      this.svg.querySelector(`.joint[data-index="${joint.index}"]`).classList.toggle('crowded', crowded);
      if (!crowded) shown.push([x, y, side]);
    }
  }

  placeBone(line) {
    const child = this.joints[Number(line.dataset.child)];
    const parent = this.joints[child.parent_index];
    Object.entries({ x1: parent.pixel[0], y1: parent.pixel[1], x2: child.pixel[0], y2: child.pixel[1] })
      .forEach(([n, v]) => line.setAttribute(n, v));
    line.setAttribute('stroke-width', 2 / this.scale);
  }

  moved(joint) {
    const [x0, y0] = this.original[joint.index];
    return Math.hypot(joint.pixel[0] - x0, joint.pixel[1] - y0) >= 0.5;
  }

  /** Drawing pixels under a pointer event, clamped to the drawing. */
  pixelAt(event) {
    const r = this.image.getBoundingClientRect();
    const k = this.width / r.width;
    return [Math.min(Math.max((event.clientX - r.left) * k, 0), this.width),
            Math.min(Math.max((event.clientY - r.top) * k, 0), this.height)];
  }

  pointerDown(event) {
    if (!this.job || event.button > 0) return;
    const tool = this.tool;
    const mark = event.target.closest('.joint');
    if (tool === 'joints' && !mark) return;
    event.preventDefault();
    this.stage.setPointerCapture(event.pointerId);
    const at = this.pixelAt(event);
    if (tool === 'joints') {
      mark.focus();
      const joint = this.joints[Number(mark.dataset.index)];
      // Keep the grab offset, so the joint does not jump under the finger.
      this.stroke = { tool, joint, offset: [joint.pixel[0] - at[0], joint.pixel[1] - at[1]] };
    } else if (tool === 'crop') {
      this.stroke = { tool, start: at };
    } else {
      this.stroke = { tool, last: at };
      this.paint(at, at, tool === 'erase');
    }
  }

  pointerMove(event) {
    if (!this.stroke) return;
    const at = this.pixelAt(event);
    const stroke = this.stroke;
    if (stroke.tool === 'joints') {
      this.moveJoint(stroke.joint, [at[0] + stroke.offset[0], at[1] + stroke.offset[1]]);
    } else if (stroke.tool === 'crop') {
      const [x0, y0] = stroke.start;
      this.crop = [Math.round(Math.min(x0, at[0])), Math.round(Math.min(y0, at[1])),
                   Math.round(Math.abs(at[0] - x0)), Math.round(Math.abs(at[1] - y0))];
      this.placeCrop();
    } else {
      this.paint(stroke.last, at, stroke.tool === 'erase');
      stroke.last = at;
    }
  }

  pointerUp(event) {
    if (!this.stroke) return;
    this.pointerMove(event);
    if (this.stroke.tool === 'crop' && this.crop && (this.crop[2] < MIN_CROP || this.crop[3] < MIN_CROP)) {
      this.crop = null;   // a click, not a box
      this.placeCrop();
    }
    this.stroke = null;
    this.showStatus();
  }

  /** Arrow keys move the focused joint by one screen pixel (Shift: ten); Tab moves between joints. */
  keyDown(event) {
    const mark = event.target.closest('.joint');
    const steps = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] };
    if (!mark || !steps[event.key]) return;
    event.preventDefault();
    const joint = this.joints[Number(mark.dataset.index)];
    const step = (event.shiftKey ? 10 : 1) / this.scale;
    const [dx, dy] = steps[event.key];
    this.moveJoint(joint, [joint.pixel[0] + dx * step, joint.pixel[1] + dy * step]);
    this.showStatus();
  }

  moveJoint(joint, [x, y]) {
    joint.pixel = [Math.min(Math.max(x, 0), this.width), Math.min(Math.max(y, 0), this.height)];
    this.placeJoints();
  }

  /** Paint (or erase) a round brush along the segment a → b, in drawing pixels. */
  paint(a, b, erase) {
    const context = this.maskCanvas.getContext('2d');
    const radius = Number($('#brush-size').value) / 2 / this.scale;
    context.save();
    context.globalCompositeOperation = erase ? 'destination-out' : 'source-over';
    context.strokeStyle = `rgb(${TINT.join(',')})`;
    context.lineWidth = radius * 2;
    context.lineCap = 'round';
    context.beginPath();
    context.moveTo(a[0], a[1]);
    context.lineTo(b[0], b[1]);
    context.stroke();
    context.restore();
    this.maskEdited = true;
  }

  placeCrop() {
    this.cropBox.hidden = !this.crop;
    if (!this.crop) return;
    const k = this.scale;
    const [x, y, w, h] = this.crop;
    Object.assign(this.cropBox.style, { left: `${x * k}px`, top: `${y * k}px`, width: `${w * k}px`, height: `${h * k}px` });
  }

  showStatus() {
    const moved = this.joints.filter((joint) => this.moved(joint)).length;
    const parts = [];
    if (moved) parts.push(`${moved} joint${moved > 1 ? 's' : ''} moved`);
    if (this.maskEdited) parts.push('silhouette edited');
    if (this.crop) parts.push(`crop ${this.crop[2]} × ${this.crop[3]} px at (${this.crop[0]}, ${this.crop[1]})`);
    $('#review-status').textContent = parts.length ? `Changes: ${parts.join(', ')}.` : 'No changes yet.';
    this.section.dataset.changes = String(parts.length);
  }

  /** The edited silhouette as a PNG: white inside, black outside, at the drawing's size. */
  maskPng() {
    const source = this.maskCanvas.getContext('2d').getImageData(0, 0, this.width, this.height).data;
    const out = document.createElement('canvas');
    out.width = this.width;
    out.height = this.height;
    const context = out.getContext('2d');
    const pixels = context.createImageData(this.width, this.height);
    for (let i = 0; i < source.length; i += 4) {
      const value = source[i + 3] > 127 ? 255 : 0;
      pixels.data[i] = pixels.data[i + 1] = pixels.data[i + 2] = value;
      pixels.data[i + 3] = 255;
    }
    context.putImageData(pixels, 0, 0);
    return new Promise((resolve) => out.toBlob(resolve, 'image/png'));
  }

  async submit() {
    $('#review-error').textContent = '';
    const job = this.job;
    if (!job) return;
    const moved = this.joints.some((joint) => this.moved(joint));
    if (!moved && !this.maskEdited && !this.crop) {
      $('#review-error').textContent = 'Nothing has changed yet: move a joint, paint the silhouette or draw a crop box first.';
      return;
    }
    const body = new FormData();
    body.append('from_job', jobId(job));
    body.append('prompt', job.prompt || '');
    if (moved) {
      const record = { ...this.record, joints: this.joints.map((joint) => ({ ...joint, pixel: joint.pixel.map((v) => Math.round(v * 100) / 100) })) };
      body.append('joints', new Blob([JSON.stringify(record)], { type: 'application/json' }), 'joints.json');
    }
    if (this.maskEdited) body.append('mask', await this.maskPng(), 'mask.png');
    if (this.crop) body.append('options', JSON.stringify({ ...(job.options || {}), crop: this.crop }));
    const button = $('#review-submit');
    button.disabled = true;
    try {
      const created = await apiJson('/v1/jobs', { method: 'POST', body, headers: { 'Idempotency-Key': newIdempotencyKey() } });
      $('#review-status').textContent = 'Re-animating with your corrections: follow the new job in the list.';
      this.onCreated(created);
    } catch (problem) {
      $('#review-error').textContent = problem.message;
      $('#review-error').dataset.code = problem.code || '';
    } finally {
      button.disabled = false;
    }
  }
}
