// The 3D motion viewer's front end (an anywidget module): the character's capsules and boxes,
// the floor, raised planes and bars, contact markers, the COM and its path, momentum arrows;
// orbit, pan and zoom; a timeline that plays in the browser at the motion's fps.
// The kernel sends every frame once (the `motions` trait); playback never calls back into it.
import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";

const SIDE_COLORS = { left: 0x3b6fd6, right: 0xd64b3b, center: 0xa7adb5 };
const CONTACT_COLORS = { positional: 0x2ca02c, sliding: 0xff7f0e };
const MOMENTUM_SCALE = 0.15;   // metres of arrow per m/s of COM velocity

function capsuleMesh(shape, material) {
  const a = new THREE.Vector3(...shape.p0);
  const b = new THREE.Vector3(...shape.p1);
  const axis = new THREE.Vector3().subVectors(b, a);
  const length = axis.length();
  const mesh = new THREE.Mesh(new THREE.CapsuleGeometry(shape.radius, length, 4, 12), material);
  mesh.position.copy(a).add(b).multiplyScalar(0.5);
  if (length > 1e-9) {
    mesh.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), axis.normalize());
  }
  return mesh;
}

function boxMesh(shape, material) {
  const [hx, hy, hz] = shape.half;
  const mesh = new THREE.Mesh(new THREE.BoxGeometry(2 * hx, 2 * hy, 2 * hz), material);
  mesh.position.set(...shape.center);
  return mesh;
}

// one motion: a group per body, the COM ball, its path, contact markers, a momentum arrow
function buildFigure(bodies, motion) {
  const root = new THREE.Group();
  const opacity = motion.opacity ?? 1.0;
  const materials = {};
  for (const [side, color] of Object.entries(SIDE_COLORS)) {
    materials[side] = new THREE.MeshStandardMaterial({
      color, roughness: 0.6, metalness: 0.0, transparent: opacity < 1.0, opacity,
    });
  }
  const groups = bodies.map((body) => {
    const g = new THREE.Group();
    const mat = materials[body.side] ?? materials.center;
    for (const s of body.shapes) g.add(s.type === "capsule" ? capsuleMesh(s, mat) : boxMesh(s, mat));
    root.add(g);
    return g;
  });
  const com = new THREE.Mesh(new THREE.SphereGeometry(0.035, 16, 12),
    new THREE.MeshStandardMaterial({ color: 0x111111, transparent: opacity < 1.0, opacity }));
  root.add(com);
  const T = motion.com.length / 3;
  const pathGeometry = new THREE.BufferGeometry();
  pathGeometry.setAttribute("position", new THREE.Float32BufferAttribute(motion.com, 3));
  const path = new THREE.Line(pathGeometry, new THREE.LineBasicMaterial({ color: motion.path_color ?? 0x222222 }));
  root.add(path);
  const markers = (motion.contacts ?? []).map((c) => {
    const m = new THREE.Mesh(new THREE.SphereGeometry(0.025, 12, 8),
      new THREE.MeshBasicMaterial({ color: CONTACT_COLORS[c.category] ?? 0x2ca02c }));
    root.add(m);
    return { mesh: m, contact: c };
  });
  const arrow = new THREE.ArrowHelper(new THREE.Vector3(1, 0, 0), new THREE.Vector3(), 0.1, 0x7b2cbf);
  root.add(arrow);
  const offset = motion.offset ?? [0, 0, 0];
  root.position.set(...offset);
  return { root, groups, com, path, markers, arrow, T, motion };
}

function poseFigure(fig, frame, show) {
  const { groups, motion } = fig;
  const t = Math.min(frame, fig.T - 1);
  const B = groups.length;
  const f = motion.frames;
  for (let b = 0; b < B; b++) {
    const k = (t * B + b) * 7;
    groups[b].position.set(f[k], f[k + 1], f[k + 2]);
    groups[b].quaternion.set(f[k + 3], f[k + 4], f[k + 5], f[k + 6]);
  }
  const c = motion.com;
  fig.com.position.set(c[3 * t], c[3 * t + 1], c[3 * t + 2]);
  fig.com.visible = show.com;
  fig.path.visible = show.path;
  for (const { mesh, contact } of fig.markers) {
    const on = show.contacts && contact.first <= t && t <= contact.last;
    mesh.visible = on;
    if (on) {
      const k = 3 * (t - contact.first);
      mesh.position.set(contact.points[k], contact.points[k + 1], contact.points[k + 2]);
    }
  }
  const v = motion.velocity;
  if (show.momentum && v) {
    const dir = new THREE.Vector3(v[3 * t], v[3 * t + 1], v[3 * t + 2]);
    const len = dir.length();
    fig.arrow.visible = len > 1e-6;
    if (len > 1e-6) {
      fig.arrow.position.copy(fig.com.position);
      fig.arrow.setDirection(dir.normalize());
      fig.arrow.setLength(Math.max(len * MOMENTUM_SCALE, 0.02), 0.06, 0.04);
    }
  } else {
    fig.arrow.visible = false;
  }
}

function buildEnvironment(env, extent) {
  const group = new THREE.Group();
  const size = Math.max(4, 2 * extent);
  const floor = new THREE.Mesh(new THREE.PlaneGeometry(size, size),
    new THREE.MeshStandardMaterial({ color: 0xe9e6df, roughness: 1.0 }));
  floor.rotation.x = -Math.PI / 2;
  floor.position.set(env.center[0], env.floor, env.center[2]);
  group.add(floor);
  const grid = new THREE.GridHelper(size, Math.round(size / 0.5), 0xb5b0a6, 0xd3cfc6);
  grid.position.set(env.center[0], env.floor + 1e-3, env.center[2]);
  group.add(grid);
  for (const p of env.planes ?? []) {          // a raised plane as a block from the floor up to it
    const h = Math.max(p.height - env.floor, 0.01);
    const box = new THREE.Mesh(new THREE.BoxGeometry(p.size[0], h, p.size[1]),
      new THREE.MeshStandardMaterial({ color: 0xc9b38f, roughness: 0.9 }));
    box.position.set(p.center[0], env.floor + h / 2, p.center[1]);
    group.add(box);
  }
  for (const bar of env.bars ?? []) {
    const a = new THREE.Vector3(...bar.point);
    const d = new THREE.Vector3(...bar.direction).normalize();
    const mesh = new THREE.Mesh(new THREE.CylinderGeometry(0.014, 0.014, 2.4, 16),
      new THREE.MeshStandardMaterial({ color: 0x8a8f98, metalness: 0.8, roughness: 0.3 }));
    mesh.position.copy(a);
    mesh.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), d);
    group.add(mesh);
  }
  return group;
}

function el_(tag, attrs = {}, text = "") {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text) e.textContent = text;
  return e;
}

function render({ model, el }) {
  const width = model.get("width");
  const height = model.get("height");
  el.classList.add("sm-viewer3d");
  const box = el_("div", { class: "sm-viewer3d-box", style: `width:${width}px;font:13px sans-serif` });
  const canvasHolder = el_("div", { class: "sm-viewer3d-canvas", style: `position:relative;width:${width}px;height:${height}px` });
  const legend = el_("div", { class: "sm-viewer3d-legend",
    style: "position:absolute;top:6px;left:8px;background:rgba(255,255,255,0.8);padding:3px 6px;border-radius:4px;pointer-events:none" });
  canvasHolder.appendChild(legend);
  const bar = el_("div", { class: "sm-viewer3d-controls", style: "display:flex;gap:8px;align-items:center;margin-top:4px;flex-wrap:wrap" });
  const play = el_("button", { class: "sm-viewer3d-play", type: "button", style: "min-width:64px" }, "Play");
  const slider = el_("input", { class: "sm-viewer3d-slider", type: "range", min: "0", step: "1", value: "0", style: "flex:1;min-width:200px" });
  const readout = el_("span", { class: "sm-viewer3d-readout", style: "min-width:190px;font-variant-numeric:tabular-nums" });
  const view = el_("select", { class: "sm-viewer3d-view" });
  for (const name of ["side", "front", "top", "three-quarter"]) view.appendChild(el_("option", { value: name }, name));
  const toggles = {};
  const toggleBox = el_("span", { style: "display:flex;gap:6px" });
  for (const [name, label] of [["com", "COM"], ["path", "COM path"], ["contacts", "contacts"], ["momentum", "momentum"]]) {
    const lab = el_("label", { style: "white-space:nowrap" });
    const cb = el_("input", { type: "checkbox", class: `sm-viewer3d-${name}` });
    cb.checked = model.get(`show_${name}`);
    cb.addEventListener("change", () => { model.set(`show_${name}`, cb.checked); model.save_changes(); draw(); });
    lab.appendChild(cb);
    lab.appendChild(document.createTextNode(" " + label));
    toggleBox.appendChild(lab);
    toggles[name] = cb;
  }
  bar.append(play, slider, readout, view, toggleBox);
  box.append(canvasHolder, bar);
  el.appendChild(box);

  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.setSize(width, height);
  renderer.setClearColor(0xf7f7f4);
  canvasHolder.prepend(renderer.domElement);
  const scene = new THREE.Scene();
  scene.add(new THREE.HemisphereLight(0xffffff, 0x8d877c, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 1.4);
  sun.position.set(3, 6, 4);
  scene.add(sun);
  const camera = new THREE.PerspectiveCamera(40, width / height, 0.02, 200);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.enableDamping = false;
  controls.addEventListener("change", () => renderer.render(scene, camera));

  let figures = [];
  let envGroup = null;
  let T = 1;
  let fps = 30;
  let frame = 0;
  let playing = false;
  let clockStart = 0;
  let frameAtStart = 0;
  let raf = 0;

  function flags() {
    return { com: toggles.com.checked, path: toggles.path.checked, contacts: toggles.contacts.checked,
             momentum: toggles.momentum.checked };
  }

  function setCamera(name) {
    const c = model.get("center");
    const r = model.get("extent");
    const target = new THREE.Vector3(c[0], c[1], c[2]);
    const d = 2.6 * r + 1.5;
    const dirs = { side: [1, 0.25, 0], front: [0, 0.25, 1], top: [0.001, 1, 0], "three-quarter": [0.8, 0.45, 0.7] };
    const v = new THREE.Vector3(...dirs[name]).normalize().multiplyScalar(d);
    camera.position.copy(target).add(v);
    controls.target.copy(target);
    controls.update();
  }

  function rebuild() {
    for (const f of figures) scene.remove(f.root);
    if (envGroup) scene.remove(envGroup);
    const bodies = model.get("bodies");
    const motions = model.get("motions");
    figures = motions.map((m) => buildFigure(bodies, m));
    for (const f of figures) scene.add(f.root);
    envGroup = buildEnvironment(model.get("environment"), model.get("extent"));
    scene.add(envGroup);
    T = Math.max(1, ...figures.map((f) => f.T));
    fps = model.get("fps");
    slider.max = String(T - 1);
    legend.innerHTML = "";
    motions.forEach((m) => {
      const row = el_("div", {}, "");
      const swatch = el_("span", { style: `display:inline-block;width:10px;height:10px;margin-right:4px;background:#${(m.path_color ?? 0x222222).toString(16).padStart(6, "0")}` });
      row.append(swatch, document.createTextNode(m.label + (m.opacity < 1 ? " (faded)" : "")));
      legend.appendChild(row);
    });
    const sides = el_("div", { style: "margin-top:2px" });
    sides.innerHTML = '<span style="color:#3b6fd6">&#9632; left</span> <span style="color:#d64b3b">&#9632; right</span>';
    legend.appendChild(sides);
    setCamera(view.value);
    frame = Math.min(model.get("frame"), T - 1);
    draw();
  }

  function draw() {
    const show = flags();
    for (const f of figures) poseFigure(f, frame, show);
    slider.value = String(frame);
    const stage = (model.get("stages") ?? []).find(([, a, b]) => a <= frame && frame <= b);
    readout.textContent = `frame ${frame} / ${T - 1} · t = ${(frame / fps).toFixed(2)} s` + (stage ? ` · ${stage[0]}` : "");
    box.dataset.frame = String(frame);
    renderer.render(scene, camera);
  }

  function tick(now) {
    if (!playing) return;
    const f = frameAtStart + Math.floor(((now - clockStart) / 1000) * fps);
    if (f >= T) {                       // loop, the clock restarted at the first frame
      frameAtStart = 0;
      clockStart = now;
      frame = 0;
    } else {
      frame = f;
    }
    draw();
    raf = requestAnimationFrame(tick);
  }

  function setPlaying(on) {
    playing = on;
    play.textContent = on ? "Pause" : "Play";
    box.dataset.playing = on ? "1" : "0";
    cancelAnimationFrame(raf);
    if (on) {
      if (frame >= T - 1) frame = 0;
      frameAtStart = frame;
      clockStart = performance.now();
      raf = requestAnimationFrame(tick);
    } else {
      model.set("frame", frame);      // the kernel hears of the frame when playback stops
      model.save_changes();
    }
  }

  play.addEventListener("click", () => setPlaying(!playing));
  slider.addEventListener("input", () => { if (playing) setPlaying(false); frame = Number(slider.value); draw(); });
  slider.addEventListener("change", () => { model.set("frame", frame); model.save_changes(); });
  view.addEventListener("change", () => { setCamera(view.value); draw(); });
  const onFrame = () => { if (!playing) { frame = Math.min(model.get("frame"), T - 1); draw(); } };
  const onPlaying = () => { if (model.get("playing") !== playing) setPlaying(model.get("playing")); };
  const onShow = () => { for (const n of Object.keys(toggles)) toggles[n].checked = model.get(`show_${n}`); draw(); };
  model.on("change:frame", onFrame);
  model.on("change:playing", onPlaying);
  model.on("change:motions", rebuild);
  model.on("change:environment", rebuild);
  for (const n of Object.keys(toggles)) model.on(`change:show_${n}`, onShow);
  rebuild();
  if (model.get("playing")) setPlaying(true);
  return () => {
    cancelAnimationFrame(raf);
    controls.dispose();
    renderer.dispose();
  };
}

export default { render };
