// The gesturecast WebSocket protocol, read side: the JSON hello and the little-endian binary frames
// (layout in stream/wire/ws_protocol.py: 24-byte header, then float32 root, joint rotations and positions,
// humanoid rotations; a client that asked for the face with ?face=1 gets GCF2 frames, the same followed by
// the face's expression values, named by the hello's "face"; one that asked for the fingers with ?fingers=1
// gets GCF3 frames: the same as GCF1, then the face values if it asked for them too, then the finger bones'
// local rotations, named by the hello's "fingers" and placed by its "finger_parents" and "finger_rest_offsets").
// Pure functions, no DOM, so they can be reasoned about (and tested) alone.

export const MAGIC = "GCF1";
export const FACE_MAGIC = "GCF2"; // a GCF1 frame followed by float32 face values in [0, 1]
export const FINGERS_MAGIC = "GCF3"; // a GCF1 frame, the face values (when asked for), the finger rotations w,x,y,z
export const HEADER_BYTES = 24;
export const PROTOCOL_VERSION = 1;

const LITTLE_ENDIAN_HOST = new Uint8Array(new Uint16Array([1]).buffer)[0] === 1;

/** Parse and check the hello text; throws an Error saying what is wrong. */
export function parseHello(text) {
  const hello = JSON.parse(text);
  if (hello.type !== "hello") throw new Error(`expected a hello, got type ${JSON.stringify(hello.type)}`);
  if (hello.version !== PROTOCOL_VERSION) throw new Error(`protocol version ${hello.version}, this viewer reads ${PROTOCOL_VERSION}`);
  const count = hello.joint_names.length;
  if (hello.parents.length !== count) throw new Error("hello: joint_names and parents differ in length");
  hello.parents.forEach((parent, index) => {
    if (!(parent >= -1 && parent < index)) throw new Error(`hello: joint ${index} has parent ${parent}`);
  });
  const magic = hello.binary.magic;
  if (![MAGIC, FACE_MAGIC, FINGERS_MAGIC].includes(magic) || hello.binary.endianness !== "little") {
    throw new Error("hello: unknown binary layout");
  }
  const face = magic === FACE_MAGIC ? hello.face : magic === FINGERS_MAGIC ? hello.face ?? [] : [];
  const fingers = magic === FINGERS_MAGIC ? hello.fingers : [];
  const names = (list) => Array.isArray(list) && list.every((name) => typeof name === "string");
  if (!names(face)) throw new Error("hello: face is not a list of names");
  if (!names(fingers) || (magic === FINGERS_MAGIC && fingers.length === 0)) throw new Error("hello: fingers is not a list of bone names");
  const fingerParents = magic === FINGERS_MAGIC ? hello.finger_parents ?? [] : [];
  const fingerRestOffsets = magic === FINGERS_MAGIC ? hello.finger_rest_offsets ?? [] : [];
  const offsets = fingerRestOffsets.every((offset) => Array.isArray(offset) && offset.length === 3);
  if (!names(fingerParents) || ![0, fingers.length].includes(fingerParents.length) || !offsets
    || fingerRestOffsets.length !== fingerParents.length) {
    throw new Error("hello: finger_parents and finger_rest_offsets do not match the fingers");
  }
  return {
    jointNames: hello.joint_names,
    parents: Int32Array.from(hello.parents),
    restOffsets: hello.rest_offsets,
    fps: hello.fps,
    units: hello.units,
    coordinates: hello.coordinates,
    styles: hello.styles ?? [],
    humanoidBones: hello.humanoid_bones ?? [],
    controls: hello.controls ?? [],
    face, // expression names (VRM 1.0) of the values each frame carries; empty for GCF1 frames
    fingers, // Unity HumanBodyBones names of the finger rotations each frame carries; empty but for GCF3 frames
    fingerParents, // each finger bone's parent (its hand or a finger bone); empty from a server that sends none
    fingerRestOffsets, // each finger bone's [x, y, z] rest offset from its parent (the hello's units, T-pose axes)
    frameBytes: hello.binary.frame_bytes,
  };
}

/** Bytes of one frame for J joints and H humanoid bones (as ws_protocol.frame_size). */
export function frameSize(joints, humanoid) {
  return HEADER_BYTES + 4 * (7 + 7 * joints + 4 * humanoid);
}

/** Float32 values of the frame body, as a view when the host is little-endian, else a copy. */
function bodyFloats(buffer, count) {
  if (LITTLE_ENDIAN_HOST) return new Float32Array(buffer, HEADER_BYTES, count);
  const view = new DataView(buffer, HEADER_BYTES, count * 4);
  return Float32Array.from({ length: count }, (_, i) => view.getFloat32(i * 4, true));
}

/** Decode one binary frame (an ArrayBuffer) of a stream whose hello listed `faceCount` face channels and
 *  `fingerCount` finger bones: GCF3 when fingerCount is not 0, else GCF2 when faceCount is not 0, else GCF1;
 *  throws on a wrong magic or length. Quaternions stay w,x,y,z. */
export function decodeFrame(buffer, faceCount = 0, fingerCount = 0) {
  if (buffer.byteLength < HEADER_BYTES) throw new Error(`frame of ${buffer.byteLength} bytes is shorter than its header`);
  const view = new DataView(buffer);
  const magic = String.fromCharCode(...new Uint8Array(buffer, 0, 4));
  if (magic !== (fingerCount ? FINGERS_MAGIC : faceCount ? FACE_MAGIC : MAGIC)) throw new Error(`bad frame magic ${JSON.stringify(magic)}`);
  const joints = view.getUint16(16, true);
  const humanoid = view.getUint16(18, true);
  const expected = frameSize(joints, humanoid) + 4 * (faceCount + 4 * fingerCount);
  if (buffer.byteLength !== expected) throw new Error(`frame of ${buffer.byteLength} bytes, expected ${expected}`);
  const ends = []; // where each part of the body ends, in floats
  let end = 0;
  for (const count of [3, 4, 4 * joints, 3 * joints, 4 * humanoid, faceCount, 4 * fingerCount]) ends.push((end += count));
  const values = bodyFloats(buffer, ends[6]);
  return {
    index: view.getUint32(4, true),
    time: view.getFloat64(8, true),
    audioLevel: view.getFloat32(20, true),
    jointCount: joints,
    humanoidCount: humanoid,
    rootPosition: values.subarray(0, ends[0]),
    rootRotation: values.subarray(ends[0], ends[1]),
    localRotations: values.subarray(ends[1], ends[2]),
    worldPositions: values.subarray(ends[2], ends[3]),
    humanoidRotations: values.subarray(ends[3], ends[4]),
    face: values.subarray(ends[4], ends[5]), // empty without a face
    fingerRotations: values.subarray(ends[5], ends[6]), // empty without fingers
  };
}

/** The JSON control messages the server accepts (stream/wire/ws_protocol.py parse_control). */
export const controlMessages = {
  style: (name) => ({ type: "style", name }),
  blend: (name, weight) => ({ type: "blend", name, weight: Math.min(1, Math.max(0, weight)) }),
  variation: (seed, temperature) => ({ type: "variation", seed, temperature }),
  pause: (paused) => ({ type: "pause", paused }),
};
