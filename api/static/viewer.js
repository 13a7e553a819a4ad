// The 3D viewer: a three.js scene with orbit controls that shows a GLB (playing one of its
// animation clips through an AnimationMixer, at a chosen speed), an OBJ or a PLY mesh.
//
// It renders only when something changed (a frame of a playing clip, an orbit move, a resize), so
// an idle page costs no CPU, which matters on machines that rasterize WebGL in software.

import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OBJLoader } from 'three/addons/loaders/OBJLoader.js';
import { PLYLoader } from 'three/addons/loaders/PLYLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const BACKGROUND = 0xeef0f4;
// Direction from the model's centre to the camera: a three-quarter view from slightly above,
// in front (+Z is the character's front in glTF).
const VIEW_DIRECTION = new THREE.Vector3(0.55, 0.35, 1).normalize();
// The camera stays above the floor: at most this far from straight down the vertical axis.
const MAX_POLAR_ANGLE = THREE.MathUtils.degToRad(86);
const AUTO_ROTATE_SPEED = 1.5;   // OrbitControls units: one turn in 40 s

/** Whether this browser can create a WebGL context (checked without logging errors). */
export function webglAvailable() {
  try {
    const canvas = document.createElement('canvas');
    return Boolean(canvas.getContext('webgl2') || canvas.getContext('webgl'));
  } catch {
    return false;
  }
}

export class Viewer {
  /**
   * @param {HTMLElement} container  the element the canvas goes into (sized by CSS)
   * @param {{onTime?: (time: number, duration: number) => void, interactive?: boolean,
   *          maxFps?: number}} hooks  `interactive: false` for a picture that only plays (no
   *          orbiting, no tab stop); `maxFps` caps the frame rate of playback
   */
  constructor(container, hooks = {}) {
    this.container = container;
    this.onTime = hooks.onTime || (() => {});
    this.minFrameMs = hooks.maxFps ? 1000 / hooks.maxFps : 0;
    this.renderer = new THREE.WebGLRenderer({ antialias: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    const interactive = hooks.interactive !== false;
    this.renderer.domElement.tabIndex = interactive ? 0 : -1;
    this.renderer.domElement.setAttribute('aria-label', container.getAttribute('aria-label') || '3D view');
    container.append(this.renderer.domElement);

    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(BACKGROUND);
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x8d8f99, 2.2));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(2, 4, 3);
    this.scene.add(sun);

    this.camera = new THREE.PerspectiveCamera(35, 1, 0.01, 1000);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.enabled = interactive;
    if (interactive) this.controls.listenToKeyEvents(this.renderer.domElement);
    this.controls.maxPolarAngle = MAX_POLAR_ANGLE;
    this.controls.autoRotateSpeed = AUTO_ROTATE_SPEED;
    this.controls.addEventListener('change', () => {
      this.keepTargetAboveFloor();
      this.requestRender();
    });

    this.model = null;
    this.helpers = [];
    this.mixer = null;
    this.action = null;
    this.clips = [];
    this.duration = 0;
    this.speed = 1;
    this.floorY = 0;
    this.playing = false;
    this.lastFrameTime = null;   // ms timestamp of the previous animation frame while playing
    this.pendingFrame = 0;

    this.resizeObserver = new ResizeObserver(() => this.resize());
    this.resizeObserver.observe(container);
    this.resize();
  }

  /** Parse a GLB/glTF (ArrayBuffer or JSON text) and show it, playing its first clip when
   * `autoplay`; resolves to facts about the scene. */
  async loadGltf(data, { autoplay = true } = {}) {
    const gltf = await new GLTFLoader().parseAsync(data, '');
    const root = gltf.scene;
    const bones = new Set();
    let vertices = 0;
    root.traverse((node) => {
      if (node.isSkinnedMesh) {
        node.skeleton.bones.forEach((bone) => bones.add(bone));
        // Bounds of the bind pose are wrong once the clip moves the character: never cull it.
        node.frustumCulled = false;
      }
      if (node.isMesh) vertices += node.geometry.attributes.position.count;
    });
    const clips = gltf.animations || [];
    this.setModel(root);
    this.clips = clips;
    if (clips.length) {
      this.mixer = new THREE.AnimationMixer(root);
      this.mixer.timeScale = this.speed;
      this.selectClip(0);
    }
    this.frame(root, clips);
    if (autoplay) this.play();
    return { jointCount: bones.size, duration: this.duration, clipCount: clips.length, vertexCount: vertices,
             clipNames: clips.map((clip, i) => clip.name || `clip ${i + 1}`) };
  }

  /** Play clip `index` of the loaded GLB from its start (the others stop). */
  selectClip(index) {
    const clip = this.clips[index];
    if (!clip || !this.mixer) return;
    this.mixer.stopAllAction();
    this.action = this.mixer.clipAction(clip);
    this.action.play();
    this.duration = clip.duration;
    this.mixer.setTime(0);
    this.requestRender();
  }

  /** Playback speed: 1 is the clip's own tempo. */
  setSpeed(speed) {
    this.speed = speed;
    if (this.mixer) this.mixer.timeScale = speed;
  }

  /** Turn the camera slowly round the character (continues while paused). */
  setAutoRotate(on) {
    this.controls.autoRotate = on;
    this.lastFrameTime = null;
    this.requestRender();
  }

  get autoRotate() {
    return this.controls.autoRotate;
  }

  /** How far the camera is above the floor (metres); never negative, by the orbit limits. */
  get cameraHeight() {
    return this.camera.position.y - this.floorY;
  }

  /** Panning may not take the orbit's centre under the floor (the camera would follow it). */
  keepTargetAboveFloor() {
    const target = this.controls.target;
    if (target.y < this.floorY) {
      const drop = this.floorY - target.y;
      target.y += drop;
      this.camera.position.y += drop;
    }
  }

  /** Show an OBJ mesh given its text. */
  loadObj(text) {
    const root = new OBJLoader().parse(text);
    root.traverse((node) => {
      if (node.isMesh) node.material = new THREE.MeshStandardMaterial({ color: 0xc9a77c, roughness: 0.8 });
    });
    return this.showStatic(root);
  }

  /** Show a PLY mesh given its bytes. */
  loadPly(buffer) {
    const geometry = new PLYLoader().parse(buffer);
    if (!geometry.attributes.normal) geometry.computeVertexNormals();
    const material = new THREE.MeshStandardMaterial({
      color: geometry.attributes.color ? 0xffffff : 0xc9a77c,
      vertexColors: Boolean(geometry.attributes.color),
      roughness: 0.8,
    });
    return this.showStatic(new THREE.Mesh(geometry, material));
  }

  showStatic(root) {
    this.setModel(root);
    this.clips = [];
    this.frame(root, null);
    let vertices = 0;
    root.traverse((node) => { if (node.isMesh) vertices += node.geometry.attributes.position.count; });
    this.requestRender();
    return { jointCount: 0, duration: 0, clipCount: 0, vertexCount: vertices };
  }

  setModel(root) {
    this.clear();
    this.model = root;
    this.scene.add(root);
  }

  /** Remove the current model and free its GPU resources. */
  clear() {
    this.pause();
    if (this.mixer) this.mixer.stopAllAction();
    this.mixer = null;
    this.action = null;
    this.duration = 0;
    for (const object of [this.model, ...this.helpers]) {
      if (!object) continue;
      this.scene.remove(object);
      object.traverse((node) => {
        if (node.geometry) node.geometry.dispose();
        const materials = Array.isArray(node.material) ? node.material : [node.material];
        for (const material of materials) {
          if (!material) continue;
          for (const value of Object.values(material)) if (value && value.isTexture) value.dispose();
          material.dispose();
        }
      });
    }
    this.model = null;
    this.helpers = [];
    this.requestRender();
  }

  /** Aim the camera at every clip: the union of the model's bounds at a few sampled times. */
  frame(root, clips) {
    const box = new THREE.Box3();
    const sampled = clips && clips.length && this.mixer ? clips : [null];
    const samples = sampled[0] ? 6 : 1;
    for (const clip of sampled) {
      if (clip) {
        this.mixer.stopAllAction();
        this.mixer.clipAction(clip).play();
      }
      for (let i = 0; i < samples; i++) {
        if (clip) this.mixer.setTime((clip.duration * i) / Math.max(samples - 1, 1));
        root.updateMatrixWorld(true);
        // Precise bounds skin each vertex with the bone matrices, which only a render updates.
        root.traverse((node) => { if (node.isSkinnedMesh) node.skeleton.update(); });
        box.union(new THREE.Box3().setFromObject(root, true));
      }
    }
    if (sampled[0]) this.selectClip(0);
    if (box.isEmpty()) box.set(new THREE.Vector3(-0.5, 0, -0.5), new THREE.Vector3(0.5, 1, 0.5));
    const size = box.getSize(new THREE.Vector3());
    const radius = Math.max(size.length() / 2, 1e-3);
    this.home = { target: box.getCenter(new THREE.Vector3()), radius };

    const ground = new THREE.GridHelper(radius * 4, 16, 0xb5b9c4, 0xd3d6de);
    ground.position.y = Math.min(box.min.y, 0);
    this.floorY = ground.position.y;
    this.scene.add(ground);
    this.helpers.push(ground);
    this.camera.near = radius / 100;
    this.camera.far = radius * 100;
    this.controls.minDistance = radius * 0.2;
    this.controls.maxDistance = radius * 20;
    this.resetView();
  }

  resetView() {
    if (!this.home) return;
    // Fit the bounding sphere into the narrower of the vertical and horizontal fields of view.
    const vertical = THREE.MathUtils.degToRad(this.camera.fov);
    const horizontal = 2 * Math.atan(Math.tan(vertical / 2) * this.camera.aspect);
    const distance = this.home.radius / Math.sin(Math.min(vertical, horizontal) / 2);
    this.camera.position.copy(this.home.target).addScaledVector(VIEW_DIRECTION, distance);
    this.camera.updateProjectionMatrix();
    this.controls.target.copy(this.home.target);
    this.controls.update();
    this.requestRender();
  }

  play() {
    if (!this.mixer || this.playing) return;
    this.playing = true;
    this.lastFrameTime = null;
    this.requestRender();
  }

  pause() {
    this.playing = false;
    if (!this.controls.autoRotate) this.lastFrameTime = null;
  }

  /** Jump to `time` seconds into the clip (pauses playback). */
  seek(time) {
    if (!this.mixer) return;
    this.pause();
    this.mixer.setTime(Math.min(Math.max(time, 0), this.duration));
    this.requestRender();
  }

  get time() {
    return this.action ? this.action.time : 0;
  }

  resize() {
    const width = Math.max(this.container.clientWidth, 1);
    const height = Math.max(this.container.clientHeight, 1);
    this.renderer.setSize(width, height, false);
    this.camera.aspect = width / height;
    this.camera.updateProjectionMatrix();
    this.requestRender();
  }

  requestRender() {
    if (!this.pendingFrame) this.pendingFrame = requestAnimationFrame((now) => this.renderFrame(now));
  }

  renderFrame(now) {
    this.pendingFrame = 0;
    const animating = this.playing && this.mixer;
    if ((animating || this.controls.autoRotate) && this.lastFrameTime !== null
        && now - this.lastFrameTime < this.minFrameMs) {
      this.requestRender();   // too soon for a capped frame rate: wait for a later frame
      return;
    }
    if (animating || this.controls.autoRotate) {
      // A long gap (a background tab, a slow frame) must not make the clip jump ahead.
      const delta = this.lastFrameTime === null ? 0 : Math.min((now - this.lastFrameTime) / 1000, 0.1);
      this.lastFrameTime = now;
      if (animating) this.mixer.update(delta);
      if (this.controls.autoRotate) this.controls.update(delta);
      this.requestRender();
    }
    this.renderer.render(this.scene, this.camera);
    this.onTime(this.time, this.duration);
  }

  dispose() {
    this.clear();
    cancelAnimationFrame(this.pendingFrame);
    this.resizeObserver.disconnect();
    this.controls.dispose();
    this.renderer.dispose();
    this.renderer.domElement.remove();
  }
}
