// The VRM avatar preview: three.js + @pixiv/three-vrm (vendor/three-vrm.js, loaded only when a .vrm is
// given) drive a VRM 0.x or 1.0 avatar with the stream's normalized humanoid rotations.
//
// The stream's humanoid rotations are local, normalized (identity = T-pose with bones aligned to the
// world), right-handed, Y up, the character facing +Z. three-vrm's normalized bones have world-aligned
// axes too, but their identity is the avatar's own rest pose, which need not be a T-pose (an A-pose is
// legal in VRM 1.0). So each avatar is calibrated on loading: for every spine, arm and leg bone, C(b) is
// the rotation taking its T-pose direction (the same table as stream/live/retarget.py) to its direction
// in the avatar's rest pose; other bones take their parent's. A streamed world rotation W(b) becomes the
// avatar's W(b) C(b)^-1, so each bone points where the stream's points, and the normalized bone gets that
// relative to its parent in the avatar. World rotations are accumulated over Unity's humanoid tree, so a
// bone that only one side has (an avatar without UpperChest, a stream without fingers) loses nothing.
// A stream's procedural fingers (GCF3 frames, named by the hello's "fingers") are local rotations in the same
// normalized convention, so they join the humanoid rotations here and are converted the same way (the
// fingers take their hand's calibration).
// A VRM 0.x model faces −Z: VRMUtils.rotateVRM0 turns it round, and each rotation is turned the same
// way (conjugated by 180° about Y: x and z negate).
// Unity's thumb names are shifted against VRM 1.0's (which three-vrm uses for both versions):
// ThumbProximal -> thumbMetacarpal, ThumbIntermediate -> thumbProximal, ThumbDistal -> thumbDistal.
// The face (a stream's GCF2 frames) drives the avatar's expressions, named as VRM 1.0 names them; three-vrm's
// loader gives a VRM 0.x model's preset blend shapes (a, i, u, e, o, blink, lookup...) those names too, and a
// 0.x group left without a preset but named like one (A, Blink...) is found by that name. Each received frame
// sets every value the avatar has an expression for (names it lacks, e.g. mouthOpen, are skipped), and
// vrm.update() applies them to the morph targets.
// An avatar whose look-at is bone-type (VRM 1.0 lookAt.type "bone", VRM 0.x lookAtTypeName "Bone") turns its eyes
// with the LeftEye and RightEye bones, not with the look expressions: for it the face's lookLeft/lookRight and
// lookUp/lookDown set three-vrm's look-at yaw and pitch (a value of 1 is FULL_LOOK_DEG), whose applier turns the
// eye bones through the avatar's own range maps, facing front in VRM 1.0 and 0.x alike; the stream then leaves
// those two bones alone.

import { pointsExtent } from "./camera.js";

const VENDOR = "./vendor/three-vrm.js";
const THUMB_NAMES = { Proximal: "Metacarpal", Intermediate: "Proximal", Distal: "Distal" };
const SIDES = ["left", "right"];
const MIN_BONE_LENGTH = 1e-6; // metres: shorter bones keep their parent's calibration
const FULL_LOOK_DEG = 20; // the eyes' turn for a look value of 1 (model/features/eyes.py)
const EYES = ["leftEye", "rightEye"];
const LOOKS = ["lookLeft", "lookRight", "lookUp", "lookDown"];
// VRM 0.x blend shape names of the stream's expressions (as VMC receivers know them).
const VRM0_NAMES = {
  aa: "A", ih: "I", ou: "U", ee: "E", oh: "O", blink: "Blink",
  lookUp: "LookUp", lookDown: "LookDown", lookLeft: "LookLeft", lookRight: "LookRight",
};

/** three-vrm's (VRM 1.0) bone name for a Unity HumanBodyBones name: lowerCamelCase, thumbs shifted. */
export function vrmBoneName(unityName) {
  const thumb = /^(Left|Right)Thumb(Proximal|Intermediate|Distal)$/.exec(unityName);
  const name = thumb ? `${thumb[1]}Thumb${THUMB_NAMES[thumb[2]]}` : unityName;
  return name[0].toLowerCase() + name.slice(1);
}

/** Unity's humanoid hierarchy in three-vrm's names, parents first: [bone, parent] (null for hips). */
export const HUMANOID_TREE = (() => {
  const tree = [["hips", null], ["spine", "hips"], ["chest", "spine"], ["upperChest", "chest"], ["neck", "upperChest"],
    ["head", "neck"], ["leftEye", "head"], ["rightEye", "head"], ["jaw", "head"]];
  for (const side of SIDES) {
    tree.push([`${side}Shoulder`, "upperChest"], [`${side}UpperArm`, `${side}Shoulder`],
      [`${side}LowerArm`, `${side}UpperArm`], [`${side}Hand`, `${side}LowerArm`]);
  }
  for (const side of SIDES) {
    tree.push([`${side}UpperLeg`, "hips"], [`${side}LowerLeg`, `${side}UpperLeg`], [`${side}Foot`, `${side}LowerLeg`],
      [`${side}Toes`, `${side}Foot`]);
  }
  for (const side of SIDES) {
    for (const [finger, segments] of [["Thumb", ["Metacarpal", "Proximal", "Distal"]],
      ...["Index", "Middle", "Ring", "Little"].map((f) => [f, ["Proximal", "Intermediate", "Distal"]])]) {
      let parent = `${side}Hand`;
      for (const segment of segments) {
        tree.push([`${side}${finger}${segment}`, parent]);
        parent = `${side}${finger}${segment}`;
      }
    }
  }
  return tree;
})();

// T-pose directions (stream frame: +X the character's left, Y up, +Z forward) of the bones whose rest
// direction is calibrated, with the bones where each may end (the first the avatar has).
const TPOSE = {
  spine: [[0, 1, 0], ["chest", "upperChest", "neck"]],
  chest: [[0, 1, 0], ["upperChest", "neck"]],
  upperChest: [[0, 1, 0], ["neck"]],
  neck: [[0, 1, 0], ["head"]],
  ...Object.fromEntries(SIDES.flatMap((side) => {
    const x = side === "left" ? 1 : -1;
    return [
      [`${side}UpperArm`, [[x, 0, 0], [`${side}LowerArm`]]],
      [`${side}LowerArm`, [[x, 0, 0], [`${side}Hand`]]],
      [`${side}Hand`, [[x, 0, 0], [`${side}MiddleProximal`]]],
      [`${side}UpperLeg`, [[0, -1, 0], [`${side}LowerLeg`]]],
      [`${side}LowerLeg`, [[0, -1, 0], [`${side}Foot`]]],
    ];
  })),
};

// Quaternions as [x, y, z, w] arrays (three.js order), Hamilton product.
const IDENTITY = [0, 0, 0, 1];
/** Quaternion `k` of a frame's flat w,x,y,z array, as [x, y, z, w]. */
const streamedQuaternion = (values, k) => [values[4 * k + 1], values[4 * k + 2], values[4 * k + 3], values[4 * k]];
const qmul = (a, b) => [
  a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1],
  a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0],
  a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3],
  a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2],
];
const qconj = (q) => [-q[0], -q[1], -q[2], q[3]];

/** The smallest rotation taking direction `from` to direction `to` (neither need be unit length). */
export function rotationBetween(from, to) {
  const a = normalized(from);
  const b = normalized(to);
  const d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  if (d < -1 + 1e-9) { // opposite: half a turn about any axis perpendicular to `from`
    const axis = normalized(Math.abs(a[0]) < 0.9 ? [0, -a[2], a[1]] : [-a[1], a[0], 0]);
    return [...axis, 0];
  }
  const q = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0], 1 + d];
  const n = Math.hypot(...q);
  return q.map((v) => v / n);
}

function normalized(v) {
  const n = Math.hypot(v[0], v[1], v[2]);
  return [v[0] / n, v[1] / n, v[2] / n];
}

/** Rest calibration of an avatar: bone name -> C(b) as above, from its rest-pose bone positions
 *  `restPosition(name)` -> [x, y, z] (stream frame) or null when the avatar has no such bone. */
export function restCalibration(restPosition) {
  const calibration = {};
  for (const [bone, parent] of HUMANOID_TREE) {
    const inherited = parent ? calibration[parent] : IDENTITY;
    const head = restPosition(bone);
    const entry = TPOSE[bone];
    const tip = head && entry ? entry[1].map(restPosition).find((p) => p) : null;
    const along = tip ? [tip[0] - head[0], tip[1] - head[1], tip[2] - head[2]] : null;
    calibration[bone] = along && Math.hypot(...along) > MIN_BONE_LENGTH ? rotationBetween(entry[0], along) : inherited;
  }
  return calibration;
}

/** Load the vendored libraries and make a preview inside `stage` (a positioned element). */
export async function createVrmPreview(stage) {
  return new VrmPreview(await import(VENDOR), stage);
}

export class VrmPreview {
  constructor(lib, stage) {
    this.lib = lib;
    this.stage = stage;
    this.renderer = new lib.WebGLRenderer({ antialias: true, alpha: true });
    this.renderer.outputColorSpace = lib.SRGBColorSpace;
    this.renderer.setClearColor(0x000000, 0);
    this.renderer.domElement.className = "vrm-canvas";
    stage.querySelector("#grid").after(this.renderer.domElement); // between the grid and the skeleton
    this.scene = new lib.Scene();
    this.scene.add(new lib.HemisphereLight(0xffffff, 0x445566, 1.6));
    const sun = new lib.DirectionalLight(0xffffff, 1.8);
    sun.position.set(1, 3, 2);
    this.scene.add(sun);
    this.camera = new lib.PerspectiveCamera(40, 1, 0.05, 100);
    this.root = new lib.Group(); // the stream's root transform; the avatar's own scene sits inside it
    this.scene.add(this.root);
    this.clock = new lib.Clock();
    this.vrm = null;
    this.calibration = null; // bone -> C(b), see the top of this file
    this.restBox = null; // the avatar's box in its rest pose, in the root's frame: {low, high}
    this.plan = []; // HUMANOID_TREE with each bone's stream index, normalized node and parent in the avatar
    this.targets = []; // the avatar's bones the stream drives: {index (humanoid) or finger, node}
    this.expressions = []; // the avatar's expressions the face drives: {index (in the frame's face), name}
    this.gaze = null; // for a bone-type look-at: the face's indices of LOOKS, which turn the eyes
    this.framesApplied = 0;
    this.frame = null; // the last frame the avatar was posed as
    this.faceFrame = null; // the last frame whose face was applied
    this.faceFramesApplied = 0;
    this.framePending = false; // fit the orbit camera to the avatar at the next render
    this.boxInView = () => this.worldBox(); // kept in view by the orbit camera's framing
  }

  /** Parse a .vrm file's bytes and show it instead of the previous avatar; returns a description. */
  async load(bytes) {
    const loader = new this.lib.GLTFLoader();
    loader.register((parser) => new this.lib.VRMLoaderPlugin(parser));
    const gltf = await loader.parseAsync(bytes, "");
    const vrm = gltf.userData.vrm;
    if (!vrm || !vrm.humanoid) throw new Error("not a VRM file (no VRM or VRMC_vrm humanoid in it)");
    this.lib.VRMUtils.rotateVRM0(vrm);
    if (this.vrm) {
      this.root.remove(this.vrm.scene);
      this.lib.VRMUtils.deepDispose(this.vrm.scene);
    }
    // Still in its rest pose and outside the root, so world coordinates are the stream's frame.
    vrm.scene.updateMatrixWorld(true);
    const rest = Object.fromEntries(HUMANOID_TREE.map(([bone]) => {
      const node = vrm.humanoid.getRawBoneNode(bone);
      return [bone, node ? node.getWorldPosition(new this.lib.Vector3()).toArray() : null];
    }));
    this.calibration = restCalibration((bone) => rest[bone]);
    this.restBox = this.measure(vrm, Object.values(rest).filter((p) => p));
    this.vrm = vrm;
    this.root.add(vrm.scene);
    this.framesApplied = 0;
    this.frame = null;
    this.framePending = true;
    this.plan = [];
    this.targets = [];
    this.expressions = [];
    this.gaze = null;
    this.faceFrame = null;
    this.faceFramesApplied = 0;
    if (this.hello) this.setStream(this.hello);
    const title = vrm.meta?.name ?? vrm.meta?.title ?? "avatar";
    const off = this.restPoseAngle();
    const pose = off > 2 ? `, rest pose up to ${off.toFixed(0)}° off T-pose, calibrated` : "";
    const face = this.expressions.length ? `, ${this.expressions.length} expressions` : "";
    const eyes = this.gaze ? ", eyes follow the gaze" : "";
    return `${title} (VRM ${this.metaVersion === "0" ? "0.x" : "1.0"}, ${this.targets.length} bones driven${face}${eyes}${pose})`;
  }

  /** The box around the avatar's meshes and bones (in the frame of vrm.scene's parent), in its rest pose. */
  measure(vrm, bonePositions) {
    const low = [Infinity, Infinity, Infinity];
    const high = [-Infinity, -Infinity, -Infinity];
    const add = (p) => {
      for (let axis = 0; axis < 3; axis += 1) {
        low[axis] = Math.min(low[axis], p[axis]);
        high[axis] = Math.max(high[axis], p[axis]);
      }
    };
    bonePositions.forEach(add);
    const corner = new this.lib.Vector3();
    vrm.scene.traverse((object) => {
      if (!object.isMesh || !object.geometry) return;
      if (!object.geometry.boundingBox) object.geometry.computeBoundingBox();
      const { min, max } = object.geometry.boundingBox;
      for (let i = 0; i < 8; i += 1) {
        corner.set(i & 1 ? max.x : min.x, i & 2 ? max.y : min.y, i & 4 ? max.z : min.z);
        add(corner.applyMatrix4(object.matrixWorld).toArray());
      }
    });
    return Number.isFinite(low[0]) ? { low, high } : null;
  }

  /** The largest angle (degrees) between a calibrated bone's rest direction and its T-pose direction. */
  restPoseAngle() {
    const angles = Object.keys(TPOSE).map((bone) => (2 * Math.acos(Math.min(1, Math.abs(this.calibration[bone][3]))) * 180) / Math.PI);
    return Math.max(0, ...angles);
  }

  /** "0" for a VRM 0.x model, "1" for VRM 1.0, null before one is loaded. */
  get metaVersion() {
    return this.vrm ? this.vrm.meta?.metaVersion ?? "1" : null;
  }

  /** Map the stream's humanoid and finger bones (from the hello) onto the avatar's normalized bones, and its
   *  face channels onto the avatar's expressions (the previous stream's expressions are reset first). */
  setStream(hello) {
    this.hello = hello;
    this.plan = [];
    this.targets = [];
    if (!this.vrm) return;
    this.mapExpressions(hello.face);
    this.mapGaze(hello.face);
    const streamed = new Map(hello.humanoidBones.map((unityName, index) => [vrmBoneName(unityName), index]));
    const fingers = new Map((hello.fingers ?? []).map((unityName, index) => [vrmBoneName(unityName), index]));
    const parentOf = Object.fromEntries(HUMANOID_TREE);
    for (const [bone, parent] of HUMANOID_TREE) {
      const node = this.vrm.humanoid.getNormalizedBoneNode(bone);
      let avatarParent = parent;
      while (avatarParent && !this.vrm.humanoid.getNormalizedBoneNode(avatarParent)) avatarParent = parentOf[avatarParent];
      const index = streamed.has(bone) ? streamed.get(bone) : -1;
      const finger = index < 0 && fingers.has(bone) ? fingers.get(bone) : -1;
      const driven = this.gaze && EYES.includes(bone) ? null : node; // the look-at turns these
      this.plan.push({ bone, parent, index, finger, node: driven, avatarParent, inverse: qconj(this.calibration[bone]) });
      if (driven && (index >= 0 || finger >= 0)) this.targets.push({ index, finger, node });
    }
  }

  /** The stream's face channels (VRM 1.0 names) that the avatar has an expression for, under its name. */
  mapExpressions(names) {
    const manager = this.vrm.expressionManager;
    this.expressions.forEach(({ name }) => manager.setValue(name, 0));
    this.expressions = [];
    this.faceFrame = null;
    if (!manager) return;
    names.forEach((channel, index) => {
      const name = [channel, VRM0_NAMES[channel]].find((candidate) => candidate && manager.getExpression(candidate));
      if (name) this.expressions.push({ index, name });
    });
  }

  /** For an avatar with a bone-type look-at and a stream whose face has the look channels, their indices (the
   *  eyes then look ahead until the first face arrives); else null. */
  mapGaze(names) {
    const lookAt = this.vrm.lookAt;
    const bones = lookAt?.applier?.constructor.type === "bone";
    const indices = LOOKS.map((name) => names.indexOf(name));
    this.gaze = bones && indices.every((index) => index >= 0) ? indices : null;
    if (bones) lookAt.reset();
  }

  /** Set the avatar's expressions to a frame's face values, and its look-at to the gaze they encode (three-vrm's
   *  yaw is towards the avatar's own left, its pitch down), once per received frame. */
  applyFace(frame) {
    if (frame === this.faceFrame || frame.face.length === 0) return;
    for (const { index, name } of this.expressions) this.vrm.expressionManager.setValue(name, frame.face[index]);
    if (this.gaze) {
      const [left, right, up, down] = this.gaze.map((index) => frame.face[index]);
      this.vrm.lookAt.yaw = FULL_LOOK_DEG * (left - right);
      this.vrm.lookAt.pitch = FULL_LOOK_DEG * (down - up);
    }
    this.faceFrame = frame;
    this.faceFramesApplied += 1;
  }

  /** Pose the avatar as in `frame`: root transform, then every normalized bone's local rotation (the fingers
   *  from the frame's finger rotations when it has them). */
  applyFrame(frame) {
    const flip = this.metaVersion === "0" ? -1 : 1;
    const q = frame.humanoidRotations;
    const f = frame.fingerRotations ?? [];
    const streamWorld = {}; // the streamed bones' world rotations below the root (missing bones: identity locally)
    const avatarWorld = {}; // the same for the avatar's normalized bones, calibrated to its rest pose
    for (const { bone, parent, index, finger, node, avatarParent, inverse } of this.plan) {
      let local = IDENTITY;
      if (index >= 0) local = streamedQuaternion(q, index);
      else if (finger >= 0 && f.length) local = streamedQuaternion(f, finger);
      const world = parent ? qmul(streamWorld[parent], local) : local;
      streamWorld[bone] = world;
      if (!node) continue;
      const avatar = qmul(world, inverse);
      avatarWorld[bone] = avatar;
      const relative = avatarParent ? qmul(qconj(avatarWorld[avatarParent]), avatar) : avatar;
      node.quaternion.set(flip * relative[0], relative[1], flip * relative[2], relative[3]).normalize();
    }
    const r = frame.rootRotation;
    this.root.quaternion.set(r[1], r[2], r[3], r[0]);
    this.root.position.set(frame.rootPosition[0], 0, frame.rootPosition[2]);
    this.frame = frame;
    this.framesApplied += 1;
  }

  /** Draw the avatar (posed as the latest frame) from the viewer's orbit camera; the first time after a
   *  load, frame the body and the avatar (which then stays in the camera's framing, as on a double-click). */
  render(frame, orbit) {
    const canvas = this.renderer.domElement;
    const width = this.stage.clientWidth;
    const height = this.stage.clientHeight;
    if (canvas.width !== Math.round(width * devicePixelRatio) || canvas.height !== Math.round(height * devicePixelRatio)) {
      this.renderer.setPixelRatio(devicePixelRatio);
      this.renderer.setSize(width, height, false);
    }
    if (this.vrm && frame && this.plan.length) this.applyFrame(frame);
    if (this.vrm && frame && (this.expressions.length || this.gaze)) this.applyFace(frame);
    if (this.vrm) this.vrm.update(this.clock.getDelta());
    if (this.vrm && this.framePending) {
      this.framePending = false;
      orbit.keepInView.add(this.boxInView);
      const box = this.worldBox();
      const body = frame ? pointsExtent(frame.worldPositions) : null;
      if (body) orbit.reset(body.centre, body.height);
      else if (box) orbit.reset(box.low.map((v, axis) => (v + box.high[axis]) / 2), 0);
    }
    this.camera.fov = (orbit.fovY * 180) / Math.PI;
    this.camera.aspect = width / Math.max(1, height);
    this.camera.updateProjectionMatrix();
    this.camera.position.set(...orbit.position());
    this.camera.lookAt(...orbit.target);
    this.renderer.render(this.scene, this.camera);
  }

  /** The avatar's rest-pose box where the root now stands (world metres): {low, high}, or null. */
  worldBox() {
    if (!this.vrm || !this.restBox) return null;
    this.root.updateMatrixWorld(true);
    const low = [Infinity, Infinity, Infinity];
    const high = [-Infinity, -Infinity, -Infinity];
    const corner = new this.lib.Vector3();
    for (let i = 0; i < 8; i += 1) {
      const b = this.restBox;
      corner.set(i & 1 ? b.high[0] : b.low[0], i & 2 ? b.high[1] : b.low[1], i & 4 ? b.high[2] : b.low[2]);
      corner.applyMatrix4(this.root.matrixWorld).toArray().forEach((v, axis) => {
        low[axis] = Math.min(low[axis], v);
        high[axis] = Math.max(high[axis], v);
      });
    }
    return { low, high };
  }

  /** For tests: the screen box {left, top, right, bottom} (CSS pixels of the stage) of worldBox()'s corners. */
  boxOnScreen() {
    const box = this.worldBox();
    if (!box) return null;
    const xs = [];
    const ys = [];
    for (let i = 0; i < 8; i += 1) {
      const p = [i & 1 ? box.high[0] : box.low[0], i & 2 ? box.high[1] : box.low[1], i & 4 ? box.high[2] : box.low[2]];
      const [x, y] = this.project(p);
      xs.push(x);
      ys.push(y);
    }
    return { left: Math.min(...xs), top: Math.min(...ys), right: Math.max(...xs), bottom: Math.max(...ys) };
  }

  /** Where the world point `p` is drawn, in CSS pixels of the stage. */
  project(p) {
    const ndc = new this.lib.Vector3(...p).project(this.camera);
    return [((ndc.x + 1) / 2) * this.stage.clientWidth, ((1 - ndc.y) / 2) * this.stage.clientHeight];
  }

  /** For tests: where the avatar's node `name` is drawn, in CSS pixels of the stage (as the 2-D view's project). */
  screenPosition(name) {
    const world = this.nodeWorldPosition(name);
    return world ? this.project(world) : null;
  }

  /** For tests: the [x, y, z, w] rotation of a normalized bone (three-vrm name), or null. */
  normalizedQuaternion(name) {
    const node = this.vrm?.humanoid.getNormalizedBoneNode(name);
    return node ? node.quaternion.toArray() : null;
  }

  /** For tests: the [x, y, z, w] local rotation of a raw bone (three-vrm name), as skinned, or null. */
  rawQuaternion(name) {
    const node = this.vrm?.humanoid.getRawBoneNode(name);
    return node ? node.quaternion.toArray() : null;
  }

  /** For tests: the value of the avatar's expression `name` (as set from the face), or null without one. */
  expressionValue(name) {
    const manager = this.vrm?.expressionManager;
    return manager?.getExpression(name) ? manager.getValue(name) : null;
  }

  /** For tests: the morph target influences of the mesh at the avatar's node `name` (its glTF node name, or
   *  the first mesh below it: a node of several primitives loads as a group), or null. */
  morphInfluences(name) {
    let mesh = null;
    this.vrm?.scene.getObjectByName(name)?.traverse((object) => {
      if (!mesh && object.morphTargetInfluences) mesh = object;
    });
    return mesh ? Array.from(mesh.morphTargetInfluences) : null;
  }

  /** For tests: the [x, y, z, w] rest calibration C(b) of a bone (three-vrm name), or null. */
  restRotation(name) {
    return this.calibration?.[name] ?? null;
  }

  /** For tests: the world position of the avatar's node called `name` (its glTF node name), or null. */
  nodeWorldPosition(name) {
    const node = this.vrm?.scene.getObjectByName(name);
    if (!node) return null;
    node.updateWorldMatrix(true, false);
    return node.getWorldPosition(new this.lib.Vector3()).toArray();
  }
}
