// A crop box the user draws on the preview of a drawing: press and drag over the picture. The
// box is kept in the image's own (displayed) pixels — the browser shows a photo upright by its
// EXIF orientation, as the service reads it — and sent as `options.crop` = [x, y, width, height].

const MIN_SIDE = 16;   // the service refuses a crop smaller than 16 × 16 pixels

export class CropBox {
  /** @param {HTMLImageElement} image  @param {HTMLElement} box  @param {HTMLButtonElement} clear */
  constructor(image, box, clear, note) {
    this.image = image;
    this.box = box;
    this.clearButton = clear;
    this.note = note;
    this.crop = null;    // [x, y, w, h] in image pixels, or null for the whole image
    this.start = null;
    image.draggable = false;
    image.addEventListener('pointerdown', (event) => this.begin(event));
    image.addEventListener('pointermove', (event) => this.drag(event));
    image.addEventListener('pointerup', (event) => this.end(event));
    image.addEventListener('load', () => this.clear());
    clear.addEventListener('click', () => this.clear());
    window.addEventListener('resize', () => this.show());
  }

  /** Image pixels under a pointer event, clamped to the picture. */
  pixelAt(event) {
    const r = this.image.getBoundingClientRect();
    const sx = this.image.naturalWidth / r.width;
    const sy = this.image.naturalHeight / r.height;
    return [Math.min(Math.max((event.clientX - r.left) * sx, 0), this.image.naturalWidth),
            Math.min(Math.max((event.clientY - r.top) * sy, 0), this.image.naturalHeight)];
  }

  begin(event) {
    if (!this.image.naturalWidth) return;
    event.preventDefault();
    this.image.setPointerCapture(event.pointerId);
    this.start = this.pixelAt(event);
  }

  drag(event) {
    if (!this.start) return;
    const [x1, y1] = this.pixelAt(event);
    const [x0, y0] = this.start;
    this.crop = [Math.round(Math.min(x0, x1)), Math.round(Math.min(y0, y1)),
                 Math.round(Math.abs(x1 - x0)), Math.round(Math.abs(y1 - y0))];
    this.show();
  }

  end(event) {
    if (!this.start) return;
    this.drag(event);
    this.start = null;
    if (this.crop && (this.crop[2] < MIN_SIDE || this.crop[3] < MIN_SIDE)) this.crop = null;  // a click
    this.show();
  }

  clear() {
    this.crop = null;
    this.start = null;
    this.show();
  }

  /** Place the box over the picture (CSS pixels relative to the picture's container). */
  show() {
    const has = Boolean(this.crop);
    this.box.hidden = !has;
    this.clearButton.hidden = !has;
    this.note.textContent = has ? `Using only ${this.crop[2]} × ${this.crop[3]} px at (${this.crop[0]}, ${this.crop[1]})`
                                : 'Drag over the picture to use only part of it.';
    if (!has) return;
    const k = this.image.clientWidth / this.image.naturalWidth;
    const [x, y, w, h] = this.crop;
    Object.assign(this.box.style, { left: `${this.image.offsetLeft + x * k}px`, top: `${this.image.offsetTop + y * k}px`,
                                    width: `${w * k}px`, height: `${h * k}px` });
  }
}
