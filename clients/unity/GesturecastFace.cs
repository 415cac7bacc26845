// GesturecastFace: the face half of GesturecastOscReceiver (copy both files into Assets/).
//
// /gesturecast/face (docs/osc-address-space.md) carries, per frame, the frame index (i), the stream time (f) and
// then a name (s) and a value (f) per face channel: the visemes aa ih ou ee oh, blink, lookUp lookDown lookLeft
// lookRight and mouthOpen, each in [0, 1]. FaceValues copies the newest message on OscJack's receive thread,
// bounding every field (it rejects, never throws); on the main thread FaceMap sets a SkinnedMeshRenderer's
// blendshapes from it through a list of {expression, blendshape, weight}: weight 0..1 of the value becomes Unity's
// 0..100 blendshape weight, several expressions on one blendshape add up (at most 100), names the stream or the
// mesh lacks are skipped.

using System;
using System.Collections.Generic;
using OscJack;
using UnityEngine;

namespace Gesturecast
{
    /// <summary>One face channel of the stream driving one blendshape of the mesh, scaled by `weight`.</summary>
    [Serializable]
    public struct ExpressionBinding
    {
        public string expression;
        public string blendShape;
        public float weight;

        public ExpressionBinding(string expression, string blendShape, float weight)
        {
            this.expression = expression;
            this.blendShape = blendShape;
            this.weight = weight;
        }
    }

    /// <summary>The newest face message: written on the receive thread, read on the main thread.</summary>
    public sealed class FaceValues
    {
        /// <summary>The most channels a face message may carry (gesturecast sends 11).</summary>
        public const int MaxChannels = 32;
        /// <summary>The longest channel name accepted.</summary>
        public const int MaxNameLength = 64;

        readonly object _lock = new object();
        readonly string[] _names = new string[MaxChannels];
        readonly float[] _values = new float[MaxChannels];
        readonly string[] _readNames = new string[MaxChannels];
        readonly float[] _readValues = new float[MaxChannels];
        int _count;

        /// <summary>Face messages accepted so far.</summary>
        public int Version { get; private set; }

        /// <summary>
        /// Keep the message's channels when every field is in bounds; returns null, or why it was rejected (nothing
        /// kept). OscJack's getters may throw on a datagram cut short: the caller catches.
        /// </summary>
        public string Read(OscDataHandle data)
        {
            int elements = data.GetElementCount();
            int count = (elements - 2) / 2;
            if (elements < 4 || elements % 2 != 0 || count > MaxChannels)
                return "/gesturecast/face with " + elements + " arguments (2 + 2 per channel, at most " + MaxChannels + ")";
            int index = data.GetElementAsInt(0);
            float time = data.GetElementAsFloat(1);
            if (index < 0 || float.IsNaN(time) || float.IsInfinity(time))
                return "/gesturecast/face with frame index " + index + " and time " + time;
            for (int k = 0; k < count; k++)
            {
                string name = data.GetElementAsString(2 + 2 * k);
                float value = data.GetElementAsFloat(3 + 2 * k);
                if (string.IsNullOrEmpty(name) || name.Length > MaxNameLength)
                    return "/gesturecast/face with a channel name of " + (name == null ? 0 : name.Length) + " characters";
                if (!(value >= 0f && value <= 1f)) // also NaN
                    return "/gesturecast/face with " + name + " = " + value + " (0..1 allowed)";
                _readNames[k] = name;
                _readValues[k] = value;
            }
            lock (_lock)
            {
                Array.Copy(_readNames, _names, count);
                Array.Copy(_readValues, _values, count);
                _count = count;
                Version++;
            }
            return null;
        }

        /// <summary>Copy the newest channels into `names` and `values` (MaxChannels long); their count.</summary>
        public int Take(string[] names, float[] values)
        {
            lock (_lock)
            {
                Array.Copy(_names, names, _count);
                Array.Copy(_values, values, _count);
                return _count;
            }
        }
    }

    /// <summary>Sets a SkinnedMeshRenderer's blendshapes from the face values through the bindings (main thread).</summary>
    public sealed class FaceMap
    {
        readonly string[] _names = new string[FaceValues.MaxChannels];
        readonly float[] _values = new float[FaceValues.MaxChannels];
        Mesh _mesh;
        int _bindingCount = -1;
        int[] _shapes = new int[0];      // blendshape index of each binding, -1 when the mesh lacks it
        float[] _weights = new float[0]; // per blendshape of the mesh, summed over the bindings
        int _applied = -1;

        /// <summary>Bindings whose blendshape the mesh has (after the last Apply).</summary>
        public int BlendShapesBound { get; private set; }

        /// <summary>The default map: the VRM 0.x blend shape preset names (mouthOpen has none and is not mapped).</summary>
        public static List<ExpressionBinding> VrmDefaults()
        {
            var map = new List<ExpressionBinding>();
            string[] expressions = { "aa", "ih", "ou", "ee", "oh", "blink", "lookUp", "lookDown", "lookLeft", "lookRight" };
            string[] shapes = { "A", "I", "U", "E", "O", "Blink", "LookUp", "LookDown", "LookLeft", "LookRight" };
            for (int k = 0; k < expressions.Length; k++) map.Add(new ExpressionBinding(expressions[k], shapes[k], 1f));
            return map;
        }

        /// <summary>Set the blendshapes from the newest face values, when new ones came since the last call.</summary>
        public void Apply(FaceValues face, SkinnedMeshRenderer renderer, List<ExpressionBinding> bindings)
        {
            if (renderer == null || renderer.sharedMesh == null || bindings == null) return;
            if (renderer.sharedMesh != _mesh || bindings.Count != _bindingCount) Bind(renderer.sharedMesh, bindings);
            if (face.Version == _applied) return;
            _applied = face.Version;
            int count = face.Take(_names, _values);
            Array.Clear(_weights, 0, _weights.Length);
            for (int b = 0; b < _shapes.Length; b++)
            {
                int channel = Array.IndexOf(_names, bindings[b].expression, 0, count);
                float weight = bindings[b].weight;
                if (_shapes[b] >= 0 && channel >= 0 && !float.IsNaN(weight) && !float.IsInfinity(weight))
                    _weights[_shapes[b]] += _values[channel] * weight * 100f;
            }
            for (int b = 0; b < _shapes.Length; b++)
            {
                int shape = _shapes[b];
                if (shape >= 0) renderer.SetBlendShapeWeight(shape, Math.Max(0f, Math.Min(100f, _weights[shape])));
            }
        }

        /// <summary>Resolve the bindings' blendshape names on `mesh`; the ones it lacks are named once in the console.</summary>
        void Bind(Mesh mesh, List<ExpressionBinding> bindings)
        {
            _mesh = mesh;
            _bindingCount = bindings.Count;
            _shapes = new int[bindings.Count];
            _weights = new float[Math.Max(0, mesh.blendShapeCount)];
            _applied = -1;
            var missing = new List<string>();
            BlendShapesBound = 0;
            for (int b = 0; b < bindings.Count; b++)
            {
                string shape = bindings[b].blendShape;
                _shapes[b] = string.IsNullOrEmpty(shape) ? -1 : mesh.GetBlendShapeIndex(shape);
                if (_shapes[b] >= _weights.Length) _shapes[b] = -1;
                if (_shapes[b] >= 0) BlendShapesBound++;
                else missing.Add(shape ?? "");
            }
            Debug.Log("GesturecastOscReceiver: " + BlendShapesBound + " of " + bindings.Count + " face bindings found on " +
                      "the mesh" + (missing.Count > 0 ? " (missing: " + string.Join(", ", missing.ToArray()) + ")" : ""));
        }
    }
}
