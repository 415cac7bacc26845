// STUBS, not Unity: the few UnityEngine types GesturecastOscReceiver.cs uses, declared so that the
// receiver compiles (and its logic runs) outside Unity with Mono's mcs. The math is real (Hamilton
// product, quaternion rotation, a parent/child Transform without scale) so ReceiverCheck.cs can check
// the receiver's behaviour; names and signatures follow Unity's API. Never copy these into a Unity project.

using System;
using System.Collections.Generic;

namespace UnityEngine
{
    public class Object { }

    public class Component : Object
    {
        public Transform transform;
        public T GetComponent<T>() where T : class { return null; }
    }

    public class Behaviour : Component
    {
        public bool enabled = true;
    }

    public class MonoBehaviour : Behaviour { }

    [AttributeUsage(AttributeTargets.Field)]
    public sealed class TooltipAttribute : Attribute
    {
        public TooltipAttribute(string tooltip) { }
    }

    [AttributeUsage(AttributeTargets.Class)]
    public class DefaultExecutionOrder : Attribute
    {
        public DefaultExecutionOrder(int order) { this.order = order; }
        public int order { get; private set; }
    }

    public static class Debug
    {
        public static readonly List<string> Logged = new List<string>(); // stub only: every line, for the check

        public static void Log(object message) { Write("log: " + message); }
        public static void LogWarning(object message) { Write("warning: " + message); }
        public static void LogError(object message) { Write("error: " + message); }

        static void Write(string line)
        {
            lock (Logged) Logged.Add(line);
            Console.WriteLine(line);
        }
    }

    public static class Time
    {
        // Unity's are read-only and advance by themselves; the check sets this one to simulate a display's frames
        public static double unscaledTimeAsDouble { get; set; }
        public static float unscaledTime { get { return (float)unscaledTimeAsDouble; } }
    }

    public struct Vector3
    {
        public float x, y, z;

        public Vector3(float x, float y, float z) { this.x = x; this.y = y; this.z = z; }

        public static Vector3 zero { get { return new Vector3(0f, 0f, 0f); } }
        public float magnitude { get { return (float)Math.Sqrt(x * x + y * y + z * z); } }

        public static Vector3 operator +(Vector3 a, Vector3 b) { return new Vector3(a.x + b.x, a.y + b.y, a.z + b.z); }
        public static Vector3 operator -(Vector3 a, Vector3 b) { return new Vector3(a.x - b.x, a.y - b.y, a.z - b.z); }
        public static Vector3 operator *(Vector3 a, float d) { return new Vector3(a.x * d, a.y * d, a.z * d); }
        public override string ToString() { return "(" + x + ", " + y + ", " + z + ")"; }
    }

    public struct Quaternion
    {
        public float x, y, z, w;

        public Quaternion(float x, float y, float z, float w) { this.x = x; this.y = y; this.z = z; this.w = w; }

        public static Quaternion identity { get { return new Quaternion(0f, 0f, 0f, 1f); } }

        public static Quaternion operator *(Quaternion a, Quaternion b)
        {
            return new Quaternion(
                a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
                a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
                a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
                a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z);
        }

        public static Vector3 operator *(Quaternion q, Vector3 v)
        {
            // v + 2w (u x v) + 2 u x (u x v)
            float tx = 2f * (q.y * v.z - q.z * v.y), ty = 2f * (q.z * v.x - q.x * v.z), tz = 2f * (q.x * v.y - q.y * v.x);
            return new Vector3(v.x + q.w * tx + (q.y * tz - q.z * ty),
                               v.y + q.w * ty + (q.z * tx - q.x * tz),
                               v.z + q.w * tz + (q.x * ty - q.y * tx));
        }

        public static Quaternion Inverse(Quaternion q) { return new Quaternion(-q.x, -q.y, -q.z, q.w); }

        public static Quaternion AngleAxis(float degrees, Vector3 axis)
        {
            double half = degrees * Math.PI / 360.0;
            float s = (float)Math.Sin(half) / axis.magnitude;
            return new Quaternion(axis.x * s, axis.y * s, axis.z * s, (float)Math.Cos(half));
        }

        public static Quaternion FromToRotation(Vector3 fromDirection, Vector3 toDirection)
        {
            // the shortest turn, about (from cross to): (1 + cos, sin * axis) normalized is its half-angle quaternion
            Vector3 a = fromDirection * (1f / fromDirection.magnitude), b = toDirection * (1f / toDirection.magnitude);
            float dot = a.x * b.x + a.y * b.y + a.z * b.z;
            if (dot < -0.999999f) // opposite: half a turn about any axis across them
                return AngleAxis(180f, Math.Abs(a.x) < 0.9f ? new Vector3(0f, -a.z, a.y) : new Vector3(-a.y, a.x, 0f));
            var q = new Quaternion(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x, 1f + dot);
            float n = (float)Math.Sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w);
            return new Quaternion(q.x / n, q.y / n, q.z / n, q.w / n);
        }

        public static float Angle(Quaternion a, Quaternion b)
        {
            var d = Inverse(a) * b; // atan2 of the difference stays accurate near zero, unlike acos of the dot
            double sine = Math.Sqrt(d.x * d.x + d.y * d.y + d.z * d.z);
            return (float)(2.0 * Math.Atan2(sine, Math.Abs(d.w)) * 180.0 / Math.PI);
        }
    }

    public class Transform : Component
    {
        public string name;
        public Transform parent;
        public Quaternion localRotation = Quaternion.identity;
        public Vector3 localPosition;

        public Transform(string name, Transform parent) { this.name = name; this.parent = parent; transform = this; }

        public Quaternion rotation
        {
            get { return parent == null ? localRotation : parent.rotation * localRotation; }
            set { localRotation = parent == null ? value : Quaternion.Inverse(parent.rotation) * value; }
        }

        public Vector3 position
        {
            get { return parent == null ? localPosition : parent.position + parent.rotation * localPosition; }
            set { localPosition = parent == null ? value : Quaternion.Inverse(parent.rotation) * (value - parent.position); }
        }

        public Vector3 TransformPoint(Vector3 point) { return position + rotation * point; }
        public Vector3 InverseTransformPoint(Vector3 point) { return Quaternion.Inverse(rotation) * (point - position); }
    }

    // Unity's HumanBodyBones, in Unity's enum order (the same order as gesturecast.stream.wire.frame.HUMAN_BODY_BONES).
    public enum HumanBodyBones
    {
        Hips, LeftUpperLeg, RightUpperLeg, LeftLowerLeg, RightLowerLeg, LeftFoot, RightFoot, Spine, Chest, Neck, Head,
        LeftShoulder, RightShoulder, LeftUpperArm, RightUpperArm, LeftLowerArm, RightLowerArm, LeftHand, RightHand,
        LeftToes, RightToes, LeftEye, RightEye, Jaw,
        LeftThumbProximal, LeftThumbIntermediate, LeftThumbDistal, LeftIndexProximal, LeftIndexIntermediate,
        LeftIndexDistal, LeftMiddleProximal, LeftMiddleIntermediate, LeftMiddleDistal, LeftRingProximal,
        LeftRingIntermediate, LeftRingDistal, LeftLittleProximal, LeftLittleIntermediate, LeftLittleDistal,
        RightThumbProximal, RightThumbIntermediate, RightThumbDistal, RightIndexProximal, RightIndexIntermediate,
        RightIndexDistal, RightMiddleProximal, RightMiddleIntermediate, RightMiddleDistal, RightRingProximal,
        RightRingIntermediate, RightRingDistal, RightLittleProximal, RightLittleIntermediate, RightLittleDistal,
        UpperChest, LastBone,
    }

    public class Mesh : Object
    {
        public readonly List<string> blendShapeNames = new List<string>(); // stub only: the mesh's blendshapes

        public int blendShapeCount { get { return blendShapeNames.Count; } }
        public int GetBlendShapeIndex(string blendShapeName) { return blendShapeNames.IndexOf(blendShapeName); }
    }

    public class Renderer : Component { }

    public class SkinnedMeshRenderer : Renderer
    {
        public Mesh sharedMesh;
        public readonly Dictionary<int, float> weights = new Dictionary<int, float>(); // stub only
        public int weightsSet; // stub only: calls of SetBlendShapeWeight

        public void SetBlendShapeWeight(int index, float value)
        {
            // Unity logs an error for an index outside the mesh's blendshapes; the stub throws, so the check sees it
            if (sharedMesh == null || index < 0 || index >= sharedMesh.blendShapeCount)
                throw new ArgumentOutOfRangeException("index", "no blendshape " + index);
            weights[index] = value;
            weightsSet++;
        }

        public float GetBlendShapeWeight(int index)
        {
            float value;
            return weights.TryGetValue(index, out value) ? value : 0f;
        }
    }

    public class Animator : Behaviour
    {
        public bool isHuman = true;
        public readonly Dictionary<HumanBodyBones, Transform> bones = new Dictionary<HumanBodyBones, Transform>(); // stub only

        public Transform GetBoneTransform(HumanBodyBones bone)
        {
            Transform t;
            return bones.TryGetValue(bone, out t) ? t : null;
        }
    }
}
