// The browser master's page (common/runtime/browser_server.py serves it): both arms in 3D
// from the project's URDF, drawn at the poses the master daemon sends (~30 Hz), and the
// person's input (drag, wheel, keys, gamepad) sent as bounded commands (common/runtime/pages.py).
// The page moves the GOAL of a hand holding the simulated stylus; the master's physics does
// the rest (common/hal/browser.py).
import * as THREE from "/vendor/three.module.js";

const BASE = { master: new THREE.Vector3(-0.2, 0, 0), slave: new THREE.Vector3(0.2, 0, 0) };
const COLOURS = { master: 0x4a7fd8, slave: 0xe08a3c };
const TAU_SCALE = 0.4;       // m of arrow per N*m of joint torque
const KEY_SPEED = 0.1;       // m/s of the goal under a held key
const PAD_SPEED = 0.15;      // m/s at full stick
const WHEEL_STEP = 0.004;    // m of depth per wheel notch
const token = new URLSearchParams(location.search).get("token");
const $ = (id) => document.getElementById(id);

// -- the scene ---------------------------------------------------------------------------
const canvas = $("view");
let renderer = null;
try {
  renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(Math.min(2, window.devicePixelRatio || 1));
} catch (e) {
  console.warn("no WebGL here: the page shows numbers only", e);
}
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1d2026);
const camera = new THREE.PerspectiveCamera(38, 1, 0.01, 10);
const target = new THREE.Vector3(-0.04, 0.13, -0.08); // the arms below and right of the panel
const orbit = { yaw: 0.0, pitch: 0.38, dist: 0.8 };
scene.add(new THREE.HemisphereLight(0xffffff, 0x404050, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(0.5, 1.0, 0.8);
scene.add(sun);
const grid = new THREE.GridHelper(1.2, 24, 0x555a66, 0x33373f);
grid.position.y = -0.1;
scene.add(grid);

function placeCamera() {
  const c = Math.cos(orbit.pitch);
  camera.position.set(target.x + orbit.dist * c * Math.sin(orbit.yaw), target.y + orbit.dist * Math.sin(orbit.pitch),
                      target.z + orbit.dist * c * Math.cos(orbit.yaw));
  camera.lookAt(target);
}
function resize() {
  const w = window.innerWidth, h = window.innerHeight;
  camera.aspect = w / Math.max(1, h);
  camera.updateProjectionMatrix();
  if (renderer) renderer.setSize(w, h, false);
  dirty = true;
}
window.addEventListener("resize", resize);

// -- the arms, from the URDF ---------------------------------------------------------------
function xyz(s) { return (s || "0 0 0").trim().split(/\s+/).map(Number); }
function originOf(el) {
  const o = el ? el.querySelector(":scope > origin") : null;
  const g = new THREE.Group();
  if (o) {
    const p = xyz(o.getAttribute("xyz")), r = xyz(o.getAttribute("rpy"));
    g.position.set(p[0], p[1], p[2]);
    g.rotation.set(r[0], r[1], r[2], "ZYX"); // URDF rpy: fixed axes X, Y, Z = intrinsic Z-Y-X
  }
  return g;
}
function visualOf(vis, colour) {
  const geo = vis.querySelector("geometry > *");
  let g = null;
  if (geo.tagName === "cylinder") {
    g = new THREE.CylinderGeometry(+geo.getAttribute("radius"), +geo.getAttribute("radius"), +geo.getAttribute("length"), 24);
    g.rotateX(Math.PI / 2); // a URDF cylinder's axis is z, three's is y
  } else if (geo.tagName === "sphere") {
    g = new THREE.SphereGeometry(+geo.getAttribute("radius"), 24, 16);
  } else if (geo.tagName === "box") {
    const s = xyz(geo.getAttribute("size"));
    g = new THREE.BoxGeometry(s[0], s[1], s[2]);
  }
  const holder = originOf(vis);
  if (g) holder.add(new THREE.Mesh(g, new THREE.MeshStandardMaterial({ color: colour, roughness: 0.55, metalness: 0.15 })));
  return holder;
}
function buildArm(doc, role) {
  const links = {}, joints = {};
  for (const link of doc.querySelectorAll("robot > link")) {
    const g = new THREE.Group();
    for (const vis of link.querySelectorAll(":scope > visual")) {
      const mat = vis.querySelector("material");
      const grey = mat && mat.getAttribute("name") === "grey";
      g.add(visualOf(vis, grey ? 0x9a9ca6 : COLOURS[role]));
    }
    links[link.getAttribute("name")] = g;
  }
  const root = new THREE.Group();
  const children = new Set();
  for (const j of doc.querySelectorAll("robot > joint")) {
    const parent = j.querySelector("parent").getAttribute("link"), child = j.querySelector("child").getAttribute("link");
    const frame = originOf(j);               // the joint's origin in its parent
    const turn = new THREE.Group();          // its rotation about its axis
    turn.add(links[child]);
    frame.add(turn);
    links[parent].add(frame);
    children.add(child);
    const axis = new THREE.Vector3(...xyz(j.querySelector("axis") ? j.querySelector("axis").getAttribute("xyz") : "1 0 0"));
    joints[j.getAttribute("name")] = { turn, axis, frame };
  }
  for (const name in links) if (!children.has(name)) root.add(links[name]);
  root.position.copy(BASE[role]);
  scene.add(root);
  // feedback torque: one arrow per joint along its axis, its length the torque
  const arrows = ["waist", "shoulder", "elbow"].map((n) => {
    const a = new THREE.ArrowHelper(new THREE.Vector3(0, 1, 0), new THREE.Vector3(), 0.001, 0xff4060, 0.02, 0.012);
    a.visible = false;
    joints[n].frame.add(a);
    return a;
  });
  return { root, joints, arrows };
}
function setPose(arm, q) {
  if (!arm || !q || q.some((v) => v === null)) return;
  const angles = { waist: q[0], shoulder: q[1], elbow: q[2] - q[1] }; // the URDF's elbow is q3 - q2
  for (const n in angles) arm.joints[n].turn.quaternion.setFromAxisAngle(arm.joints[n].axis, angles[n]);
}
function setTorque(arm, tau) {
  if (!arm || !tau) return;
  ["waist", "shoulder", "elbow"].forEach((n, i) => {
    const t = tau[i] || 0, a = arm.arrows[i];
    a.visible = Math.abs(t) > 2e-3;
    if (!a.visible) return;
    const dir = arm.joints[n].axis.clone().multiplyScalar(Math.sign(t));
    a.setDirection(dir);
    a.setLength(Math.max(0.025, Math.abs(t) * TAU_SCALE), 0.02, 0.012);
  });
}

// the hand's goal, the tip, and the spring between them (master's base frame + BASE.master)
const goalMark = new THREE.Mesh(new THREE.SphereGeometry(0.015, 16, 10),
  new THREE.MeshBasicMaterial({ color: 0x5fdc6f, wireframe: true, depthTest: false, transparent: true }));
const springGeo = new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(), new THREE.Vector3()]);
const spring = new THREE.Line(springGeo, new THREE.LineBasicMaterial({ color: 0x5fdc6f, depthTest: false, transparent: true }));
goalMark.renderOrder = spring.renderOrder = 10; // drawn over the arm: the goal is often inside the tip
scene.add(goalMark, spring);
goalMark.visible = spring.visible = false;

function addObstacles(entities) {
  for (const e of entities || []) {
    if (e.kind !== "cube") continue;
    const m = new THREE.Mesh(new THREE.BoxGeometry(...e.size), new THREE.MeshStandardMaterial({
      color: new THREE.Color(e.color[0], e.color[1], e.color[2]), transparent: true, opacity: e.color[3] }));
    m.position.set(...e.position).add(BASE.slave);
    m.quaternion.set(...e.orientation);
    scene.add(m);
  }
}

// -- the link to the master ----------------------------------------------------------------
let ws = null, hello = null, state = null, arms = {}, role = "watcher";
let dirty = true; // drawn only when something changed: a software renderer (headless, no GPU) has no frames to spare
function send(msg) { if (ws && ws.readyState === 1) ws.send(JSON.stringify(msg)); }
function connect() {
  const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws${token ? "?token=" + token : ""}`;
  ws = new WebSocket(url);
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.t === "hello") { hello = m; role = m.role; addObstacles(m.scene); }
    else if (m.t === "state") { state = m; role = m.role; dirty = true; }
    else if (m.t === "role") role = m.role;
    else if (m.t === "refused") note(m.text);
  };
  ws.onclose = () => { $("role").textContent = "disconnected: retrying…"; setTimeout(connect, 1000); };
}
setInterval(() => send({ t: "beat" }), 250);

// -- input: drag in the plane facing the camera, wheel for depth ----------------------------
const ray = new THREE.Raycaster();
let drag = null, orbiting = null;
function planeHit(ev, plane) {
  const r = canvas.getBoundingClientRect();
  const ndc = new THREE.Vector2(((ev.clientX - r.left) / r.width) * 2 - 1, -((ev.clientY - r.top) / r.height) * 2 + 1);
  ray.setFromCamera(ndc, camera);
  const p = new THREE.Vector3();
  return ray.ray.intersectPlane(plane, p) ? p : null;
}
function goalWorld() {
  const g = state && state.goal ? state.goal : [0, 0, 0];
  return new THREE.Vector3(g[0], g[1], g[2]).add(BASE.master);
}
canvas.addEventListener("contextmenu", (ev) => ev.preventDefault());
canvas.addEventListener("pointerdown", (ev) => {
  canvas.setPointerCapture(ev.pointerId);
  if (ev.button === 2 || ev.shiftKey) { orbiting = { x: ev.clientX, y: ev.clientY }; return; }
  const normal = new THREE.Vector3();
  camera.getWorldDirection(normal);
  const plane = new THREE.Plane().setFromNormalAndCoplanarPoint(normal, goalWorld());
  const start = planeHit(ev, plane);
  if (!start) return;
  drag = { plane, start, depth: 0, normal, raw: new THREE.Vector3(), pending: false };
  send({ t: "grab" });
});
canvas.addEventListener("pointermove", (ev) => {
  if (orbiting) {
    orbit.yaw -= (ev.clientX - orbiting.x) * 0.006;
    orbit.pitch = Math.max(-0.2, Math.min(1.4, orbit.pitch + (ev.clientY - orbiting.y) * 0.006));
    orbiting = { x: ev.clientX, y: ev.clientY };
    placeCamera();
    dirty = true;
    return;
  }
  if (!drag) return;
  const p = planeHit(ev, drag.plane);
  if (p) { drag.raw = p.sub(drag.start); drag.pending = true; }
});
function endDrag() {
  if (drag) { flushDrag(); send({ t: "release" }); }
  drag = null; orbiting = null;
}
canvas.addEventListener("pointerup", endDrag);
canvas.addEventListener("pointercancel", endDrag);
function flushDrag() { // at most one drag command per animation frame
  if (!drag || !drag.pending) return;
  const d = drag.raw.clone().addScaledVector(drag.normal, drag.depth);
  drag.pending = false;
  send({ t: "drag", d: [d.x, d.y, d.z] });
}
canvas.addEventListener("wheel", (ev) => {
  ev.preventDefault();
  const step = -Math.sign(ev.deltaY) * WHEEL_STEP; // wheel up: away from you
  const fwd = new THREE.Vector3();
  camera.getWorldDirection(fwd);
  if (drag) { drag.depth += step; drag.pending = true; }
  else send({ t: "nudge", d: [fwd.x * step, fwd.y * step, fwd.z * step] });
}, { passive: false });

// -- keys and gamepad: a velocity of the goal, sent as nudges --------------------------------
const keys = new Set();
let clutchKey = false, clutchButton = false, clutchPad = false, clutchSent = false;
window.addEventListener("keydown", (ev) => {
  if (ev.target.tagName === "INPUT") return;
  if (ev.code === "Space") { clutchKey = true; ev.preventDefault(); }
  else if (ev.key === "+" || ev.key === "=") setGain(gainSet() + 0.1);
  else if (ev.key === "-") setGain(gainSet() - 0.1);
  else if (ev.key === "Escape") send({ t: "let_go" });
  else keys.add(ev.code);
});
window.addEventListener("keyup", (ev) => { if (ev.code === "Space") clutchKey = false; keys.delete(ev.code); });
window.addEventListener("blur", () => { keys.clear(); clutchKey = false; });
const btn = $("clutchbtn");
btn.addEventListener("pointerdown", () => { clutchButton = true; });
for (const e of ["pointerup", "pointerleave", "pointercancel"]) btn.addEventListener(e, () => { clutchButton = false; });
$("letgo").addEventListener("click", () => send({ t: "let_go" }));
let gainAsked = null, gainAskedAt = 0; // the last gain asked for: key presses faster than the state's 30 Hz add up
function gainSet() {
  if (gainAsked !== null && performance.now() - gainAskedAt < 1000) return gainAsked;
  return state && state.gain_set !== null ? state.gain_set : 1;
}
function setGain(v) {
  gainAsked = Math.max(0, Math.min(1, Math.round(v * 100) / 100));
  gainAskedAt = performance.now();
  send({ t: "gain", v: gainAsked });
}
$("gain").addEventListener("input", (ev) => setGain(+ev.target.value));

let lastInput = performance.now(), lastRumble = 0;
function velocityInput(now) {
  const dt = Math.min(0.1, (now - lastInput) / 1000);
  lastInput = now;
  const right = new THREE.Vector3(), up = new THREE.Vector3(), fwd = new THREE.Vector3();
  camera.getWorldDirection(fwd);
  right.crossVectors(fwd, camera.up).normalize();
  up.crossVectors(right, fwd).normalize();
  const v = new THREE.Vector3();
  const k = (a, b) => (keys.has(a) || keys.has(b) ? 1 : 0);
  v.addScaledVector(right, (k("ArrowRight", "KeyD") - k("ArrowLeft", "KeyA")) * KEY_SPEED);
  v.addScaledVector(up, (k("ArrowUp", "KeyW") - k("ArrowDown", "KeyS")) * KEY_SPEED);
  v.addScaledVector(fwd, (k("KeyE", "KeyE") - k("KeyQ", "KeyQ")) * KEY_SPEED);
  clutchPad = false;
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  for (const pad of pads) {
    if (!pad) continue;
    const ax = (i) => (Math.abs(pad.axes[i] || 0) > 0.15 ? pad.axes[i] : 0);
    v.addScaledVector(right, ax(0) * PAD_SPEED).addScaledVector(up, -ax(1) * PAD_SPEED).addScaledVector(fwd, -ax(3) * PAD_SPEED);
    clutchPad = clutchPad || !!(pad.buttons[0] && pad.buttons[0].pressed);
    const tau = state && state.tau ? Math.max(...state.tau.map((t) => Math.abs(t || 0))) : 0;
    if (pad.vibrationActuator && tau > 0.02 && now - lastRumble > 120) { // the feedback, felt where the browser allows
      lastRumble = now;
      pad.vibrationActuator.playEffect("dual-rumble", { duration: 120, strongMagnitude: Math.min(1, tau / 0.35),
        weakMagnitude: Math.min(1, tau / 0.2) }).catch(() => {});
    }
  }
  if (v.lengthSq() > 0 && !drag) {
    const d = v.multiplyScalar(dt);
    send({ t: "nudge", d: [d.x, d.y, d.z] });
  }
  const clutch = clutchKey || clutchButton || clutchPad;
  if (clutch !== clutchSent) { clutchSent = clutch; send({ t: "clutch", on: clutch }); }
}

// -- the view, every frame --------------------------------------------------------------------
const deg = (v) => (v === null || v === undefined ? "-" : (v * 180 / Math.PI).toFixed(1));
let lastSent = 0, seenLetGo = null, noteTimer = null;
function note(text) {
  $("note").textContent = text;
  clearTimeout(noteTimer);
  noteTimer = setTimeout(() => { $("note").textContent = ""; }, 4000);
}
function hud() {
  if (!state) return;
  $("role").textContent = role === "driver" ? "this page drives the master" : "watching (another page drives)";
  $("link").textContent = state.link; $("link").className = state.link === "up" ? "up" : "down";
  $("mode").textContent = state.mode;
  $("delay").textContent = hello ? `${hello.delay_ms} ms master→slave (set on each daemon)` : "-";
  $("rtt").textContent = state.rtt_ms === null ? "-" : `${state.rtt_ms.toFixed(0)} ms`;
  $("clutch").textContent = state.clutch ? "CLUTCHED: the slave holds" : "engaged";
  $("clutch").className = state.clutch ? "clutched" : "";
  btn.className = state.clutch ? "on" : "";
  $("gainv").textContent = `${state.gain.toFixed(2)} (set ${state.gain_set.toFixed(2)})`;
  if (document.activeElement !== $("gain")) $("gain").value = state.gain_set;
  $("tau").textContent = state.tau.map((t) => t.toFixed(3)).join("  ");
  $("pull").textContent = state.force ? state.force.map((f) => f.toFixed(2)).join("  ") : "(not driven here)";
  $("qm").textContent = state.qm.map(deg).join("  ");
  $("qs").textContent = state.qs ? state.qs.map(deg).join("  ") : "-";
  if (state.let_go_count !== undefined && state.let_go_count !== seenLetGo) { // a new let-go: said for 4 s
    if (seenLetGo !== null) note(`the hand let go: ${state.let_go}`);
    seenLetGo = state.let_go_count;
  }
}
function frame(now) {
  requestAnimationFrame(frame);
  if (role === "driver") { flushDrag(); velocityInput(now); }
  if (!dirty) return;
  dirty = false;
  if (state) {
    setPose(arms.master, state.qm);
    setPose(arms.slave, state.qs);
    setTorque(arms.master, state.tau);
    if (state.goal) {
      goalMark.visible = spring.visible = true;
      goalMark.position.set(...state.goal).add(BASE.master);
      const tip = new THREE.Vector3(...state.tip).add(BASE.master);
      springGeo.setFromPoints([tip, goalMark.position.clone()]);
    }
    if (now - lastSent > 100) { lastSent = now; hud(); }
  }
  if (renderer) renderer.render(scene, camera);
}

async function main() {
  resize();
  placeCamera();
  const text = await (await fetch(`/urdf/phantom_omni.urdf${token ? "?token=" + token : ""}`)).text();
  const doc = new DOMParser().parseFromString(text, "application/xml");
  arms = { master: buildArm(doc, "master"), slave: buildArm(doc, "slave") };
  connect();
  requestAnimationFrame(frame);
}
main();
