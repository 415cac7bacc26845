// The viewer page: connects to the server that served it (or ?ws=URL), asking for the face and the fingers,
// draws the streamed skeleton, shows the live figures and the face's values, and sends the style controls.
// window.__gesturecast exposes its state to tests.

import { OrbitCamera } from "./camera.js";
import { StreamConnection } from "./connection.js";
import { StylePanel } from "./controls.js";
import { FaceReadout } from "./face-readout.js";
import { SkeletonView } from "./skeleton-view.js";
import { FrameStats } from "./stats.js";

const PANEL_INTERVAL_MS = 250;
const LEVEL_FLOOR_DB = -60;

const $ = (id) => document.getElementById(id);

/** The WebSocket URL: ?ws=URL when given, else the host and port this page came from; a ?token= of the
 *  page's own URL is passed on (a server started with --token refuses clients without it), face=1 asks for
 *  the face and fingers=1 for the fingers (GCF2 or GCF3 frames; a stream without them sends the frames it has). */
export function socketUrl(location) {
  const query = new URLSearchParams(location.search);
  const url = new URL(query.get("ws") || `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/`);
  if (query.get("token") && !url.searchParams.has("token")) url.searchParams.set("token", query.get("token"));
  if (!url.searchParams.has("face")) url.searchParams.set("face", "1");
  if (!url.searchParams.has("fingers")) url.searchParams.set("fingers", "1");
  return url.href;
}

/** The box {centre, height} around a frame's joints, to point the camera at. */
function frameExtent(positions) {
  const low = [Infinity, Infinity, Infinity];
  const high = [-Infinity, -Infinity, -Infinity];
  for (let i = 0; i < positions.length; i += 1) {
    low[i % 3] = Math.min(low[i % 3], positions[i]);
    high[i % 3] = Math.max(high[i % 3], positions[i]);
  }
  return { centre: low.map((value, axis) => (value + high[axis]) / 2), height: Math.max(0.3, high[1] - low[1]) };
}

/** "−23.4 dB" and a 0..1 meter fill for an RMS level in dBFS. */
function describeLevel(db) {
  if (!Number.isFinite(db) || db <= -120) return ["silent", 0];
  return [`${db.toFixed(1)} dB`, Math.min(1, Math.max(0, 1 - db / LEVEL_FLOOR_DB))];
}

const camera = new OrbitCamera();
const view = new SkeletonView($("grid"), $("view"), camera);
const stats = new FrameStats();
const face = new FaceReadout($("face"), $("face-bars"));
const state = { hello: null, frame: null, connected: false, status: "connecting", style: "", framed: false, lastRoot: null };
const panel = new StylePanel(
  {
    style: $("style-select"), blendStyle: $("blend-select"), blendWeight: $("blend-weight"),
    blendValue: $("blend-value"), temperature: $("temperature"), variation: $("variation"),
    pause: $("pause"), active: $("active-style"),
  },
  (message) => connection.send(message),
);
const overlays = []; // other views drawn each animation frame (the VRM preview registers here)

const connection = new StreamConnection(socketUrl(window.location), {
  onHello(hello) {
    state.hello = hello;
    state.lastRoot = null;
    stats.reset();
    view.setSkeleton(hello);
    panel.setStyles(hello.styles);
    face.setChannels(hello.face);
    $("skeleton-info").textContent = `${hello.jointNames.length} joints, ${hello.humanoidBones.length + hello.fingers.length} humanoid, ${hello.fps} fps`;
    overlays.forEach((overlay) => overlay.setStream(hello));
  },
  onFrame(frame, arrival) {
    stats.add(arrival, frame.time);
    followRoot(frame.rootPosition);
    state.frame = frame;
    if (!state.framed) reframe();
  },
  onNotice(message) {
    if (message.type === "style") {
      state.style = message.name;
      panel.setActive(message.name);
    }
  },
  onState(status, detail) {
    state.status = status;
    state.connected = status === "connected";
    $("status").dataset.state = status;
    $("status-text").textContent = status === "connected" ? `connected to ${detail}` : `${status} (${detail})`;
  },
});

/** Keep the camera target over the character when its root walks (pans stay as offsets). */
function followRoot(root) {
  if (state.lastRoot) {
    camera.target[0] += root[0] - state.lastRoot[0];
    camera.target[2] += root[2] - state.lastRoot[2];
  }
  state.lastRoot = [root[0], root[1], root[2]];
}

/** Point the camera at the whole body of the latest frame. */
function reframe() {
  if (!state.frame) return;
  const { centre, height } = frameExtent(state.frame.worldPositions);
  camera.reset(centre, height);
  state.framed = true;
}

function updatePanel() {
  const frame = state.frame;
  const [p50, p99] = stats.latency();
  $("frame-index").textContent = frame ? String(frame.index) : "–";
  $("fps").textContent = state.connected ? stats.fps().toFixed(1) : "0.0";
  $("latency").textContent = Number.isFinite(p50) ? `${p50.toFixed(1)} / ${p99.toFixed(1)} ms` : "–";
  const [levelText, fill] = describeLevel(frame ? frame.audioLevel : NaN);
  $("level").textContent = levelText;
  $("level-bar").style.width = `${(fill * 100).toFixed(0)}%`;
}

function render() {
  const drawSkeleton = $("show-skeleton").checked;
  view.draw(state.frame, drawSkeleton);
  face.show(state.frame);
  overlays.forEach((overlay) => overlay.render(state.frame, camera));
  requestAnimationFrame(render);
}

/** Orbit (left drag), pan (shift/ctrl/right/middle drag), zoom (wheel), reframe (double-click). */
function bindPointer(canvas) {
  let last = null;
  canvas.addEventListener("pointerdown", (event) => {
    canvas.setPointerCapture(event.pointerId);
    last = { x: event.clientX, y: event.clientY, pan: event.button !== 0 || event.shiftKey || event.ctrlKey };
  });
  canvas.addEventListener("pointermove", (event) => {
    if (!last) return;
    const dx = event.clientX - last.x;
    const dy = event.clientY - last.y;
    if (last.pan) camera.pan(dx, dy, canvas.clientHeight);
    else camera.orbit(dx, dy);
    last.x = event.clientX;
    last.y = event.clientY;
  });
  const end = () => { last = null; };
  canvas.addEventListener("pointerup", end);
  canvas.addEventListener("pointercancel", end);
  canvas.addEventListener("wheel", (event) => {
    event.preventDefault();
    camera.zoom(Math.exp(event.deltaY * 0.001));
  }, { passive: false });
  canvas.addEventListener("dblclick", reframe);
  canvas.addEventListener("contextmenu", (event) => event.preventDefault());
}

/** Show a .vrm file as an avatar driven by the stream (the three.js bundle is fetched on first use). */
async function loadAvatar(file) {
  const status = $("vrm-status");
  status.textContent = `loading ${file.name}…`;
  try {
    if (!avatar) {
      avatar = import("./vrm-preview.js")
        .then(({ createVrmPreview }) => createVrmPreview($("stage")))
        .catch((error) => {
          avatar = null; // let a later file try again
          throw error;
        });
    }
    const preview = await avatar;
    if (state.hello) preview.setStream(state.hello);
    const description = await preview.load(await file.arrayBuffer());
    if (!overlays.includes(preview)) overlays.push(preview);
    status.textContent = `${file.name}: ${description}`;
  } catch (error) {
    status.textContent = `${file.name}: ${error.message}`;
    console.warn("gesturecast: VRM preview failed:", error);
  }
}

/** Dropping a file anywhere on the view loads it as an avatar; so does the file input. */
function bindAvatarInputs(stage, input) {
  stage.addEventListener("dragover", (event) => {
    event.preventDefault();
    stage.classList.add("dragging");
  });
  stage.addEventListener("dragleave", () => stage.classList.remove("dragging"));
  stage.addEventListener("drop", (event) => {
    event.preventDefault();
    stage.classList.remove("dragging");
    const file = event.dataTransfer.files[0];
    if (file) loadAvatar(file);
  });
  input.addEventListener("change", () => {
    if (input.files[0]) loadAvatar(input.files[0]);
    input.value = "";
  });
}

let avatar = null; // a Promise of the VrmPreview, made on the first .vrm
bindPointer($("view"));
bindAvatarInputs($("stage"), $("vrm-file"));
setInterval(updatePanel, PANEL_INTERVAL_MS);
requestAnimationFrame(render);
connection.open();

window.__gesturecast = { state, stats, camera, view, face, connection, overlays, reframe, get avatar() { return avatar; } };
