// The skeleton drawn with Canvas2D (no WebGL, no libraries): a ground grid on a canvas at the back, and
// each bone as a line from a joint's world position to its parent's on a canvas in front (coloured by
// side, thicker when nearer the camera). An avatar view can sit between the two.
// A stream's fingers (GCF3 frames, with the hello's finger parents and rest offsets) are drawn from each hand:
// the hand joint (the source joint named like the humanoid hand) is where the stream's world positions put it,
// turned as the humanoid rotations turn the normalized hand (the root's rotation, then the local rotations
// from the hips down the arm); each finger bone sits at its rest offset from its parent, turned by the parent's
// world rotation, and turns by its own streamed local rotation (forward kinematics, quaternions w, x, y, z).
// A finger's last segment ends one distal rest offset beyond its distal joint (the hello names no tip).

const GRID_STEP = 0.5; // metres
const GRID_HALF_LINES = 8;
const BONE_RADIUS = 0.012; // metres: bones are drawn this thick (2x) at their depth
const COLOURS = { left: "#4fc3f7", right: "#ffb74d", centre: "#e0e0e0", joint: "#ffffff" };
const FINGER_RADIUS = 0.005; // metres
const GRID_COLOUR = "rgba(160, 170, 190, 0.25)";
// The humanoid bones from the hips to each hand (Unity names; "Side" stands for Left or Right); bones the
// stream lacks turn nothing.
const HAND_CHAIN = ["Hips", "Spine", "Chest", "UpperChest", "SideShoulder", "SideUpperArm", "SideLowerArm", "SideHand"];
const AXIS_COLOUR = "rgba(160, 170, 190, 0.55)";

/** Which side each joint is on, from its name ("Left..."/"l_"... vs "Right..."/"r_"...). */
export function jointSides(names) {
  return names.map((name) => {
    if (/left|^l[_.]/i.test(name)) return "left";
    if (/right|^r[_.]/i.test(name)) return "right";
    return "centre";
  });
}

/** One world-space line on `ctx`, clipped at the near plane. */
function line(ctx, view, a, b, colour, width) {
  const ends = view.segment(a, b);
  if (!ends) return;
  ctx.strokeStyle = colour;
  ctx.lineWidth = width;
  ctx.beginPath();
  ctx.moveTo(ends[0][0], ends[0][1]);
  ctx.lineTo(ends[1][0], ends[1][1]);
  ctx.stroke();
}

/** The world position of joint `j` in a frame's flat positions array. */
const jointPoint = (positions, j) => [positions[3 * j], positions[3 * j + 1], positions[3 * j + 2]];

/** Quaternion product a·b, both [w, x, y, z]. */
const qmul = (a, b) => [
  a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
  a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
  a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
  a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
];

/** The vector `v` turned by the unit quaternion `q` ([w, x, y, z]). */
function rotate(q, v) {
  const [w, x, y, z] = q;
  const t = [2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])];
  return [
    v[0] + w * t[0] + y * t[2] - z * t[1],
    v[1] + w * t[1] + z * t[0] - x * t[2],
    v[2] + w * t[2] + x * t[1] - y * t[0],
  ];
}

/** Quaternion `k` of a frame's flat w, x, y, z array. */
const quaternion = (values, k) => [values[4 * k], values[4 * k + 1], values[4 * k + 2], values[4 * k + 3]];

/** How to draw a hello's fingers: per hand its joint and the humanoid indices of its chain, per finger bone its
 *  parent (a hand's index in `hands`, or an earlier finger bone's), rest offset and whether a tip ends it; null
 *  without fingers, finger parents and rest offsets, or when no joint is named like either hand. */
export function fingerPlan(hello) {
  if (!hello.fingers.length || hello.fingerParents.length !== hello.fingers.length) return null;
  const simple = (name) => name.toLowerCase().replace(/[^a-z]/g, "");
  const joints = hello.jointNames.map(simple);
  const hands = ["Left", "Right"].map((side) => {
    const name = `${side}Hand`;
    const exact = hello.jointNames.indexOf(name);
    const joint = exact >= 0 ? exact : joints.findIndex((joint) => joint.endsWith(simple(name)));
    const chain = HAND_CHAIN.map((bone) => hello.humanoidBones.indexOf(bone.replace("Side", side)));
    return { name, joint, chain };
  });
  const bones = hello.fingers.map((name, k) => {
    const hand = hands.findIndex((entry) => entry.name === hello.fingerParents[k]);
    const parent = hand >= 0 ? -1 : hello.fingers.indexOf(hello.fingerParents[k]);
    return { name, hand, parent, offset: hello.fingerRestOffsets[k], side: name.startsWith("Left") ? "left" : "right" };
  });
  if (bones.some(({ hand, parent }, k) => hand < 0 && !(parent >= 0 && parent < k))) return null;
  bones.forEach((bone, k) => { bone.tip = !bones.some(({ parent }) => parent === k); });
  return hands.some(({ joint }) => joint >= 0) ? { hands, bones } : null;
}

/** In a frame: each hand's world [position, rotation] and each finger bone's (null where a hand has no joint),
 *  and each finger's tip (one distal offset beyond its distal bone, keyed by that bone's index). */
export function fingerPose(plan, frame) {
  const hands = plan.hands.map(({ joint, chain }) => {
    if (joint < 0) return null;
    let rotation = Array.from(frame.rootRotation);
    for (const index of chain) if (index >= 0) rotation = qmul(rotation, quaternion(frame.humanoidRotations, index));
    return [jointPoint(frame.worldPositions, joint), rotation];
  });
  const poses = [];
  const tips = new Map();
  plan.bones.forEach(({ hand, parent, offset, tip }, k) => {
    const from = parent >= 0 ? poses[parent] : hands[hand];
    if (!from) {
      poses.push(null);
      return;
    }
    const step = rotate(from[1], offset);
    const position = from[0].map((value, axis) => value + step[axis]);
    const rotation = qmul(from[1], quaternion(frame.fingerRotations, k));
    poses.push([position, rotation]);
    if (tip) {
      const end = rotate(rotation, offset);
      tips.set(k, position.map((value, axis) => value + end[axis]));
    }
  });
  return { hands, poses, tips };
}

/** Match a canvas's pixel size to its CSS size × devicePixelRatio, clear it; returns [cssWidth, cssHeight]. */
function fitCanvas(context) {
  const canvas = context.canvas;
  const ratio = window.devicePixelRatio || 1;
  const width = canvas.clientWidth;
  const height = canvas.clientHeight;
  if (canvas.width !== Math.round(width * ratio) || canvas.height !== Math.round(height * ratio)) {
    canvas.width = Math.round(width * ratio);
    canvas.height = Math.round(height * ratio);
  }
  context.setTransform(ratio, 0, 0, ratio, 0, 0);
  context.clearRect(0, 0, width, height);
  return [width, height];
}

export class SkeletonView {
  /** `gridCanvas` is drawn behind, `canvas` (the skeleton) in front; both cover the same area. */
  constructor(gridCanvas, canvas, camera) {
    this.grid = gridCanvas.getContext("2d");
    this.context = canvas.getContext("2d");
    this.camera = camera;
    this.parents = [];
    this.sides = [];
    this.bounds = null;
    this.fingers = null; // fingerPlan of the stream, or null
    this.fingerFrame = null; // for tests: the frame whose fingers were drawn last, and their fingerPose
    this.fingerPose = null;
  }

  /** Remember the skeleton of a new stream (joint sides for colours, how to place its fingers). */
  setSkeleton(hello) {
    this.parents = hello.parents;
    this.sides = jointSides(hello.jointNames);
    this.fingers = fingerPlan(hello);
    this.fingerFrame = null;
    this.fingerPose = null;
  }

  /** Draw the grid and one frame's skeleton (none when `frame` is null or `skeleton` is false), its fingers too. */
  draw(frame, skeleton = true) {
    const [width, height] = fitCanvas(this.grid);
    fitCanvas(this.context);
    const view = this.camera.view(width, height);
    this.drawGrid(view);
    this.bounds = frame && skeleton ? this.drawSkeleton(view, frame.worldPositions) : null;
    if (frame && skeleton && this.fingers && frame.fingerRotations.length) this.drawFingers(view, frame);
  }

  /** Each finger bone as a line from its parent (its hand or the previous bone), and each finger's tip segment. */
  drawFingers(view, frame) {
    const ctx = this.context;
    const pose = fingerPose(this.fingers, frame);
    const segment = (a, b, side) => {
      const depth = Math.max(view.project(a)[2], view.project(b)[2], 0.1);
      line(ctx, view, a, b, COLOURS[side], Math.max(1, (2 * FINGER_RADIUS * view.focal) / depth));
    };
    this.fingers.bones.forEach(({ hand, parent, side }, k) => {
      const from = parent >= 0 ? pose.poses[parent] : pose.hands[hand];
      if (!from) return;
      segment(from[0], pose.poses[k][0], side);
      if (pose.tips.has(k)) segment(pose.poses[k][0], pose.tips.get(k), side);
    });
    this.fingerFrame = frame;
    this.fingerPose = pose;
  }

  /** Ground lines every GRID_STEP metres around the point below the camera target. */
  drawGrid(view) {
    const ctx = this.grid;
    const cx = Math.round(this.camera.target[0] / GRID_STEP) * GRID_STEP;
    const cz = Math.round(this.camera.target[2] / GRID_STEP) * GRID_STEP;
    const extent = GRID_HALF_LINES * GRID_STEP;
    for (let i = -GRID_HALF_LINES; i <= GRID_HALF_LINES; i += 1) {
      const x = cx + i * GRID_STEP;
      const z = cz + i * GRID_STEP;
      line(ctx, view, [x, 0, cz - extent], [x, 0, cz + extent], Math.abs(x) < 1e-6 ? AXIS_COLOUR : GRID_COLOUR, 1);
      line(ctx, view, [cx - extent, 0, z], [cx + extent, 0, z], Math.abs(z) < 1e-6 ? AXIS_COLOUR : GRID_COLOUR, 1);
    }
  }

  /** Bones and joints; returns the screen box {left, top, right, bottom} (CSS px) of the joints in view. */
  drawSkeleton(view, positions) {
    const ctx = this.context;
    const box = { left: Infinity, top: Infinity, right: -Infinity, bottom: -Infinity };
    ctx.lineCap = "round";
    this.parents.forEach((parent, j) => {
      if (parent < 0) return;
      const a = jointPoint(positions, parent);
      const b = jointPoint(positions, j);
      const depth = Math.max(view.project(a)[2], view.project(b)[2], 0.1);
      line(ctx, view, a, b, COLOURS[this.sides[j]], Math.max(1.5, (2 * BONE_RADIUS * view.focal) / depth));
    });
    ctx.fillStyle = COLOURS.joint;
    this.parents.forEach((_, j) => {
      const [x, y, depth] = view.project(jointPoint(positions, j));
      if (depth <= this.camera.near) return;
      const radius = Math.max(1.5, (BONE_RADIUS * view.focal) / depth);
      ctx.beginPath();
      ctx.arc(x, y, radius, 0, 2 * Math.PI);
      ctx.fill();
      box.left = Math.min(box.left, x - radius);
      box.top = Math.min(box.top, y - radius);
      box.right = Math.max(box.right, x + radius);
      box.bottom = Math.max(box.bottom, y + radius);
    });
    return Number.isFinite(box.left) ? box : null;
  }
}
