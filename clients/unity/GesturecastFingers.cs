// GesturecastFingers: the finger bones of GesturecastOscReceiver's stream on its Humanoid avatar (add this
// component beside the receiver; copy this file into Assets/ with GesturecastOscReceiver.cs and GesturecastFace.cs).
//
// /gesturecast/skeleton/fingers (with the skeleton, every 30 frames) names the finger bones with Unity
// HumanBodyBones names; /gesturecast/fingers carries, per frame, the index (i), the time (f), the first bone k (i)
// and the local rotations (w, x, y, z, right-handed like the rest of the stream) of bones k, k+1, ... Identity is
// the T-pose with the fingers along the sideways axis and the palms down, in axes aligned with the avatar's root;
// each proximal bone is relative to its hand, each other bone to the previous one of its finger. FingerStream
// reassembles them on OscJack's receive thread (the receiver's server hands it the messages), bounding every field
// (it rejects, never throws) and following a restarted stream when the receiver's assembler does. In LateUpdate,
// after the receiver's, GesturecastFingers shows the fingers at the receiver's playback time, interpolated like the
// body, so both move in step.
//
// Retargeting, relative to the avatar's rest: Start stores each finger bone's rest local rotation, its rest rotation
// relative to the avatar's root and its rest direction (towards the next bone of its finger). A streamed rotation q,
// mirrored into Unity's axes as the body's are (GesturecastOscReceiver.ToUnityRotation), is carried from the T-pose
// finger's direction to the rest direction (the shortest turn) and into the bone's rest axes:
// bone.localRotation = restLocal * (C * q * C^-1), C = restInRoot^-1 * FromToRotation(T-pose direction, rest direction).
// So the streamed T-pose shows the avatar's rest, and a finger bends about the axis across it however the rig's bone
// axes are set and its rest fingers point. Finger bones the avatar lacks are skipped.

using System;
using System.Collections.Generic;
using OscJack;
using UnityEngine;

namespace Gesturecast
{
    /// <summary>The finger rotations of one frame (w, x, y, z per bone, in the order of the finger names).</summary>
    public sealed class FingerFrame
    {
        public int index;
        public float time;
        public int generation; // the receiver's stream (OscFrameAssembler.Generation) it belongs to
        public int count;      // bones of the finger description it was assembled for
        public readonly float[] rotations = new float[4 * FingerStream.MaxBones];
        internal readonly bool[] seen = new bool[FingerStream.MaxBones];
        internal int received;
    }

    /// <summary>
    /// The finger names and rotations as received: the receive thread's callbacks bound every field and reject (counted
    /// in the receiver's Assembler), never throw; the main thread takes the complete frames in order.
    /// </summary>
    public sealed class FingerStream
    {
        /// <summary>The most finger bones a stream may have (gesturecast sends all 30 humanoid ones).</summary>
        public const int MaxBones = 30;
        const int MaxPending = 4;   // frames being assembled at once (normally one message each)
        const int MaxCompleted = 8; // complete frames waiting for the main thread
        const float MinNorm2 = 0.81f, MaxNorm2 = 1.21f; // squared length of a rotation: 0.9..1.1

        static readonly Dictionary<string, HumanBodyBones> FingerNames = new Dictionary<string, HumanBodyBones>();

        readonly object _lock = new object();
        readonly List<FingerFrame> _pending = new List<FingerFrame>();
        readonly Queue<FingerFrame> _completed = new Queue<FingerFrame>();
        readonly Stack<FingerFrame> _pool = new Stack<FingerFrame>();
        readonly float[] _scratch = new float[4 * MaxBones];
        readonly HumanBodyBones[] _scratchBones = new HumanBodyBones[MaxBones];
        readonly HumanBodyBones[] _buildBones = new HumanBodyBones[MaxBones];
        readonly bool[] _buildSeen = new bool[MaxBones];
        OscFrameAssembler _assembler;
        int _generation;
        int _newestComplete = -1;
        HumanBodyBones[] _bones = new HumanBodyBones[0];
        int _bonesVersion;
        int _buildIndex = -1;
        int _buildCount;
        int _buildReceived;

        static FingerStream()
        {
            for (var bone = HumanBodyBones.LeftThumbProximal; bone <= HumanBodyBones.RightLittleDistal; bone++)
                FingerNames[bone.ToString()] = bone;
        }

        /// <summary>Receive the finger messages of `dispatcher`; rejections are counted in `assembler`, whose new
        /// streams this one follows.</summary>
        public void Listen(OscMessageDispatcher dispatcher, OscFrameAssembler assembler)
        {
            _assembler = assembler;
            Func<OscDataHandle, string> rotations = ReadRotations, names = ReadNames;  // made once: no allocation per message
            dispatcher.AddCallback("/gesturecast/fingers", (address, data) => Read(address, data, rotations));
            dispatcher.AddCallback("/gesturecast/skeleton/fingers", (address, data) => Read(address, data, names));
        }

        /// <summary>The bones of the newest complete finger description and its version (0: none yet).</summary>
        public bool TryGetBones(out HumanBodyBones[] bones, out int version)
        {
            lock (_lock)
            {
                version = _bonesVersion;
                bones = (HumanBodyBones[])_bones.Clone();
                return version > 0;
            }
        }

        /// <summary>The oldest complete frame not taken yet; hand it back with Recycle when done.</summary>
        public bool TryTake(out FingerFrame frame)
        {
            lock (_lock)
            {
                frame = _completed.Count > 0 ? _completed.Dequeue() : null;
                return frame != null;
            }
        }

        public void Recycle(FingerFrame frame)
        {
            lock (_lock) _pool.Push(frame);
        }

        // ------------------------------------------------ receive thread

        // Runs one message's reader; a rejection or anything it throws is counted, never thrown out of the callback.
        void Read(string address, OscDataHandle data, Func<OscDataHandle, string> reader)
        {
            try
            {
                string rejection = reader(data);
                if (rejection != null) _assembler.Reject(rejection);
            }
            catch (Exception e)
            {
                _assembler.Reject(address + ": " + e.GetType().Name + ": " + e.Message);
            }
        }

        string ReadRotations(OscDataHandle data)
        {
            int elements = data.GetElementCount();
            int count = (elements - 3) / 4;
            if (elements < 7 || (elements - 3) % 4 != 0 || count > MaxBones)
                return "/gesturecast/fingers with " + elements + " arguments (3 + 4 per bone, at most " + MaxBones + ")";
            int index = data.GetElementAsInt(0);
            float time = data.GetElementAsFloat(1);
            int first = data.GetElementAsInt(2);
            if (index < 0 || float.IsNaN(time) || float.IsInfinity(time))
                return "/gesturecast/fingers with frame index " + index + " and time " + time;
            if (first < 0 || first > MaxBones - count)
                return "/gesturecast/fingers for bones " + first + " + " + count + " (at most " + MaxBones + ")";
            for (int k = 0; k < count; k++)
            {
                float norm2 = 0f;
                for (int c = 0; c < 4; c++)
                {
                    float v = data.GetElementAsFloat(3 + 4 * k + c);
                    _scratch[4 * k + c] = v;
                    norm2 += v * v;
                }
                if (!(norm2 >= MinNorm2 && norm2 <= MaxNorm2)) // also NaN and infinities
                    return "/gesturecast/fingers with a rotation of squared length " + norm2 + " (unit expected)";
                float scale = 1f / (float)Math.Sqrt(norm2); // kept normalized: Unity expects unit rotations
                for (int c = 0; c < 4; c++) _scratch[4 * k + c] *= scale;
            }
            lock (_lock)
            {
                Follow();
                if (_bones.Length == 0) return null; // no description yet: nothing to apply them to
                if (first + count > _bones.Length)
                    return "/gesturecast/fingers for bones " + first + " + " + count + " of " + _bones.Length;
                if (index <= _newestComplete) return null; // a late or duplicated chunk
                var frame = Pending(index);
                frame.time = time;
                Array.Copy(_scratch, 0, frame.rotations, 4 * first, 4 * count);
                for (int b = first; b < first + count; b++)
                {
                    if (frame.seen[b]) continue;
                    frame.seen[b] = true;
                    frame.received++;
                }
                if (frame.received == frame.count) Finish(frame);
            }
            return null;
        }

        /// <summary>Keep a chunk of the finger description (`i f i i` + `s` x n); null, or why it was rejected.</summary>
        string ReadNames(OscDataHandle data)
        {
            int elements = data.GetElementCount();
            int count = elements - 4;
            if (count < 1 || count > MaxBones)
                return "/gesturecast/skeleton/fingers with " + elements + " arguments (4 + 1 per bone, at most " +
                       MaxBones + ")";
            int index = data.GetElementAsInt(0);
            float time = data.GetElementAsFloat(1);
            int total = data.GetElementAsInt(2);
            int first = data.GetElementAsInt(3);
            if (index < 0 || float.IsNaN(time) || float.IsInfinity(time))
                return "/gesturecast/skeleton/fingers with frame index " + index + " and time " + time;
            if (total < 1 || total > MaxBones || first < 0 || first > total - count)
                return "/gesturecast/skeleton/fingers for bones " + first + " + " + count + " of " + total;
            for (int k = 0; k < count; k++)
            {
                string name = data.GetElementAsString(4 + k) ?? "";
                if (!FingerNames.TryGetValue(name, out _scratchBones[k]))
                    return "/gesturecast/skeleton/fingers naming \"" + (name.Length > 64 ? name.Substring(0, 64) : name) +
                           "\" (not a HumanBodyBones finger bone)";
            }
            lock (_lock)
            {
                Follow();
                if (index != _buildIndex || total != _buildCount)
                {
                    _buildIndex = index;
                    _buildCount = total;
                    _buildReceived = 0;
                    Array.Clear(_buildSeen, 0, MaxBones);
                }
                for (int k = 0; k < count; k++)
                {
                    if (!_buildSeen[first + k]) _buildReceived++;
                    _buildSeen[first + k] = true;
                    _buildBones[first + k] = _scratchBones[k];
                }
                return _buildReceived == total ? FinishNames() : null;
            }
        }

        string FinishNames()
        {
            int count = _buildCount;
            _buildIndex = -1;
            _buildCount = 0;
            for (int b = 1; b < count; b++)
            {
                int twin = Array.IndexOf(_buildBones, _buildBones[b], 0, b);
                if (twin >= 0) return "a finger description naming " + _buildBones[b] + " twice";
            }
            bool same = _bones.Length == count;
            for (int b = 0; same && b < count; b++) same = _bones[b] == _buildBones[b];
            if (same) return null; // the description every 30 frames, unchanged
            _bones = new HumanBodyBones[count];
            Array.Copy(_buildBones, _bones, count);
            _bonesVersion++;
            return null;
        }

        /// <summary>When the receiver's assembler has seen a new stream start, drop the old one's frames.</summary>
        void Follow()
        {
            if (_assembler.Generation == _generation) return;
            _generation = _assembler.Generation;
            foreach (var frame in _pending) _pool.Push(frame);
            _pending.Clear();
            while (_completed.Count > 0) _pool.Push(_completed.Dequeue());
            _newestComplete = -1;
        }

        FingerFrame Pending(int index)
        {
            foreach (var pending in _pending)
                if (pending.index == index) return pending;
            if (_pending.Count >= MaxPending) // chunks are being lost: give up the oldest frame
            {
                var oldest = _pending[0];
                foreach (var pending in _pending) if (pending.index < oldest.index) oldest = pending;
                _pending.Remove(oldest);
                _pool.Push(oldest);
            }
            var frame = _pool.Count > 0 ? _pool.Pop() : new FingerFrame();
            frame.index = index;
            frame.generation = _generation;
            frame.count = _bones.Length;
            frame.received = 0;
            Array.Clear(frame.seen, 0, MaxBones);
            _pending.Add(frame);
            return frame;
        }

        void Finish(FingerFrame frame)
        {
            _pending.Remove(frame);
            _completed.Enqueue(frame);
            if (_completed.Count > MaxCompleted) _pool.Push(_completed.Dequeue()); // the main thread fell behind
            _newestComplete = frame.index;
            for (int p = _pending.Count - 1; p >= 0; p--) // older frames still missing a chunk never will get it
            {
                if (_pending[p].index >= frame.index) continue;
                _pool.Push(_pending[p]);
                _pending.RemoveAt(p);
            }
        }
    }

    /// <summary>Poses the receiver's avatar's finger bones from the stream, in step with its body.</summary>
    [DefaultExecutionOrder(100)] // after GesturecastOscReceiver: it has set this display frame's playback time
    public sealed class GesturecastFingers : MonoBehaviour
    {
        [Tooltip("The receiver whose stream and Animator the fingers use; none: the one on this GameObject")]
        public GesturecastOscReceiver receiver;

        /// <summary>Finger bones of the stream's description that the avatar has.</summary>
        public int BonesBound { get; private set; }
        /// <summary>Complete finger frames taken for display.</summary>
        public int FramesTaken { get; private set; }

        const int Bones = FingerStream.MaxBones; // the avatar's finger bones, LeftThumbProximal .. RightLittleDistal
        const int HistoryLength = 4;

        // the avatar's rest, captured in Start, per finger bone (null transform: the avatar lacks it)
        readonly Transform[] _transforms = new Transform[Bones];
        readonly Quaternion[] _restLocal = new Quaternion[Bones];
        readonly Quaternion[] _axes = new Quaternion[Bones]; // C of the header, and its inverse
        readonly Quaternion[] _axesInverse = new Quaternion[Bones];
        FingerStream _stream;
        bool _started;

        // the binding of the newest description: the avatar's finger bone of each streamed bone, or -1
        int[] _slots;
        int _bonesVersion;

        // the last few complete frames of the current stream, oldest first
        readonly FingerFrame[] _history = new FingerFrame[HistoryLength];
        int _historyCount;
        int _generation = -1;
        readonly float[] _pose = new float[4 * Bones];

        void Start()
        {
            if (receiver == null) receiver = GetComponent<GesturecastOscReceiver>();
            var animator = receiver == null ? null
                         : receiver.animator != null ? receiver.animator : receiver.GetComponent<Animator>();
            if (animator == null || !animator.isHuman)
            {
                Debug.LogError("GesturecastFingers: needs a GesturecastOscReceiver with a Humanoid Animator");
                enabled = false;
                return;
            }
            _stream = receiver.Fingers;
            for (int f = 0; f < Bones; f++)
                _transforms[f] = animator.GetBoneTransform(HumanBodyBones.LeftThumbProximal + f);
            var inverseRoot = Quaternion.Inverse(animator.transform.rotation);
            for (int f = 0; f < Bones; f++)
            {
                var t = _transforms[f];
                if (t == null) continue;
                var direction = inverseRoot * RestDirection(f);
                var swing = direction.magnitude > 1e-6f ? Quaternion.FromToRotation(TPoseDirection(f), direction)
                                                        : Quaternion.identity;
                _restLocal[f] = t.localRotation;
                _axes[f] = Quaternion.Inverse(inverseRoot * t.rotation) * swing;
                _axesInverse[f] = Quaternion.Inverse(_axes[f]);
            }
            _started = true;
        }

        /// <summary>The finger's direction in the T-pose (Unity axes): along the sideways axis, outwards; the thumb
        /// halfway between it and forward.</summary>
        static Vector3 TPoseDirection(int f)
        {
            float outwards = f < Bones / 2 ? -1f : 1f; // Unity: the avatar's left is -X
            return f % (Bones / 2) < 3 ? new Vector3(outwards, 0f, 1f) : new Vector3(outwards, 0f, 0f);
        }

        /// <summary>Bone f at rest, towards the next bone of its finger the avatar has (the last: from the previous
        /// one); zero when it has no other.</summary>
        Vector3 RestDirection(int f)
        {
            int start = f - f % 3;
            for (int n = f + 1; n < start + 3; n++)
                if (_transforms[n] != null) return _transforms[n].position - _transforms[f].position;
            for (int p = f - 1; p >= start; p--)
                if (_transforms[p] != null) return _transforms[f].position - _transforms[p].position;
            return Vector3.zero;
        }

        void LateUpdate()
        {
            if (!_started) return;
            HumanBodyBones[] bones;
            int version;
            if (_stream.TryGetBones(out bones, out version) && version != _bonesVersion)
            {
                _bonesVersion = version;
                Bind(bones);
            }
            FingerFrame frame;
            while (_stream.TryTake(out frame))
            {
                if (_slots == null || frame.count != _slots.Length)
                {
                    _stream.Recycle(frame); // assembled for another description
                    continue;
                }
                if (frame.generation != _generation) Forget(); // a new stream: followed at once
                _generation = frame.generation;
                if (_historyCount == HistoryLength)
                {
                    _stream.Recycle(_history[0]);
                    Array.Copy(_history, 1, _history, 0, HistoryLength - 1);
                    _historyCount--;
                }
                _history[_historyCount++] = frame;
                FramesTaken++;
            }
            if (_historyCount == 0) return;
            double t = receiver.PlaybackTime;
            if (!receiver.interpolate || receiver.PosesShown == 0 || double.IsInfinity(t))
                Apply(_history[_historyCount - 1].rotations); // no interpolated body to keep in step with
            else
                Sample(t);
        }

        /// <summary>Resolve a new finger description on the avatar; the bones it lacks are named in the console.</summary>
        void Bind(HumanBodyBones[] bones)
        {
            Forget();
            _slots = new int[bones.Length];
            var missing = new List<string>();
            BonesBound = 0;
            for (int k = 0; k < bones.Length; k++)
            {
                int f = bones[k] - HumanBodyBones.LeftThumbProximal;
                _slots[k] = _transforms[f] != null ? f : -1;
                if (_slots[k] >= 0) BonesBound++;
                else missing.Add(bones[k].ToString());
            }
            Debug.Log("GesturecastFingers: " + BonesBound + " of " + bones.Length + " finger bones found on the avatar" +
                      (missing.Count > 0 ? " (missing: " + string.Join(", ", missing.ToArray()) + ")" : ""));
        }

        void Forget()
        {
            for (int h = 0; h < _historyCount; h++) _stream.Recycle(_history[h]);
            _historyCount = 0;
        }

        /// <summary>The fingers at stream time `t`, as the receiver samples the body: interpolated between the two
        /// frames around it, extrapolated at most GesturecastOscReceiver.MaxExtrapolation past the newest, or held.</summary>
        void Sample(double t)
        {
            var newest = _history[_historyCount - 1];
            FingerFrame a = null, b = null;
            for (int h = _historyCount - 1; h >= 1; h--)
            {
                if (_history[h - 1].time <= t)
                {
                    a = _history[h - 1];
                    b = _history[h];
                    break;
                }
            }
            if (a == null || b.time - a.time <= 0f || b.time - a.time > 0.25f)
            {
                Apply(a == null ? _history[0].rotations : (t < b.time ? a : b).rotations);
                return;
            }
            double limit = newest.time + GesturecastOscReceiver.MaxExtrapolation;
            float u = (float)((Math.Min(t, limit) - a.time) / (b.time - a.time));
            for (int k = 0; k < _slots.Length; k++)
                GesturecastOscReceiver.Slerp(a.rotations, 4 * k, b.rotations, 4 * k, u, _pose, 4 * k);
            Apply(_pose);
        }

        /// <summary>Each bound finger bone: its rest local rotation turned by its streamed rotation, in rest axes.</summary>
        void Apply(float[] r)
        {
            for (int k = 0; k < _slots.Length; k++)
            {
                int f = _slots[k];
                if (f < 0) continue;
                var q = GesturecastOscReceiver.ToUnityRotation(r[4 * k], r[4 * k + 1], r[4 * k + 2], r[4 * k + 3]);
                _transforms[f].localRotation = _restLocal[f] * (_axes[f] * q * _axesInverse[f]);
            }
        }
    }
}
