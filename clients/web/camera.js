// An orbit camera around a target point (right-handed, Y up, like the stream), with the perspective
// projection the Canvas2D view uses. Yaw 0 puts the camera on +Z, facing the character, who faces +Z.

const UP = [0, 1, 0];
const MIN_PITCH = -1.45;
const MAX_PITCH = 1.45;

const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const normalize = (a) => {
  const length = Math.hypot(a[0], a[1], a[2]) || 1;
  return [a[0] / length, a[1] / length, a[2] / length];
};

/** The box {centre, height} around a flat [x, y, z, ...] array of points, to point the camera at. */
export function pointsExtent(positions) {
  const low = [Infinity, Infinity, Infinity];
  const high = [-Infinity, -Infinity, -Infinity];
  for (let i = 0; i < positions.length; i += 1) {
    low[i % 3] = Math.min(low[i % 3], positions[i]);
    high[i % 3] = Math.max(high[i % 3], positions[i]);
  }
  return { centre: low.map((value, axis) => (value + high[axis]) / 2), height: Math.max(0.3, high[1] - low[1]) };
}

export class OrbitCamera {
  constructor() {
    this.fovY = (40 * Math.PI) / 180;
    this.near = 0.05;
    this.aspect = 16 / 9; // width / height of the last view() (framing fits wide boxes too)
    // Boxes besides the body that framing keeps in view: functions returning {low, high} (world
    // metres) or null. A loaded avatar adds its own, so a tall one is not cut off.
    this.keepInView = new Set();
    this.reset([0, 1, 0], 1.8);
  }

  /** Look at `target` from the front, far enough to see a body `height` metres tall around it and every
   *  box of `keepInView` (the target moves to the middle of them all). */
  reset(target, height) {
    const low = [target[0], target[1] - height / 2, target[2]];
    const high = [target[0], target[1] + height / 2, target[2]];
    for (const boxOf of this.keepInView) {
      const box = boxOf();
      if (!box) continue;
      for (let axis = 0; axis < 3; axis += 1) {
        low[axis] = Math.min(low[axis], box.low[axis]);
        high[axis] = Math.max(high[axis], box.high[axis]);
      }
    }
    this.target = low.map((value, axis) => (value + high[axis]) / 2);
    this.yaw = 0.35;
    this.pitch = 0.12;
    const size = Math.max(high[1] - low[1], Math.max(high[0] - low[0], high[2] - low[2]) / this.aspect);
    this.distance = Math.max(0.5, (0.75 * size) / Math.tan(this.fovY / 2));
  }

  /** The camera's position in the world. */
  position() {
    const c = Math.cos(this.pitch);
    return [
      this.target[0] + this.distance * c * Math.sin(this.yaw),
      this.target[1] + this.distance * Math.sin(this.pitch),
      this.target[2] + this.distance * c * Math.cos(this.yaw),
    ];
  }

  /** Camera basis: right, up and forward unit vectors, and the eye position. */
  basis() {
    const eye = this.position();
    const forward = normalize(sub(this.target, eye));
    const right = normalize(cross(forward, UP));
    return { eye, right, up: cross(right, forward), forward };
  }

  /** Turn around the target by a drag of (dx, dy) pixels. */
  orbit(dx, dy) {
    this.yaw -= dx * 0.008;
    this.pitch = Math.min(MAX_PITCH, Math.max(MIN_PITCH, this.pitch + dy * 0.008));
  }

  /** Move closer (factor < 1) or further away (> 1). */
  zoom(factor) {
    this.distance = Math.min(50, Math.max(0.2, this.distance * factor));
  }

  /** Slide the target with the view plane by a drag of (dx, dy) pixels in a view `height` pixels tall. */
  pan(dx, dy, height) {
    const { right, up } = this.basis();
    const metresPerPixel = (2 * this.distance * Math.tan(this.fovY / 2)) / height;
    for (let axis = 0; axis < 3; axis += 1) {
      this.target[axis] += (-dx * right[axis] + dy * up[axis]) * metresPerPixel;
    }
  }

  /** The view of a width × height canvas: project(point) -> [x, y, depth] (pixels, metres) and
   *  segment(a, b) -> the two projected ends of the part of a-b in front of the near plane, or null. */
  view(width, height) {
    if (width > 0 && height > 0) this.aspect = width / height;
    const { eye, right, up, forward } = this.basis();
    const focal = height / 2 / Math.tan(this.fovY / 2);
    const near = this.near;
    const project = (point) => {
      const v = sub(point, eye);
      const depth = dot(v, forward);
      return [width / 2 + (focal * dot(v, right)) / depth, height / 2 - (focal * dot(v, up)) / depth, depth];
    };
    const segment = (a, b) => {
      const da = dot(sub(a, eye), forward) - near;
      const db = dot(sub(b, eye), forward) - near;
      if (da < 0 && db < 0) return null;
      if (da >= 0 && db >= 0) return [project(a), project(b)];
      const t = da / (da - db);
      const cut = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])];
      return da < 0 ? [project(cut), project(b)] : [project(a), project(cut)];
    };
    return { project, segment, focal };
  }
}
