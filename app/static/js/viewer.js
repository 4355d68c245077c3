// The three.js viewer of a job's preview.glb: nodes "reconstruction", "skeleton"
// (medial axis, vertex colours by thickness 2r) and "input_ghost" (translucent input).
// Renders on demand (controls change, resize, toggle), not in a loop.

import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

export const NODES = {
  reconstruction: { label: "Reconstruction", key: "r", visible: true },
  skeleton: { label: "Skeleton (thickness)", key: "s", visible: false },
  input_ghost: { label: "Input ghost", key: "g", visible: false },
};

export const BACKGROUND = 0x15191e;
/** Opacity of the reconstruction while the skeleton is shown with it. */
export const SEE_THROUGH_OPACITY = 0.3;

/** Whether this browser can create a WebGL context at all. */
export function webglAvailable() {
  try {
    const canvas = document.createElement("canvas");
    return !!(canvas.getContext("webgl2") || canvas.getContext("webgl"));
  } catch { return false; }
}

export class Viewer {
  /** @param {HTMLElement} container */
  constructor(container) {
    this.container = container;
    this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.renderer.setClearColor(BACKGROUND, 1);
    this.canvas = this.renderer.domElement;
    this.canvas.tabIndex = 0;
    this.canvas.setAttribute("aria-label", "3D preview: drag to orbit, wheel to zoom, arrow keys to pan");
    this.canvas.classList.add("viewer-canvas");
    container.append(this.canvas);

    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(40, 1, 0.1, 10_000);
    this.camera.up.set(0, 0, 1); // TO results and CAD are Z-up
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x40444a, 1.6));
    this.key = new THREE.DirectionalLight(0xffffff, 1.8);
    this.scene.add(this.key, this.camera);
    this.camera.add(new THREE.DirectionalLight(0xffffff, 0.6)); // a head light: no black backs

    this.controls = new OrbitControls(this.camera, this.canvas);
    this.controls.enableDamping = false;
    this.controls.listenToKeyEvents(this.canvas);
    this.controls.addEventListener("change", () => this.render());

    this.nodes = {};
    this.root = null;
    this.rendered = false;
    this.onFirstFrame = null;
    this.resizeObserver = new ResizeObserver(() => this.resize());
    this.resizeObserver.observe(container);
    this.resize();
  }

  /** Parse GLB bytes and frame the model; resolves once it is in the scene. */
  async load(arrayBuffer) {
    const gltf = await new GLTFLoader().parseAsync(arrayBuffer, "");
    this.root = gltf.scene;
    this.root.traverse((obj) => {
      if (obj.name in NODES) this.nodes[obj.name] = obj;
    });
    this.styleNodes();
    this.scene.add(this.root);
    for (const [name, spec] of Object.entries(NODES)) this.setVisible(name, spec.visible, false);
    this.fit();
    return Object.keys(this.nodes);
  }

  styleNodes() {
    const skeleton = this.nodes.skeleton;
    if (skeleton) {
      skeleton.traverse((obj) => {
        if (!obj.isMesh) return;
        // The exporter wrote display (sRGB) colours into COLOR_0, which glTF defines as
        // linear: convert back so the hues match the legend.
        const colours = obj.geometry.getAttribute("color");
        if (colours) {
          const linear = new Float32Array(colours.count * 3);
          const c = new THREE.Color();
          for (let i = 0; i < colours.count; i++) {
            c.setRGB(colours.getX(i), colours.getY(i), colours.getZ(i), THREE.SRGBColorSpace);
            linear.set([c.r, c.g, c.b], 3 * i);
          }
          obj.geometry.setAttribute("color", new THREE.BufferAttribute(linear, 3));
        }
        // Medial sheets are open surfaces: both sides.
        obj.material = new THREE.MeshLambertMaterial({ vertexColors: true, side: THREE.DoubleSide });
      });
    }
    const ghost = this.nodes.input_ghost;
    if (ghost) {
      ghost.traverse((obj) => {
        if (!obj.isMesh) return;
        obj.material.depthWrite = false;
        obj.renderOrder = 2;
      });
    }
  }

  has(name) { return name in this.nodes; }

  setVisible(name, visible, render = true) {
    const node = this.nodes[name];
    if (node) node.visible = visible;
    this.updateSeeThrough();
    if (render) this.render();
  }

  /** With the skeleton on, the solid turns translucent: the medial axis lies inside it. */
  updateSeeThrough() {
    const solid = this.nodes.reconstruction, skeleton = this.nodes.skeleton;
    const on = !!(solid?.visible && skeleton?.visible);
    solid?.traverse((obj) => {
      if (!obj.isMesh) return;
      for (const m of [].concat(obj.material)) {
        m.userData.opaque ??= { transparent: m.transparent, opacity: m.opacity, depthWrite: m.depthWrite };
        const o = m.userData.opaque;
        m.transparent = on || o.transparent;
        m.opacity = on ? SEE_THROUGH_OPACITY : o.opacity;
        m.depthWrite = on ? false : o.depthWrite;
        m.needsUpdate = true;
      }
      obj.renderOrder = on ? 1 : 0;
    });
    this.container.dataset.seeThrough = on ? "true" : "false";
  }

  /** Frame the visible model from an isometric direction. */
  fit() {
    if (!this.root) return;
    const box = new THREE.Box3().setFromObject(this.root);
    if (box.isEmpty()) return;
    const center = box.getCenter(new THREE.Vector3());
    const radius = box.getSize(new THREE.Vector3()).length() / 2 || 1;
    const fov = THREE.MathUtils.degToRad(this.camera.fov);
    const distance = radius / Math.sin(Math.min(fov, fov * this.camera.aspect) / 2) * 1.05;
    const dir = new THREE.Vector3(1, -1.2, 0.9).normalize();
    this.camera.position.copy(center).addScaledVector(dir, distance);
    this.camera.near = distance / 100;
    this.camera.far = distance * 100;
    this.camera.updateProjectionMatrix();
    this.key.position.copy(center).add(new THREE.Vector3(radius, -radius * 2, radius * 3));
    this.controls.target.copy(center);
    this.controls.update();
    this.render();
  }

  resize() {
    const { clientWidth: w, clientHeight: h } = this.container;
    if (!w || !h) return;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  render() {
    if (this._pending) return;
    this._pending = requestAnimationFrame(() => {
      this._pending = 0;
      this.renderer.render(this.scene, this.camera);
      if (this.root && !this.rendered) {
        this.rendered = true;
        this.container.dataset.rendered = "true";
        if (this.onFirstFrame) this.onFirstFrame();
      }
    });
  }

  dispose() {
    if (this._pending) cancelAnimationFrame(this._pending);
    this.resizeObserver.disconnect();
    this.controls.dispose();
    this.root?.traverse((obj) => {
      if (obj.isMesh) {
        obj.geometry.dispose();
        for (const m of [].concat(obj.material)) m.dispose();
      }
    });
    this.renderer.dispose();
    this.renderer.forceContextLoss();
    this.canvas.remove();
  }
}

/** The skeleton's colour map (pipeline/export/preview.py skeleton_trimesh): t in [0, 1] -> CSS rgb. */
export function thicknessColour(t) {
  const r = t, g = 1 - Math.abs(2 * t - 1), b = 1 - t;
  return `rgb(${Math.round(255 * r)}, ${Math.round(255 * g)}, ${Math.round(255 * b)})`;
}
