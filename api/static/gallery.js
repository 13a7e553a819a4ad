// The welcome panel: what the service makes, and example results (bundled GLBs made by the
// project's own pipeline, tools/make_web_examples.py) playing in small viewers. Each example's
// prompt can be copied into the form.

import { $ } from './api.js';
import { Viewer, webglAvailable } from './viewer.js';

const MANIFEST = '/static/examples/examples.json';
const HIDDEN_KEY = 'sketch2motion.welcomeHidden';
// Three viewers play at once, often rasterised in software: a modest frame rate is plenty.
const GALLERY_FPS = 15;

export class Gallery {
  /** @param {(prompt: string) => void} onUse  called with an example's prompt */
  constructor(onUse) {
    this.onUse = onUse;
    this.viewers = [];
    this.loaded = false;
    this.panel = $('#welcome');
    $('#welcome-hide').addEventListener('click', () => this.setHidden(true));
    $('#welcome-show').addEventListener('click', () => {
      this.setHidden(false);
      this.panel.scrollIntoView({ behavior: 'smooth', block: 'start' });
      $('#welcome-title').focus();
    });
  }

  /** Shown on a first visit (no jobs yet), unless the person hid it or asked for it. */
  update(hasJobs) {
    let stored = null;
    try {
      stored = localStorage.getItem(HIDDEN_KEY);
    } catch { /* storage refused: decide by the jobs */ }
    this.show(stored === 'false' || (stored === null && !hasJobs));
  }

  setHidden(hidden) {
    try {
      localStorage.setItem(HIDDEN_KEY, String(hidden));
    } catch { /* not kept: fine */ }
    this.show(!hidden);
  }

  show(visible) {
    this.panel.hidden = !visible;
    $('#welcome-show').hidden = visible;
    if (visible) this.load();
    for (const viewer of this.viewers) {
      if (visible) viewer.play();
      else viewer.pause();
    }
  }

  async load() {
    if (this.loaded) return;
    this.loaded = true;
    const list = $('#gallery');
    let manifest;
    try {
      manifest = await (await fetch(MANIFEST)).json();
    } catch {
      list.textContent = 'The examples could not be loaded.';
      return;
    }
    for (const example of manifest.examples) list.append(this.item(example));
    list.dataset.count = String(manifest.examples.length);
  }

  item(example) {
    const item = $('#gallery-template').content.firstElementChild.cloneNode(true);
    item.dataset.example = example.name;
    $('.gallery-prompt', item).textContent = `“${example.prompt}”`;
    $('.gallery-meaning', item).textContent = `${example.morphology}: ${example.read_as}`;
    const box = $('.viewer', item);
    box.setAttribute('aria-label', `Example result: ${example.prompt}`);
    $('.gallery-use', item).addEventListener('click', () => this.onUse(example.prompt));
    if (webglAvailable()) this.play(box, example);
    else box.textContent = 'WebGL is unavailable in this browser.';
    return item;
  }

  async play(box, example) {
    box.dataset.state = 'loading';
    try {
      const data = await (await fetch(`/static/examples/${example.file}`)).arrayBuffer();
      const viewer = new Viewer(box, {
        interactive: false, maxFps: GALLERY_FPS,
        onTime: (time) => { box.dataset.time = time.toFixed(3); },
      });
      const facts = await viewer.loadGltf(data, { autoplay: !this.panel.hidden });
      this.viewers.push(viewer);
      // Off screen (scrolled away) it stops, so it costs nothing while nobody watches.
      new IntersectionObserver(([entry]) => {
        if (entry.isIntersecting && !this.panel.hidden) viewer.play();
        else viewer.pause();
      }).observe(box);
      Object.assign(box.dataset, { state: 'ready', clipCount: String(facts.clipCount),
                                   jointCount: String(facts.jointCount) });
    } catch (error) {
      box.dataset.state = 'error';
      box.textContent = `This example could not be shown (${error.message}).`;
    }
  }
}
