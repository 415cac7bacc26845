// GesturecastOscReceiver: drives a Unity Humanoid avatar from gesturecast's raw OSC stream.
//
// Needs OscJack (keijiro, UPM package "jp.keijiro.osc-jack"); setup steps are in README.md beside this file.
// The address space is docs/osc-address-space.md: every datagram is one message whose first arguments are
// the frame index (i) and the stream time (f); a frame is /gesturecast/frame, /gesturecast/root and the
// chunks of /gesturecast/joints/rot and /gesturecast/joints/pos, and the joint names come in
// /gesturecast/skeleton every 30 frames. Frames are reassembled by index on OscJack's receive thread; the
// newest complete frame is applied in LateUpdate (after any Animator), older unfinished frames are dropped.
//
// Retargeting: gesturecast's shipped skeletons (ZEGGS, the procedural humanoid) have a T-pose rest (all local
// rotations zero, facing +Z), so a source joint's world rotation is its rotation away from the T-pose. Each
// bound avatar bone gets that same world rotation applied to its own T-pose rotation, captured when the
// component starts (the avatar must be in T-pose then; VRM models and most humanoid rigs are). Right-handed
// source values become Unity's left-handed ones by mirroring X (docs/osc-address-space.md): position (-x, y, z),
// quaternion (w, x, y, z) -> Quaternion(x, -y, -z, w).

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
        public int rotationsReceived;
        public int positionsReceived;
        public float[] rotations = new float[0];
        public float[] positions = new float[0];

        public bool Complete
        {
            get { return jointCount >= 0 && rotationsReceived == jointCount && positionsReceived == jointCount; }
        }

        public void Reset(int frameIndex)
        {
            index = frameIndex;
            time = 0f;
            jointCount = -1;
            rotationsReceived = 0;
            positionsReceived = 0;
        }

        public void Reserve(int joints)
        {
            if (rotations.Length < joints * 4) Array.Resize(ref rotations, joints * 4);
            if (positions.Length < joints * 3) Array.Resize(ref positions, joints * 3);
        }
    }

    /// <summary>
    /// Thread-safe reassembly of chunked frames by index, and the skeleton's names and parents.
    /// The receive thread calls the Add... methods; the main thread takes the newest complete frame.
    /// </summary>
    public sealed class OscFrameAssembler
    {
        const int RestartBackwards = 300; // an index this far behind the newest means the sender restarted

        readonly object _lock = new object();
        readonly Dictionary<int, OscFrame> _pending = new Dictionary<int, OscFrame>();
        readonly Stack<OscFrame> _pool = new Stack<OscFrame>();
        readonly List<int> _stale = new List<int>();
        OscFrame _latest;
        int _newestComplete = -1;
        string[] _names = new string[0];
        int[] _parents = new int[0];
        bool _skeletonComplete;

        public int FramesCompleted { get; private set; }
        public int FramesDropped { get; private set; }

        public void AddHeader(int index, float time, int jointCount)
        {
            if (jointCount < 0) return;
            lock (_lock)
            {
                var frame = Pending(index);
                if (frame == null) return;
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
            if (first < 0 || count <= 0) return;
            lock (_lock)
            {
                var frame = Pending(index);
                if (frame == null) return;
                frame.time = time;
                frame.Reserve(first + count);
                var target = width == 4 ? frame.rotations : frame.positions;
                Array.Copy(values, 0, target, first * width, count * width);
                if (width == 4) frame.rotationsReceived += count;
                else frame.positionsReceived += count;
                Finish(frame);
            }
        }

        public void AddSkeleton(int jointCount, int first, string[] names, int[] parents, int count)
        {
            if (jointCount <= 0 || first < 0 || first + count > jointCount) return;
            lock (_lock)
            {
                if (_names.Length != jointCount)
                {
                    _names = new string[jointCount];
                    _parents = new int[jointCount];
                    _skeletonComplete = false;
                }
                Array.Copy(names, 0, _names, first, count);
                Array.Copy(parents, 0, _parents, first, count);
                _skeletonComplete = Array.TrueForAll(_names, n => n != null);
            }
        }

        /// <summary>The joint names and parent indices once every skeleton chunk has arrived.</summary>
        public bool TryGetSkeleton(out string[] names, out int[] parents)
        {
            lock (_lock)
            {
                names = _skeletonComplete ? (string[])_names.Clone() : null;
                parents = _skeletonComplete ? (int[])_parents.Clone() : null;
                return _skeletonComplete;
            }
        }

        /// <summary>The newest complete frame not taken yet; hand it back with Recycle when done.</summary>
        public bool TryTakeLatest(out OscFrame frame)
        {
            lock (_lock)
            {
                frame = _latest;
                _latest = null;
                return frame != null;
            }
        }

        public void Recycle(OscFrame frame)
        {
            lock (_lock) _pool.Push(frame);
        }

        OscFrame Pending(int index)
        {
            if (index < _newestComplete - RestartBackwards)
            {
                foreach (var stale in _pending.Values) _pool.Push(stale);
                _pending.Clear();
                _newestComplete = -1;
            }
            if (index <= _newestComplete) return null; // late chunk of a frame already superseded
            OscFrame frame;
            if (!_pending.TryGetValue(index, out frame))
            {
                frame = _pool.Count > 0 ? _pool.Pop() : new OscFrame();
                frame.Reset(index);
                _pending.Add(index, frame);
            }
            return frame;
        }

        void Finish(OscFrame frame)
        {
            if (!frame.Complete) return;
            _pending.Remove(frame.index);
            if (_latest != null)
            {
                FramesDropped++; // completed but never taken: the main thread was slower than the stream
                _pool.Push(_latest);
            }
            _latest = frame;
            _newestComplete = frame.index;
            FramesCompleted++;
            _stale.Clear();
            foreach (var key in _pending.Keys)
                if (key < frame.index) _stale.Add(key);
            foreach (var key in _stale)
            {
                _pool.Push(_pending[key]);
                _pending.Remove(key);
                FramesDropped++; // a chunk of it never arrived
            }
        }
    }

    /// <summary>Receives gesturecast's raw OSC and poses the Animator's humanoid bones every frame.</summary>
    public sealed class GesturecastOscReceiver : MonoBehaviour
    {
        [Tooltip("UDP port gesturecast sends raw OSC to: gesturecast stream --osc HOST:PORT (default 9000)")]
        public int port = 9000;

        [Tooltip("The humanoid avatar to drive (in T-pose when this component starts)")]
        public Animator animator;

        [Tooltip("Also bind every source joint whose name is a HumanBodyBones name (the procedural humanoid)")]
        public bool bindMatchingNames = true;

        [Tooltip("Source joint -> humanoid bone; these win over name matching. Defaults: the ZEGGS skeleton")]
        public List<JointBinding> bindings = ZeggsBindings();

        [Tooltip("Move the hips with the source's hips (relative to where both started)")]
        public bool applyHipsTranslation = true;

        [Tooltip("Metres of avatar per metre of source; 0 = avatar hips height / source hips height")]
        public float translationScale = 0f;

        public int FramesApplied { get; private set; }
        public int LastFrameIndex { get; private set; }
        public float LastFrameTime { get; private set; }
        public OscFrameAssembler Assembler { get { return _assembler; } }

        readonly OscFrameAssembler _assembler = new OscFrameAssembler();
        OscServer _server;
        float[] _scratch = new float[512];
        string[] _scratchNames = new string[128];
        int[] _scratchParents = new int[128];

        Transform[] _bones;
        int[] _joints;
        Quaternion[] _tpose;
        Quaternion[] _world = new Quaternion[0];
        int[] _parents;
        int _hipsJoint = -1;
        Transform _hips;
        Vector3 _avatarHipsStart;
        Vector3 _sourceHipsStart;
        float _scale;
        bool _hipsStarted;
        bool _mapped;
        readonly Dictionary<HumanBodyBones, Quaternion> _tposeByBone = new Dictionary<HumanBodyBones, Quaternion>();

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
                if (t != null) _tposeByBone[bone] = inverseRoot * t.rotation;
            }
            _hips = animator.GetBoneTransform(HumanBodyBones.Hips);
            if (_hips != null) _avatarHipsStart = root.InverseTransformPoint(_hips.position);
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
        }

        void OnDisable()
        {
            if (_server != null) _server.Dispose();
            _server = null;
        }

        // ------------------------------------------------ receive thread (OscJack): copy, never touch Unity objects

        void OnFrameMessage(string address, OscDataHandle data)
        {
            if (data.GetElementCount() != 5) return;
            _assembler.AddHeader(data.GetElementAsInt(0), data.GetElementAsFloat(1), data.GetElementAsInt(2));
        }

        void OnRotationsMessage(string address, OscDataHandle data)
        {
            int count = ReadFloats(data, 4);
            if (count > 0)
                _assembler.AddRotations(data.GetElementAsInt(0), data.GetElementAsFloat(1), data.GetElementAsInt(2),
                                        _scratch, count);
        }

        void OnPositionsMessage(string address, OscDataHandle data)
        {
            int count = ReadFloats(data, 3);
            if (count > 0)
                _assembler.AddPositions(data.GetElementAsInt(0), data.GetElementAsFloat(1), data.GetElementAsInt(2),
                                        _scratch, count);
        }

        void OnSkeletonMessage(string address, OscDataHandle data)
        {
            int elements = data.GetElementCount();
            if (elements < 4 || (elements - 4) % 2 != 0) return;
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
            _assembler.AddSkeleton(data.GetElementAsInt(2), data.GetElementAsInt(3), _scratchNames, _scratchParents,
                                   count);
        }

        /// <summary>Copy the float arguments after "i f i" into the scratch buffer; the item count, or 0 if malformed.</summary>
        int ReadFloats(OscDataHandle data, int width)
        {
            int values = data.GetElementCount() - 3;
            if (values <= 0 || values % width != 0) return 0;
            if (_scratch.Length < values) _scratch = new float[values];
            for (int v = 0; v < values; v++) _scratch[v] = data.GetElementAsFloat(3 + v);
            return values / width;
        }

        // ------------------------------------------------ main thread

        void LateUpdate()
        {
            OscFrame frame;
            if (!_assembler.TryTakeLatest(out frame)) return;
            if (!_mapped) BuildMap();
            if (_mapped && frame.jointCount == _parents.Length) Apply(frame);
            LastFrameIndex = frame.index;
            LastFrameTime = frame.time;
            _assembler.Recycle(frame);
        }

        /// <summary>Match bindings against the stream's joint names once the skeleton has arrived.</summary>
        void BuildMap()
        {
            string[] names;
            int[] parents;
            if (animator == null || !_assembler.TryGetSkeleton(out names, out parents)) return;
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
                if (_tposeByBone.ContainsKey(pair.Key)) order.Add(pair.Key);
            // parents before children, so setting a bone's world rotation never moves one already set
            order.Sort((a, b) => Depth(animator.GetBoneTransform(a)).CompareTo(Depth(animator.GetBoneTransform(b))));
            _bones = new Transform[order.Count];
            _joints = new int[order.Count];
            _tpose = new Quaternion[order.Count];
            for (int i = 0; i < order.Count; i++)
            {
                _bones[i] = animator.GetBoneTransform(order[i]);
                _joints[i] = jointOf[order[i]];
                _tpose[i] = _tposeByBone[order[i]];
            }
            _parents = parents;
            _world = new Quaternion[parents.Length];
            _hipsJoint = jointOf.ContainsKey(HumanBodyBones.Hips) ? jointOf[HumanBodyBones.Hips] : -1;
            _mapped = true;
            Debug.Log("GesturecastOscReceiver: " + order.Count + " bones bound to " + names.Length + " joints");
        }

        static int Depth(Transform t)
        {
            int depth = 0;
            for (var p = t.parent; p != null; p = p.parent) depth++;
            return depth;
        }

        /// <summary>Pose the avatar: each bone's T-pose rotation turned by its source joint's world rotation.</summary>
        void Apply(OscFrame frame)
        {
            var r = frame.rotations;
            for (int j = 0; j < _parents.Length; j++)
            {
                var local = ToUnityRotation(r[4 * j], r[4 * j + 1], r[4 * j + 2], r[4 * j + 3]);
                _world[j] = _parents[j] < 0 ? local : _world[_parents[j]] * local;
            }
            var root = animator.transform;
            for (int i = 0; i < _bones.Length; i++)
                _bones[i].rotation = root.rotation * _world[_joints[i]] * _tpose[i];
            if (applyHipsTranslation && _hips != null && _hipsJoint >= 0) MoveHips(frame, root);
            FramesApplied++;
        }

        void MoveHips(OscFrame frame, Transform root)
        {
            var p = frame.positions;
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
