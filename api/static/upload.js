// The upload field: a drawing or a mesh, checked here by type and size before anything is sent
// (the service checks again), with a preview: the picture (where a crop box can be drawn) or
// the mesh in a small 3D view.

import { $ } from './api.js';
import { Viewer, webglAvailable } from './viewer.js';

const IMAGE_EXTENSIONS = ['png', 'jpg', 'jpeg', 'webp', 'heic', 'heif'];
const IMAGE_TYPES = ['image/png', 'image/jpeg', 'image/webp', 'image/heic', 'image/heif'];
const MESH_EXTENSIONS = ['glb', 'gltf', 'obj', 'ply'];
export const WRONG_TYPE_MESSAGE = 'This file is not a drawing or a mesh: use a PNG, JPEG, WebP or HEIC '
  + 'photo of the drawing, or a GLB/glTF/OBJ/PLY mesh.';
const MIB = 1024 * 1024;

export function extensionOf(name) {
  const dot = name.lastIndexOf('.');
  return dot < 0 ? '' : name.slice(dot + 1).toLowerCase();
}

/** `sketch` for images, `mesh` for 3D files, by extension then by MIME type; null for neither
 * (a PDF, a text file, a video...). */
export function uploadKind(file) {
  const ext = extensionOf(file.name);
  if (IMAGE_EXTENSIONS.includes(ext)) return 'sketch';
  if (MESH_EXTENSIONS.includes(ext)) return 'mesh';
  if (!ext && IMAGE_TYPES.includes(file.type)) return 'sketch';
  return null;
}

/** "25 MB" for 26214400 bytes (the binary megabytes the service counts in). */
export function megabytes(bytes) {
  const mb = bytes / MIB;
  return `${Number.isInteger(mb) ? mb : mb.toFixed(1)} MB`;
}

/** Why `file` cannot be sent, as `{code, message}` (the service's error codes), or null. */
export function uploadProblem(file, limits) {
  if (!uploadKind(file)) return { code: 'unsupported_format', message: WRONG_TYPE_MESSAGE };
  if (file.size === 0) return { code: 'empty_upload', message: 'This file is empty.' };
  const limit = limits && limits.max_upload_bytes;
  if (limit && file.size > limit) {
    return { code: 'upload_too_large',
             message: `This file is ${megabytes(file.size)}; the limit is ${megabytes(limit)} per upload. `
               + 'A smaller photo of the drawing works just as well.' };
  }
  return null;
}

export class UploadField {
  constructor() {
    this.input = $('#upload');
    this.zone = $('#dropzone');
    this.limits = null;          // the service's, once known (`GET /limits`)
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

  setLimits(limits) {
    this.limits = limits;
    $('#upload-limit').textContent = limits ? `, up to ${megabytes(limits.max_upload_bytes)}` : '';
  }

  get file() {
    return this.input.files[0] || null;
  }

  /** Show why the chosen file cannot be sent; true when it can. */
  check() {
    const file = this.file;
    const problem = file ? uploadProblem(file, this.limits) : null;
    const slot = $('#upload-error');
    slot.textContent = problem ? problem.message : '';
    slot.dataset.code = problem ? problem.code : '';
    if (problem) this.input.setAttribute('aria-invalid', 'true');
    else this.input.removeAttribute('aria-invalid');
    return !problem;
  }

  async update() {
    const generation = ++this.generation;
    const file = this.file;
    const image = $('#preview-image');
    const meshBox = $('#preview-mesh');
    if (this.previewUrl) URL.revokeObjectURL(this.previewUrl);
    this.previewUrl = null;
    image.hidden = true;
    meshBox.hidden = true;
    if (this.meshViewer) this.meshViewer.clear();
    const acceptable = this.check();
    $('#upload-preview').hidden = !file || !acceptable;
    if (!file || !acceptable) return;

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
      note.textContent += ' (no preview: the file could not be read as a mesh)';
    }
  }
}
