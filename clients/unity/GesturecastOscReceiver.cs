// GesturecastOscReceiver: drives a Unity Humanoid avatar from gesturecast's raw OSC stream.
//
// Needs OscJack (keijiro, UPM package "jp.keijiro.osc-jack"); setup steps are in README.md beside this file.
// The address space is docs/osc-address-space.md: every datagram is one message whose first arguments are
// the frame index (i) and the stream time (f); a frame is /gesturecast/frame, /gesturecast/root and the
// chunks of /gesturecast/joints/rot and /gesturecast/joints/pos, and the joint names come in
// /gesturecast/skeleton every 30 frames. Frames are reassembled by index on OscJack's receive thread, where
// every field is bounded and nothing throws (an exception there would stop OscJack's receive loop). The main
// thread keeps the last few complete frames and, in LateUpdate (after any Animator), shows the pose at a
// playback time one frame behind the newest, interpolated (slerp) between the two frames around it, so the
// motion is smooth on any display rate; across a lost frame it extrapolates briefly, then holds.
//
// A restarted gesturecast (frame index going back) or another skeleton description is followed at once.
// The face (/gesturecast/face) sets a SkinnedMeshRenderer's blendshapes through a name map: GesturecastFace.cs.
// The finger bones (/gesturecast/fingers) are received here and posed by the GesturecastFingers component.
//
// Retargeting: gesturecast's shipped skeletons (ZEGGS, the procedural humanoid) have a T-pose rest (all local
// rotations zero, facing +Z), so a source joint's world rotation is its rotation away from the T-pose. The
// pose each bone has when the component starts is its rest; each bound bone gets, relative to its rest local
// rotation, the source's rotation relative to the nearest bound ancestor, taken in world-aligned axes (the
// VMC convention for normalized humanoid bones). Right-handed source values become Unity's left-handed ones by
// mirroring X (docs/osc-address-space.md): position (-x, y, z), quaternion (w, x, y, z) -> Quaternion(x, -y, -z, w).

using System;
using System.Collections.Generic;
using OscJack;
using UnityEngine;

namespace Gesturecast
{
    /// <summary>One source joint driving one humanoid bone (for a merged chain, name its last joint).</summary>
    [Serializable]
    public struct JointBinding
    {
        public string joint;
        public HumanBodyBones bone;

        public JointBinding(string joint, HumanBodyBones bone)
        {
            this.joint = joint;
            this.bone = bone;
        }
    }

    /// <summary>One pose as received: local rotations (w, x, y, z per joint) and world positions (x, y, z).</summary>
    public sealed class OscFrame
    {
        public int index;
        public float time;
        public int jointCount = -1;
        public int generation;    // which stream (OscFrameAssembler.Generation) the frame belongs to
        public int rotationsReceived;
        public int positionsReceived;
        public int extent;        // one past the highest joint any chunk carried
        public float[] rotations = new float[0];
        public float[] positions = new float[0];
        bool[] _rotationSeen = new bool[0];
        bool[] _positionSeen = new bool[0];

        public bool Complete
        {
            get { return jointCount > 0 && rotationsReceived == jointCount && positionsReceived == jointCount; }
        }

        public void Reset(int frameIndex, int frameGeneration)
        {
            index = frameIndex;
            generation = frameGeneration;
            time = 0f;
            jointCount = -1;
            rotationsReceived = 0;
            positionsReceived = 0;
            extent = 0;
            Array.Clear(_rotationSeen, 0, _rotationSeen.Length);
            Array.Clear(_positionSeen, 0, _positionSeen.Length);
        }

        /// <summary>Room for `joints` joints (bounded by the caller).</summary>
        public void Reserve(int joints)
        {
            if (_rotationSeen.Length >= joints) return;
            Array.Resize(ref rotations, joints * 4);
            Array.Resize(ref positions, joints * 3);
            Array.Resize(ref _rotationSeen, joints);
            Array.Resize(ref _positionSeen, joints);
        }

        /// <summary>Copy `count` items from `values`; a joint received twice (a duplicated datagram) counts once.</summary>
        public void Store(int first, float[] values, int count, int width)
        {
            Reserve(first + count);
            var target = width == 4 ? rotations : positions;
            var seen = width == 4 ? _rotationSeen : _positionSeen;
            Array.Copy(values, 0, target, first * width, count * width);
            for (int j = first; j < first + count; j++)
            {
                if (seen[j]) continue;
                seen[j] = true;
                if (width == 4) rotationsReceived++;
                else positionsReceived++;
            }
            extent = Math.Max(extent, first + count);
        }
    }

    /// <summary>
    /// Thread-safe reassembly of chunked frames by index, and the skeleton's names and parents.
    /// The receive thread calls the Add... methods (which bound every field and reject, never throw); the main
    /// thread takes the complete frames in order. A header (/gesturecast/frame or /gesturecast/skeleton) for an
    /// index at or below the newest complete frame means gesturecast restarted (a frame cannot complete before its
    /// header, and the skeleton is sent before its frame): the assembler starts a new generation
    /// at once instead of ignoring frames until the index passes the old one.
    /// </summary>
    public sealed class OscFrameAssembler
    {
        /// <summary>The most joints a stream may have (the shipped skeletons have 24 to 75).</summary>
        public const int MaxJoints = 512;
        const int MaxPending = 8;   // frames being assembled at once; more means chunks are lost or garbage
        const int MaxCompleted = 8; // complete frames waiting for the main thread

        readonly object _lock = new object();
        readonly Dictionary<int, OscFrame> _pending = new Dictionary<int, OscFrame>();
        readonly Stack<OscFrame> _pool = new Stack<OscFrame>();
        readonly Queue<OscFrame> _completed = new Queue<OscFrame>();
        readonly List<int> _stale = new List<int>();
        int _newestComplete = -1;

        string[] _names = new string[0];
        int[] _parents = new int[0];
        int _buildIndex = -1;
        int _buildCount;
        int _buildReceived;
        string[] _buildNames = new string[0];
        int[] _buildParents = new int[0];

        public int FramesCompleted { get; private set; }
        /// <summary>Frames lost: a chunk never arrived, or the main thread fell more than 8 frames behind.</summary>
        public int FramesDropped { get; private set; }
        /// <summary>Messages ignored because a field was out of bounds or reading them failed.</summary>
        public int MessagesRejected { get; private set; }
        /// <summary>Why the first rejected message was rejected (null while none was).</summary>
        public string FirstRejection { get; private set; }
        /// <summary>Incremented each time a new stream is detected; frames carry the generation they belong to.</summary>
        public int Generation { get; private set; }
        /// <summary>Incremented each time a complete skeleton description differs from the previous one.</summary>
        public int SkeletonVersion { get; private set; }

        /// <summary>Count a rejected message (callable from any thread; never throws).</summary>
        public void Reject(string reason)
        {
            lock (_lock)
            {
                MessagesRejected++;
                if (FirstRejection == null) FirstRejection = reason;
            }
        }

        public void AddHeader(int index, float time, int jointCount)
        {
            if (!ValidStamp(index, time)) return;
            if (jointCount <= 0 || jointCount > MaxJoints)
            {
                Reject("/gesturecast/frame with joint count " + jointCount + " (1.." + MaxJoints + " allowed)");
                return;
            }
            lock (_lock)
            {
                if (index <= _newestComplete) NewStream(); // a header is never late: a restart
                var frame = Pending(index);
                if (frame == null) return;
                if (frame.extent > jointCount)
                {
                    Forget(frame);
                    RejectLocked("a frame whose chunks reach joint " + frame.extent + " but its header says " + jointCount);
                    return;
                }
                frame.time = time;
                frame.jointCount = jointCount;
                frame.Reserve(jointCount);
                Finish(frame);
            }
        }

        public void AddRotations(int index, float time, int first, float[] values, int count)
        {
            AddChunk(index, time, first, values, count, 4);
        }

        public void AddPositions(int index, float time, int first, float[] values, int count)
        {
            AddChunk(index, time, first, values, count, 3);
        }

        void AddChunk(int index, float time, int first, float[] values, int count, int width)
        {
            if (!ValidStamp(index, time)) return;
            if (first < 0 || count <= 0 || first > MaxJoints - count || values.Length < count * width)
            {
                Reject("a joint chunk for joints " + first + " + " + count + " (at most " + MaxJoints + ")");
                return;
            }
            lock (_lock)
            {
                var frame = Pending(index);
                if (frame == null) return;
                if (frame.jointCount > 0 && first + count > frame.jointCount)
                {
                    RejectLocked("a joint chunk past the frame's " + frame.jointCount + " joints");
                    return;
                }
                frame.time = time;
                frame.Store(first, values, count, width);
                Finish(frame);
            }
        }

        public void AddSkeleton(int index, float time, int jointCount, int first, string[] names, int[] parents, int count)
        {
            if (!ValidStamp(index, time)) return;
            if (jointCount <= 0 || jointCount > MaxJoints || first < 0 || count <= 0 || first > jointCount - count)
            {
                Reject("/gesturecast/skeleton for joints " + first + " + " + count + " of " + jointCount);
                return;
            }
            lock (_lock)
            {
                if (index <= _newestComplete) NewStream(); // a header is never late: a restart
                if (index != _buildIndex || jointCount != _buildCount)
                {
                    _buildIndex = index;
                    _buildCount = jointCount;
                    _buildReceived = 0;
                    if (_buildNames.Length < jointCount)
                    {
                        _buildNames = new string[jointCount];
                        _buildParents = new int[jointCount];
                    }
                    Array.Clear(_buildNames, 0, jointCount);
                }
                for (int k = 0; k < count; k++)
                {
                    int j = first + k;
                    if (_buildNames[j] == null) _buildReceived++;
                    _buildNames[j] = names[k] ?? "";
                    _buildParents[j] = parents[k];
                }
                if (_buildReceived == jointCount) FinishSkeleton();
            }
        }

        void FinishSkeleton()
        {
            int count = _buildCount;
            _buildIndex = -1;
            _buildCount = 0;
            for (int j = 0; j < count; j++)
            {
                if (_buildParents[j] < -1 || _buildParents[j] >= j) // parents come before their children
                {
                    RejectLocked("a skeleton where joint " + j + " has parent " + _buildParents[j]);
                    return;
                }
            }
            bool same = _names.Length == count;
            for (int j = 0; same && j < count; j++)
                same = _names[j] == _buildNames[j] && _parents[j] == _buildParents[j];
            if (same) return; // the description every 30 frames, unchanged
            _names = new string[count];
            _parents = new int[count];
            Array.Copy(_buildNames, _names, count);
            Array.Copy(_buildParents, _parents, count);
            SkeletonVersion++;
        }

        /// <summary>The joint names, parent indices and version of the newest complete skeleton description.</summary>
        public bool TryGetSkeleton(out string[] names, out int[] parents, out int version)
        {
            lock (_lock)
            {
                version = SkeletonVersion;
                names = version > 0 ? (string[])_names.Clone() : null;
                parents = version > 0 ? (int[])_parents.Clone() : null;
                return version > 0;
            }
        }

        /// <summary>The oldest complete frame not taken yet; hand it back with Recycle when done.</summary>
        public bool TryTake(out OscFrame frame)
        {
            lock (_lock)
            {
                frame = _completed.Count > 0 ? _completed.Dequeue() : null;
                return frame != null;
            }
        }

        public void Recycle(OscFrame frame)
        {
            lock (_lock) _pool.Push(frame);
        }

        bool ValidStamp(int index, float time)
        {
            if (index >= 0 && !float.IsNaN(time) && !float.IsInfinity(time)) return true;
            Reject("a message with frame index " + index + " and time " + time);
            return false;
        }

        void RejectLocked(string reason)
        {
            MessagesRejected++;
            if (FirstRejection == null) FirstRejection = reason;
        }

        void NewStream()
        {
            foreach (var stale in _pending.Values) _pool.Push(stale);
            _pending.Clear();
            while (_completed.Count > 0) _pool.Push(_completed.Dequeue());
            _newestComplete = -1;
            Generation++;
        }

        OscFrame Pending(int index)
        {
            if (index <= _newestComplete) return null; // late chunk of a frame already superseded
            OscFrame frame;
            if (_pending.TryGetValue(index, out frame)) return frame;
            if (_pending.Count >= MaxPending)
            {
                int oldest = int.MaxValue;
                foreach (var key in _pending.Keys) oldest = Math.Min(oldest, key);
                Forget(_pending[oldest]);
                FramesDropped++;
            }
            frame = _pool.Count > 0 ? _pool.Pop() : new OscFrame();
            frame.Reset(index, Generation);
            _pending.Add(index, frame);
            return frame;
        }

        void Forget(OscFrame frame)
        {
            _pending.Remove(frame.index);
            _pool.Push(frame);
        }

        void Finish(OscFrame frame)
        {
            if (!frame.Complete) return;
            _pending.Remove(frame.index);
            _completed.Enqueue(frame);
            if (_completed.Count > MaxCompleted)
            {
                FramesDropped++; // completed but never taken: the main thread is far slower than the stream
                _pool.Push(_completed.Dequeue());
            }
            _newestComplete = frame.index;
            FramesCompleted++;
            _stale.Clear();
            foreach (var key in _pending.Keys)
                if (key < frame.index) _stale.Add(key);
            foreach (var key in _stale)
            {
                Forget(_pending[key]);
                FramesDropped++; // a chunk of it never arrived
            }
        }
    }

    /// <summary>Receives gesturecast's raw OSC and poses the Animator's humanoid bones every frame.</summary>
    public sealed class GesturecastOscReceiver : MonoBehaviour
    {
        [Tooltip("UDP port gesturecast sends raw OSC to: gesturecast stream --osc HOST:PORT (default 9000)")]
        public int port = 9000;

        [Tooltip("The humanoid avatar to drive; the pose it has when this component starts is its rest (T-pose)")]
        public Animator animator;

        [Tooltip("Also bind every source joint whose name is a HumanBodyBones name (the procedural humanoid)")]
        public bool bindMatchingNames = true;

        [Tooltip("Source joint -> humanoid bone; these win over name matching. Defaults: the ZEGGS skeleton")]
        public List<JointBinding> bindings = ZeggsBindings();

        [Tooltip("Move the hips with the source's hips (relative to where both started)")]
        public bool applyHipsTranslation = true;

        [Tooltip("Metres of avatar per metre of source; 0 = avatar hips height / source hips height")]
        public float translationScale = 0f;

        [Tooltip("Interpolate between received poses (shown one frame late); off: show each pose as it arrives")]
        public bool interpolate = true;

        [Tooltip("The mesh whose blendshapes show the face (visemes, blink, gaze); none: the face is ignored")]
        public SkinnedMeshRenderer faceRenderer;

        [Tooltip("Face channel -> blendshape, value x weight (0..1 -> 0..100). Defaults: VRM 0.x preset names")]
        public List<ExpressionBinding> expressions = FaceMap.VrmDefaults();

        /// <summary>How far behind the newest frame the interpolated pose is shown (one frame at 30 fps).</summary>
        public const float InterpolationDelay = 1f / 30f;
        /// <summary>How long past the newest frame the motion is extrapolated before it holds.</summary>
        public const float MaxExtrapolation = 2f / 30f;
        const int HistoryLength = 4;
        const int MaxElements = 2048; // more arguments than fit in OscJack's 4096-byte receive buffer

        /// <summary>Complete frames taken for display (matching the skeleton description).</summary>
        public int FramesApplied { get; private set; }
        /// <summary>Times the bones were posed (every LateUpdate while interpolating).</summary>
        public int PosesShown { get; private set; }
        public int LastFrameIndex { get; private set; }
        public float LastFrameTime { get; private set; }
        /// <summary>The stream time of the pose applied last (behind LastFrameTime while interpolating).</summary>
        public double PlaybackTime { get; private set; }
        public int BonesBound { get { return _bones == null ? 0 : _bones.Length; } }
        public OscFrameAssembler Assembler { get { return _assembler; } }
        /// <summary>The newest face values received, and the map that applies them.</summary>
        public FaceValues Face { get { return _face; } }
        public FaceMap FaceMap { get { return _faceMap; } }
        /// <summary>The finger bones received, for GesturecastFingers.</summary>
        public FingerStream Fingers { get { return _fingers; } }

        readonly OscFrameAssembler _assembler = new OscFrameAssembler();
        readonly FaceValues _face = new FaceValues();
        readonly FaceMap _faceMap = new FaceMap();
        readonly FingerStream _fingers = new FingerStream();
        OscServer _server;
        float[] _scratch = new float[512];
        string[] _scratchNames = new string[128];
        int[] _scratchParents = new int[128];

        // rest pose, captured in Start: every humanoid bone's local rotation and rotation relative to the root
        readonly Dictionary<HumanBodyBones, Quaternion> _restLocal = new Dictionary<HumanBodyBones, Quaternion>();
        readonly Dictionary<HumanBodyBones, Quaternion> _restRoot = new Dictionary<HumanBodyBones, Quaternion>();
        bool _started;

        // the binding built from the skeleton description
        Transform[] _bones;
        int[] _joints;
        int[] _boundParent;   // index into _bones of the nearest bound ancestor, or -1
        Quaternion[] _boneRestLocal;
        Quaternion[] _boneRest;
        Quaternion[] _boneRestInverse;
        Quaternion[] _world = new Quaternion[0];
        int[] _parents = new int[0];
        string[] _names;
        int _skeletonVersion;
        int _hipsJoint = -1;
        Transform _hips;
        Vector3 _avatarHipsStart;
        Vector3 _sourceHipsStart;
        float _scale;
        bool _hipsStarted;

        // the last few complete frames of the current stream, oldest first, and the playback clock
        readonly OscFrame[] _history = new OscFrame[HistoryLength];
        int _historyCount;
        int _generation;
        bool _clockValid;
        double _clockOffset; // stream time minus local (unscaled) time, smoothed; double: hours of play
        float[] _poseRotations = new float[0];
        float[] _posePositions = new float[0];
        int _mismatchLoggedFor = -1;
        bool _rejectionLogged;

        /// <summary>The default bindings for the ZEGGS skeleton (merged chains name their last joint).</summary>
        public static List<JointBinding> ZeggsBindings()
        {
            return new List<JointBinding>
            {
                new JointBinding("Hips", HumanBodyBones.Hips),
                new JointBinding("Spine1", HumanBodyBones.Spine),
                new JointBinding("Spine2", HumanBodyBones.Chest),
                new JointBinding("Spine3", HumanBodyBones.UpperChest),
                new JointBinding("Neck1", HumanBodyBones.Neck),
                new JointBinding("Head", HumanBodyBones.Head),
                new JointBinding("LeftShoulder", HumanBodyBones.LeftShoulder),
                new JointBinding("LeftArm", HumanBodyBones.LeftUpperArm),
                new JointBinding("LeftForeArm", HumanBodyBones.LeftLowerArm),
                new JointBinding("LeftHand", HumanBodyBones.LeftHand),
                new JointBinding("RightShoulder", HumanBodyBones.RightShoulder),
                new JointBinding("RightArm", HumanBodyBones.RightUpperArm),
                new JointBinding("RightForeArm", HumanBodyBones.RightLowerArm),
                new JointBinding("RightHand", HumanBodyBones.RightHand),
                new JointBinding("LeftUpLeg", HumanBodyBones.LeftUpperLeg),
                new JointBinding("LeftLeg", HumanBodyBones.LeftLowerLeg),
                new JointBinding("LeftFoot", HumanBodyBones.LeftFoot),
                new JointBinding("LeftToeBase", HumanBodyBones.LeftToes),
                new JointBinding("RightUpLeg", HumanBodyBones.RightUpperLeg),
                new JointBinding("RightLeg", HumanBodyBones.RightLowerLeg),
                new JointBinding("RightFoot", HumanBodyBones.RightFoot),
                new JointBinding("RightToeBase", HumanBodyBones.RightToes),
            };
        }

        /// <summary>Right-handed (w, x, y, z) to Unity's left-handed quaternion under the X mirror.</summary>
        public static Quaternion ToUnityRotation(float w, float x, float y, float z)
        {
            return new Quaternion(x, -y, -z, w);
        }

        /// <summary>Right-handed position to Unity's left-handed one: mirror X.</summary>
        public static Vector3 ToUnityPosition(float x, float y, float z)
        {
            return new Vector3(-x, y, z);
        }

        /// <summary>
        /// Spherical interpolation of the w, x, y, z quaternions a[ia..ia+3] and b[ib..ib+3] into r[ir..ir+3]
        /// along the shorter arc; u outside 0..1 extrapolates along the same arc. The result is normalized (a zero
        /// quaternion counts as identity).
        /// </summary>
        public static void Slerp(float[] a, int ia, float[] b, int ib, float u, float[] r, int ir)
        {
            double aw = a[ia], ax = a[ia + 1], ay = a[ia + 2], az = a[ia + 3];
            double bw = b[ib], bx = b[ib + 1], by = b[ib + 2], bz = b[ib + 3];
            Normalize(ref aw, ref ax, ref ay, ref az);
            Normalize(ref bw, ref bx, ref by, ref bz);
            double dot = aw * bw + ax * bx + ay * by + az * bz;
            if (dot < 0) { bw = -bw; bx = -bx; by = -by; bz = -bz; dot = -dot; }
            double wa, wb;
            if (dot > 0.9995)
            {
                wa = 1 - u; // nearly equal: linear, then normalized
                wb = u;
            }
            else
            {
                double theta = Math.Acos(Math.Min(dot, 1.0)), sin = Math.Sin(theta);
                wa = Math.Sin((1 - u) * theta) / sin;
                wb = Math.Sin(u * theta) / sin;
            }
            double rw = wa * aw + wb * bw, rx = wa * ax + wb * bx, ry = wa * ay + wb * by, rz = wa * az + wb * bz;
            Normalize(ref rw, ref rx, ref ry, ref rz);
            r[ir] = (float)rw;
            r[ir + 1] = (float)rx;
            r[ir + 2] = (float)ry;
            r[ir + 3] = (float)rz;
        }

        static void Normalize(ref double w, ref double x, ref double y, ref double z)
        {
            double n = Math.Sqrt(w * w + x * x + y * y + z * z);
            if (n < 1e-9) { w = 1; x = y = z = 0; return; }
            w /= n; x /= n; y /= n; z /= n;
        }

        void Start()
        {
            if (animator == null) animator = GetComponent<Animator>();
            if (animator == null || !animator.isHuman)
            {
                Debug.LogError("GesturecastOscReceiver: needs a Humanoid Animator (Rig > Animation Type: Humanoid)");
                enabled = false;
                return;
            }
            var root = animator.transform;
            var inverseRoot = Quaternion.Inverse(root.rotation);
            foreach (HumanBodyBones bone in Enum.GetValues(typeof(HumanBodyBones)))
            {
                if (bone == HumanBodyBones.LastBone) continue;
                var t = animator.GetBoneTransform(bone);
                if (t == null) continue;
                _restLocal[bone] = t.localRotation;
                _restRoot[bone] = inverseRoot * t.rotation;
            }
            _hips = animator.GetBoneTransform(HumanBodyBones.Hips);
            if (_hips != null) _avatarHipsStart = root.InverseTransformPoint(_hips.position);
            _started = true;
        }

        void OnEnable()
        {
            try
            {
                _server = new OscServer(port);
            }
            catch (System.Net.Sockets.SocketException e)
            {
                Debug.LogError("GesturecastOscReceiver: cannot listen on UDP port " + port + ": " + e.Message);
                enabled = false;
                return;
            }
            var dispatcher = _server.MessageDispatcher;
            dispatcher.AddCallback("/gesturecast/frame", OnFrameMessage);
            dispatcher.AddCallback("/gesturecast/joints/rot", OnRotationsMessage);
            dispatcher.AddCallback("/gesturecast/joints/pos", OnPositionsMessage);
            dispatcher.AddCallback("/gesturecast/skeleton", OnSkeletonMessage);
            dispatcher.AddCallback("/gesturecast/face", OnFaceMessage);
            _fingers.Listen(dispatcher, _assembler);
        }

        void OnDisable()
        {
            if (_server != null) _server.Dispose();
            _server = null;
        }

        // ------------------------------------------------ receive thread (OscJack): copy, never touch Unity objects,
        // never throw (OscJack's receive loop ends on an exception: the stream would stop until the next Play)

        void OnFrameMessage(string address, OscDataHandle data)
        {
            try
            {
                if (data.GetElementCount() != 5)
                {
                    _assembler.Reject("/gesturecast/frame with " + data.GetElementCount() + " arguments (5 expected)");
                    return;
                }
                _assembler.AddHeader(data.GetElementAsInt(0), data.GetElementAsFloat(1), data.GetElementAsInt(2));
            }
            catch (Exception e)
            {
                _assembler.Reject(address + ": " + e.GetType().Name + ": " + e.Message);
            }
        }

        void OnRotationsMessage(string address, OscDataHandle data)
        {
            try
            {
                int count = ReadFloats(address, data, 4, 2f);
                if (count > 0)
                    _assembler.AddRotations(data.GetElementAsInt(0), data.GetElementAsFloat(1), data.GetElementAsInt(2),
                                            _scratch, count);
            }
            catch (Exception e)
            {
                _assembler.Reject(address + ": " + e.GetType().Name + ": " + e.Message);
            }
        }

        void OnPositionsMessage(string address, OscDataHandle data)
        {
            try
            {
                int count = ReadFloats(address, data, 3, 1e4f);
                if (count > 0)
                    _assembler.AddPositions(data.GetElementAsInt(0), data.GetElementAsFloat(1), data.GetElementAsInt(2),
                                            _scratch, count);
            }
            catch (Exception e)
            {
                _assembler.Reject(address + ": " + e.GetType().Name + ": " + e.Message);
            }
        }

        void OnSkeletonMessage(string address, OscDataHandle data)
        {
            try
            {
                int elements = data.GetElementCount();
                if (elements < 6 || elements > MaxElements || (elements - 4) % 2 != 0)
                {
                    _assembler.Reject("/gesturecast/skeleton with " + elements + " arguments");
                    return;
                }
                int count = (elements - 4) / 2;
                if (_scratchNames.Length < count)
                {
                    _scratchNames = new string[count];
                    _scratchParents = new int[count];
                }
                for (int k = 0; k < count; k++)
                {
                    _scratchNames[k] = data.GetElementAsString(4 + 2 * k);
                    _scratchParents[k] = data.GetElementAsInt(5 + 2 * k);
                }
                _assembler.AddSkeleton(data.GetElementAsInt(0), data.GetElementAsFloat(1), data.GetElementAsInt(2),
                                       data.GetElementAsInt(3), _scratchNames, _scratchParents, count);
            }
            catch (Exception e)
            {
                _assembler.Reject(address + ": " + e.GetType().Name + ": " + e.Message);
            }
        }

        void OnFaceMessage(string address, OscDataHandle data)
        {
            try
            {
                string rejection = _face.Read(data);
                if (rejection != null) _assembler.Reject(rejection);
            }
            catch (Exception e)
            {
                _assembler.Reject(address + ": " + e.GetType().Name + ": " + e.Message);
            }
        }

        /// <summary>
        /// Copy the float arguments after "i f i" into the scratch buffer; the item count, or 0 (and the message
        /// counted as rejected) when the count is not a multiple of `width` or a value is not finite or exceeds `bound`.
        /// </summary>
        int ReadFloats(string address, OscDataHandle data, int width, float bound)
        {
            int values = data.GetElementCount() - 3;
            if (values <= 0 || values > MaxElements || values % width != 0)
            {
                _assembler.Reject(address + " with " + (values + 3) + " arguments");
                return 0;
            }
            if (_scratch.Length < values) _scratch = new float[values];
            for (int v = 0; v < values; v++)
            {
                float f = data.GetElementAsFloat(3 + v);
                if (float.IsNaN(f) || f > bound || f < -bound) // also catches +-infinity
                {
                    _assembler.Reject(address + " with value " + f);
                    return 0;
                }
                _scratch[v] = f;
            }
            return values / width;
        }

        // ------------------------------------------------ main thread

        void LateUpdate()
        {
            if (!_rejectionLogged && _assembler.MessagesRejected > 0)
            {
                _rejectionLogged = true;
                Debug.LogWarning("GesturecastOscReceiver: ignoring malformed messages (counted in " +
                                 "Assembler.MessagesRejected); the first: " + _assembler.FirstRejection);
            }
            if (_started) _faceMap.Apply(_face, faceRenderer, expressions);
            if (_started) UpdateSkeleton();
            OscFrame frame;
            while (_assembler.TryTake(out frame))
            {
                LastFrameIndex = frame.index;
                LastFrameTime = frame.time;
                if (frame.generation != _generation) NewStream(frame);
                if (_historyCount == HistoryLength)
                {
                    _assembler.Recycle(_history[0]);
                    Array.Copy(_history, 1, _history, 0, HistoryLength - 1);
                    _historyCount--;
                }
                _history[_historyCount++] = frame;
                if (_bones != null && frame.jointCount == _parents.Length) FramesApplied++;
                double sample = frame.time - Time.unscaledTimeAsDouble;
                if (!_clockValid || Math.Abs(sample - _clockOffset) > 0.5f)
                {
                    _clockOffset = sample; // first frame, or the clock jumped (a stall): start over
                    _clockValid = true;
                }
                else
                {
                    _clockOffset += 0.1f * (sample - _clockOffset);
                }
            }
            if (_historyCount == 0 || _bones == null) return;
            var newest = _history[_historyCount - 1];
            if (newest.jointCount != _parents.Length)
            {
                if (_mismatchLoggedFor != _generation)
                {
                    _mismatchLoggedFor = _generation;
                    Debug.LogWarning("GesturecastOscReceiver: frames have " + newest.jointCount + " joints but the " +
                                     "skeleton description has " + _parents.Length + "; waiting for the new description " +
                                     "(sent every 30 frames)");
                }
                return;
            }
            if (!interpolate)
            {
                Apply(newest.rotations, newest.positions, newest.time); // every frame: after any Animator
                return;
            }
            Sample(Math.Max(PlaybackTime, Time.unscaledTimeAsDouble + _clockOffset - InterpolationDelay));
        }

        void NewStream(OscFrame first)
        {
            if (_generation != 0 || PosesShown > 0)
                Debug.Log("GesturecastOscReceiver: a new stream started (frame index " + first.index +
                          "); following it");
            _generation = first.generation;
            for (int h = 0; h < _historyCount; h++) _assembler.Recycle(_history[h]);
            _historyCount = 0;
            _clockValid = false;
            _hipsStarted = false;
            PlaybackTime = double.NegativeInfinity;
        }

        /// <summary>Show the pose at stream time `t`: interpolated, briefly extrapolated, or held.</summary>
        void Sample(double t)
        {
            int joints = _parents.Length;
            if (_poseRotations.Length < joints * 4)
            {
                _poseRotations = new float[joints * 4];
                _posePositions = new float[joints * 3];
            }
            var newest = _history[_historyCount - 1];
            OscFrame a = null, b = null;
            for (int h = _historyCount - 1; h >= 1; h--)
            {
                if (_history[h - 1].time <= t && _history[h - 1].jointCount == joints && _history[h].jointCount == joints)
                {
                    a = _history[h - 1];
                    b = _history[h];
                    break;
                }
            }
            if (a == null || b.time - a.time <= 0f || b.time - a.time > 0.25f)
            {
                // before the oldest frame (the start of a stream), or a gap in time: no motion to interpolate
                var hold = a == null ? (_history[0].jointCount == joints ? _history[0] : newest) : (t < b.time ? a : b);
                Apply(hold.rotations, hold.positions, t);
                return;
            }
            double limit = newest.time + MaxExtrapolation;
            float u = (float)((Math.Min(t, limit) - a.time) / (b.time - a.time));
            for (int j = 0; j < joints; j++) Slerp(a.rotations, 4 * j, b.rotations, 4 * j, u, _poseRotations, 4 * j);
            for (int v = 0; v < joints * 3; v++)
                _posePositions[v] = a.positions[v] + (b.positions[v] - a.positions[v]) * u;
            Apply(_poseRotations, _posePositions, t);
        }

        /// <summary>Bind the stream's joint names when a new (or changed) skeleton description has arrived.</summary>
        void UpdateSkeleton()
        {
            string[] names;
            int[] parents;
            int version;
            if (animator == null || !_assembler.TryGetSkeleton(out names, out parents, out version)) return;
            if (version == _skeletonVersion) return;
            var previous = _names;
            _skeletonVersion = version;
            BuildMap(names, parents);
            if (previous == null)
            {
                Debug.Log("GesturecastOscReceiver: " + _bones.Length + " bones bound to " + names.Length + " joints");
            }
            else
            {
                var added = new List<string>();
                var removed = new List<string>();
                foreach (var n in names) if (Array.IndexOf(previous, n) < 0) added.Add(n);
                foreach (var n in previous) if (Array.IndexOf(names, n) < 0) removed.Add(n);
                Debug.Log("GesturecastOscReceiver: the skeleton changed from " + previous.Length + " to " + names.Length +
                          " joints (new: " + Listed(added) + "; gone: " + Listed(removed) + "); now " + _bones.Length +
                          " bones bound");
            }
            if (_bones.Length == 0)
                Debug.LogWarning("GesturecastOscReceiver: no joint of this skeleton is bound to a humanoid bone: " +
                                 "add its joint names to Bindings");
        }

        static string Listed(List<string> names)
        {
            if (names.Count == 0) return "none";
            var shown = names.Count <= 6 ? names : names.GetRange(0, 6);
            return string.Join(", ", shown.ToArray()) + (names.Count > 6 ? " and " + (names.Count - 6) + " more" : "");
        }

        /// <summary>Match bindings against the stream's joint names.</summary>
        void BuildMap(string[] names, int[] parents)
        {
            var jointOf = new Dictionary<HumanBodyBones, int>();
            if (bindMatchingNames)
            {
                for (int j = 0; j < names.Length; j++)
                {
                    if (names[j] == "LastBone" || !Enum.IsDefined(typeof(HumanBodyBones), names[j])) continue;
                    jointOf[(HumanBodyBones)Enum.Parse(typeof(HumanBodyBones), names[j])] = j;
                }
            }
            foreach (var binding in bindings)
            {
                int j = Array.IndexOf(names, binding.joint);
                if (j >= 0) jointOf[binding.bone] = j;
            }
            var order = new List<HumanBodyBones>();
            foreach (var pair in jointOf)
                if (_restLocal.ContainsKey(pair.Key)) order.Add(pair.Key);
            int n = order.Count;
            _bones = new Transform[n];
            _joints = new int[n];
            _boundParent = new int[n];
            _boneRestLocal = new Quaternion[n];
            _boneRest = new Quaternion[n];
            _boneRestInverse = new Quaternion[n];
            for (int i = 0; i < n; i++)
            {
                _bones[i] = animator.GetBoneTransform(order[i]);
                _joints[i] = jointOf[order[i]];
                _boneRestLocal[i] = _restLocal[order[i]];
                _boneRest[i] = _restRoot[order[i]];
                _boneRestInverse[i] = Quaternion.Inverse(_boneRest[i]);
            }
            for (int i = 0; i < n; i++)
            {
                _boundParent[i] = -1;
                for (var p = _bones[i].parent; p != null && _boundParent[i] < 0; p = p.parent)
                    _boundParent[i] = Array.IndexOf(_bones, p);
            }
            _names = names;
            _parents = parents;
            _world = new Quaternion[parents.Length];
            _hipsJoint = jointOf.ContainsKey(HumanBodyBones.Hips) ? jointOf[HumanBodyBones.Hips] : -1;
            _hipsStarted = false;
        }

        /// <summary>
        /// Pose the avatar: each bound bone's rest local rotation turned by its joint's source rotation relative to
        /// the nearest bound ancestor's joint, expressed in the bone's rest axes (identity everywhere = the rest pose).
        /// </summary>
        void Apply(float[] r, float[] positions, double time)
        {
            for (int j = 0; j < _parents.Length; j++)
            {
                var local = ToUnityRotation(r[4 * j], r[4 * j + 1], r[4 * j + 2], r[4 * j + 3]);
                _world[j] = _parents[j] < 0 ? local : _world[_parents[j]] * local;
            }
            for (int i = 0; i < _bones.Length; i++)
            {
                var world = _world[_joints[i]];
                var relative = _boundParent[i] < 0 ? world : Quaternion.Inverse(_world[_joints[_boundParent[i]]]) * world;
                _bones[i].localRotation = _boneRestLocal[i] * (_boneRestInverse[i] * relative * _boneRest[i]);
            }
            if (applyHipsTranslation && _hips != null && _hipsJoint >= 0) MoveHips(positions, animator.transform);
            PlaybackTime = time;
            PosesShown++;
        }

        void MoveHips(float[] p, Transform root)
        {
            var hips = ToUnityPosition(p[3 * _hipsJoint], p[3 * _hipsJoint + 1], p[3 * _hipsJoint + 2]);
            if (!_hipsStarted)
            {
                _sourceHipsStart = hips;
                _scale = translationScale > 0f ? translationScale
                       : (hips.y > 0.01f ? _avatarHipsStart.y / hips.y : 1f);
                _hipsStarted = true;
            }
            _hips.position = root.TransformPoint(_avatarHipsStart + (hips - _sourceHipsStart) * _scale);
        }
    }
}
