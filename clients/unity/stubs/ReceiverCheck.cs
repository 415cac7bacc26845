// A check program, not part of the Unity package: runs GesturecastOscReceiver against the stubs (no Unity,
// no sockets) and exits 0 when it behaves. tests/clients/test_unity_receiver.py compiles it with mcs and runs
// it with mono. The avatars are short chains whose bones have arbitrary rest axes; the stream is the raw OSC
// address space (docs/osc-address-space.md) with each frame split into chunks, as gesturecast sends it, handed
// to the stub server's receive loop (which, like OscJack's, ends for good if a callback throws). Each check
// prints one line; a section's name is printed before its checks.

using System;
using System.Collections.Generic;
using System.Reflection;
using Gesturecast;
using OscJack;
using UnityEngine;

static partial class ReceiverCheck
{
    static int failures;
    static readonly float S = (float)Math.Sqrt(0.5);
    static readonly Vector3 Z = new Vector3(0f, 0f, 1f);

    static void Expect(bool ok, string what)
    {
        Console.WriteLine((ok ? "ok    " : "FAIL  ") + what);
        if (!ok) failures++;
    }

    static void Section(string name) { Console.WriteLine("-- " + name); }

    static bool Near(Vector3 a, Vector3 b) { return (a - b).magnitude < 1e-4f; }

    static Vector3 Direction(Vector3 v) { return v * (1f / v.magnitude); }

    static void Call(object target, string method)
    {
        target.GetType().GetMethod(method, BindingFlags.Instance | BindingFlags.NonPublic).Invoke(target, null);
    }

    static int Logged(string text)
    {
        int n = 0;
        foreach (var line in UnityEngine.Debug.Logged) if (line.Contains(text)) n++;
        return n;
    }

    static string LastLines(int n)
    {
        var lines = UnityEngine.Debug.Logged;
        return string.Join(" | ", lines.GetRange(Math.Max(0, lines.Count - n), Math.Min(n, lines.Count)).ToArray());
    }

    static Transform Bone(string name, Transform parent, Vector3 worldOffset, Quaternion restWorld)
    {
        var bone = new Transform(name, parent);
        bone.localPosition = Quaternion.Inverse(parent.rotation) * worldOffset;
        bone.rotation = restWorld;
        return bone;
    }

    sealed class Avatar
    {
        public Transform root, hips, spine, upper, lower, hand;
        public Animator animator;
    }

    // Hips, Spine, LeftUpperArm, LeftLowerArm, LeftHand; the arm leaves the spine `armDown` degrees below
    // horizontal (0: a T-pose). Unity: the avatar's left side is -X. Bone axes are arbitrary.
    static Avatar MakeAvatar(float armDown)
    {
        var a = new Avatar();
        a.root = new Transform("Avatar", null);
        a.hips = Bone("Hips", a.root, new Vector3(0f, 0.9f, 0f), Quaternion.AngleAxis(30f, new Vector3(0f, 1f, 0f)));
        a.spine = Bone("Spine", a.hips, new Vector3(0f, 0.1f, 0f), Quaternion.AngleAxis(-35f, new Vector3(0.3f, 1f, 0.5f)));
        var down = Quaternion.AngleAxis(armDown, Z); // Unity: +angle about +Z turns -X towards -Y
        a.upper = Bone("LeftUpperArm", a.spine, new Vector3(-0.2f, 0.3f, 0f), down * Quaternion.AngleAxis(90f, Z) * Quaternion.AngleAxis(50f, new Vector3(1f, 0.2f, 0f)));
        a.lower = Bone("LeftLowerArm", a.upper, down * new Vector3(-0.25f, 0f, 0f),
                       down * Quaternion.AngleAxis(-40f, new Vector3(1f, 1f, 0f)));
        a.hand = Bone("LeftHand", a.lower, down * new Vector3(-0.2f, 0f, 0f), down * Quaternion.AngleAxis(70f, new Vector3(0f, 1f, 1f)));
        a.animator = new Animator { transform = a.root };
        a.animator.bones[HumanBodyBones.Hips] = a.hips;
        a.animator.bones[HumanBodyBones.Spine] = a.spine;
        a.animator.bones[HumanBodyBones.LeftUpperArm] = a.upper;
        a.animator.bones[HumanBodyBones.LeftLowerArm] = a.lower;
        a.animator.bones[HumanBodyBones.LeftHand] = a.hand;
        return a;
    }

    static GesturecastOscReceiver MakeReceiver(Avatar avatar, bool interpolate, out OscServer server)
    {
        var receiver = new GesturecastOscReceiver
        {
            animator = avatar.animator, bindings = new List<JointBinding>(), interpolate = interpolate,
        };
        receiver.bindings.Add(new JointBinding("LeftForeArm", HumanBodyBones.LeftLowerArm)); // a ZEGGS-style name
        Call(receiver, "OnEnable");
        Call(receiver, "Start");
        server = OscServer.LastCreated;
        return receiver;
    }

    static void Send(OscServer server, string address, params object[] args)
    {
        server.Receive(address, new OscDataHandle(args));
    }

    static readonly string[] FourJoints = { "Hips", "Spine", "LeftUpperArm", "LeftForeArm" };

    static void SendSkeleton(OscServer server, int index, string[] names)
    {
        // in two chunks, the second first, as a reordering network might deliver them
        int half = names.Length / 2;
        var second = new List<object> { index, index / 30f, names.Length, half };
        for (int j = half; j < names.Length; j++) { second.Add(names[j]); second.Add(j - 1); }
        var first = new List<object> { index, index / 30f, names.Length, 0 };
        for (int j = 0; j < half; j++) { first.Add(names[j]); first.Add(j - 1); }
        Send(server, "/gesturecast/skeleton", second.ToArray());
        Send(server, "/gesturecast/skeleton", first.ToArray());
    }

    // Source (right-handed, Y-up, +Z forward, left side +X) quaternions are w, x, y, z. A frame of J joints whose
    // rotations come in two chunks (the second lost when loseChunk).
    static void SendFrame(OscServer server, int index, float[] rotations, float[] positions, bool loseChunk)
    {
        int joints = positions.Length / 3;
        float time = index / 30f;
        Send(server, "/gesturecast/frame", index, time, joints, 0.5f, "calm");
        Send(server, "/gesturecast/root", index, time, 0f, 0f, 0f, 1f, 0f, 0f, 0f);
        int half = joints / 2;
        var first = new List<object> { index, time, 0 };
        var second = new List<object> { index, time, half };
        for (int v = 0; v < 4 * half; v++) first.Add(rotations[v]);
        for (int v = 4 * half; v < 4 * joints; v++) second.Add(rotations[v]);
        Send(server, "/gesturecast/joints/rot", first.ToArray());
        if (!loseChunk) Send(server, "/gesturecast/joints/rot", second.ToArray());
        var pos = new List<object> { index, time, 0 };
        foreach (var p in positions) pos.Add(p);
        Send(server, "/gesturecast/joints/pos", pos.ToArray());
    }

    static float[] Identity(int joints)
    {
        var r = new float[4 * joints];
        for (int j = 0; j < joints; j++) r[4 * j] = 1f;
        return r;
    }

    /// <summary>Joint `joint` (the upper arm) turned `degrees` about the source's +Z; all others identity.</summary>
    static float[] ArmRaised(int joints, int joint, float degrees)
    {
        var r = Identity(joints);
        double half = degrees * Math.PI / 360.0;
        r[4 * joint] = (float)Math.Cos(half);
        r[4 * joint + 3] = (float)Math.Sin(half);
        return r;
    }

    static float[] Positions(int joints)
    {
        var p = new float[3 * joints];
        p[1] = 0.9f;
        return p;
    }

    /// <summary>The upper arm's rotation away from its rest, in degrees (the source turns it about one axis).</summary>
    static float ArmAngle(Avatar a, Quaternion rest) { return Quaternion.Angle(rest, a.upper.rotation); }

    static int Main()
    {
        ChunksAndRetargeting();
        Malformed();
        RestartAndSkeletonChange();
        Interpolation();
        NonTPoseRest();
        FaceBlendShapes();
        FingerBones();
        FingerPacketsMalformed();
        FingerTiming();
        Console.WriteLine(failures == 0 ? "all checks passed" : failures + " checks failed");
        return failures == 0 ? 0 : 1;
    }

    static void ChunksAndRetargeting()
    {
        Section("chunks and retargeting (interpolation off)");
        var a = MakeAvatar(0f);
        var tposeUpper = a.upper.rotation;
        OscServer server;
        var receiver = MakeReceiver(a, false, out server);
        Expect(server.Port == 9000, "listens on the default port 9000");
        SendSkeleton(server, 0, FourJoints);

        // frame 0: the source raises its left arm 90 degrees about +Z (right-handed): +X (left) -> +Y (up)
        var raised = ArmRaised(4, 2, 90f);
        var positions = new float[] { 0f, 0.9f, 0f, 0f, 1f, 0f, 0.2f, 1.3f, 0f, 0.2f, 1.55f, 0f };
        SendFrame(server, 0, raised, positions, false);
        Call(receiver, "LateUpdate");
        Expect(receiver.FramesApplied == 1 && receiver.LastFrameIndex == 0, "frame 0 reassembled from chunks and applied");
        Expect(Logged("4 bones bound to 4 joints") == 1, "the console says how many bones were bound");
        Expect(Near(a.lower.position - a.upper.position, new Vector3(0f, 0.25f, 0f)),
               "upper arm points up (+Y) after the source's +90 deg about +Z: got " + (a.lower.position - a.upper.position));
        Expect(Near(a.hand.position - a.lower.position, new Vector3(0f, 0.2f, 0f)),
               "forearm (bound by its ZEGGS name) points up too: got " + (a.hand.position - a.lower.position));
        var expectedUpper = new Quaternion(0f, 0f, -S, S) * tposeUpper; // (x, -y, -z, w) of the source rotation
        Expect(Quaternion.Angle(a.upper.rotation, expectedUpper) < 0.01f, "upper arm = converted rotation x rest rotation");
        Expect(Quaternion.Angle(a.hips.rotation, Quaternion.AngleAxis(30f, new Vector3(0f, 1f, 0f))) < 0.01f,
               "identity source hips keep the avatar's rest hips");

        // frame 1: the source hips move 0.1 m to its left (+X, right-handed) -> Unity -X, scale 0.9 / 0.9
        var moved = (float[])positions.Clone();
        moved[0] = 0.1f;
        SendFrame(server, 1, raised, moved, false);
        Call(receiver, "LateUpdate");
        Expect(Near(a.hips.position, new Vector3(-0.1f, 0.9f, 0f)), "hips translation mirrored to Unity: got " + a.hips.position);

        // frame 2 loses a rotation chunk; frame 3 arrives whole: 3 is applied, 2 counted as dropped
        SendFrame(server, 2, raised, positions, true);
        SendFrame(server, 3, raised, positions, false);
        Call(receiver, "LateUpdate");
        Expect(receiver.LastFrameIndex == 3 && receiver.FramesApplied == 3, "the newest complete frame wins");
        Expect(receiver.Assembler.FramesDropped == 1, "the incomplete frame is dropped");

        // a late chunk of the dropped frame changes nothing; a duplicated chunk does not complete a frame
        Send(server, "/gesturecast/joints/rot", 2, 2f / 30f, 2, 1f, 0f, 0f, 0f, 1f, 0f, 0f, 0f);
        Send(server, "/gesturecast/frame", 4, 4f / 30f, 4, 0.5f, "calm");
        Send(server, "/gesturecast/joints/rot", 4, 4f / 30f, 0, 1f, 0f, 0f, 0f, 1f, 0f, 0f, 0f);
        Send(server, "/gesturecast/joints/rot", 4, 4f / 30f, 0, 1f, 0f, 0f, 0f, 1f, 0f, 0f, 0f);
        var pos4 = new List<object> { 4, 4f / 30f, 0 };
        foreach (var p in positions) pos4.Add(p);
        Send(server, "/gesturecast/joints/pos", pos4.ToArray());
        Call(receiver, "LateUpdate");
        Expect(receiver.FramesApplied == 3, "a late chunk of a superseded frame and a duplicated chunk complete nothing");
        Expect(receiver.Assembler.MessagesRejected == 0, "a well-formed stream has no rejected message");
        Call(receiver, "OnDisable");
        Expect(server.Disposed, "OnDisable disposes the server");
    }

    static void Malformed()
    {
        Section("malformed packets");
        var a = MakeAvatar(0f);
        OscServer server;
        var receiver = MakeReceiver(a, false, out server);
        SendSkeleton(server, 0, FourJoints);
        SendFrame(server, 0, Identity(4), Positions(4), false);
        Call(receiver, "LateUpdate");
        int before = UnityEngine.Debug.Logged.Count;
        float nan = float.NaN;
        // a huge joint count in every place one can be
        Send(server, "/gesturecast/frame", 1, 1f / 30f, int.MaxValue, 0.5f, "calm");
        Send(server, "/gesturecast/frame", 1, 1f / 30f, 100000000, 0.5f, "calm");
        Send(server, "/gesturecast/skeleton", 1, 1f / 30f, int.MaxValue, 0, "Hips", -1);
        Send(server, "/gesturecast/skeleton", 1, 1f / 30f, 4, int.MaxValue, "Hips", -1);
        Send(server, "/gesturecast/joints/rot", 1, 1f / 30f, int.MaxValue, 1f, 0f, 0f, 0f);   // first + count overflows
        Send(server, "/gesturecast/joints/pos", 1, 1f / 30f, 2000000000, 0f, 0f, 0f);
        Send(server, "/gesturecast/joints/rot", 1, 1f / 30f, -3, 1f, 0f, 0f, 0f);
        // a chunk past the header's joint count, values that are not finite or absurd, a negative index or NaN time
        Send(server, "/gesturecast/frame", 2, 2f / 30f, 4, 0.5f, "calm");
        Send(server, "/gesturecast/joints/rot", 2, 2f / 30f, 3, 1f, 0f, 0f, 0f, 1f, 0f, 0f, 0f);
        Send(server, "/gesturecast/joints/rot", 1, 1f / 30f, 0, nan, 0f, 0f, 0f);
        Send(server, "/gesturecast/joints/pos", 1, 1f / 30f, 0, float.PositiveInfinity, 0f, 0f);
        Send(server, "/gesturecast/joints/pos", 1, 1f / 30f, 0, 3e30f, 0f, 0f);
        Send(server, "/gesturecast/frame", -1, 0f, 4, 0.5f, "calm");
        Send(server, "/gesturecast/frame", 1, nan, 4, 0.5f, "calm");
        // wrong argument counts, a skeleton whose parent comes after its child, datagrams cut short
        Send(server, "/gesturecast/joints/rot", 1, 0f, 0, 1f, 2f);
        Send(server, "/gesturecast/frame", 1, 0f);
        Send(server, "/gesturecast/skeleton", 1, 0f, 2, 0, "A", 1, "B", -1);
        Send(server, "/gesturecast/joints/rot", 1, 1f / 30f, 0, 1f, 0f, OscDataHandle.Truncated, 0f);
        Send(server, "/gesturecast/skeleton", 1, 1f / 30f, 4, 0, "Hips", OscDataHandle.Truncated);
        Send(server, "/gesturecast/frame", OscDataHandle.Truncated, 0f, 4, 0.5f, "calm");
        Expect(!server.LoopEnded, "no callback threw: OscJack's receive loop would still be running");
        Expect(receiver.Assembler.MessagesRejected == 19,
               "each malformed message is rejected and counted: " + receiver.Assembler.MessagesRejected);
        Call(receiver, "LateUpdate");
        Call(receiver, "LateUpdate");
        int warnings = 0;
        for (int i = before; i < UnityEngine.Debug.Logged.Count; i++)
            if (UnityEngine.Debug.Logged[i].Contains("malformed")) warnings++;
        Expect(warnings == 1 && Logged("joint count 2147483647") == 1,
               "the console says so once, naming the first: " + LastLines(3));
        SendFrame(server, 3, ArmRaised(4, 2, 90f), Positions(4), false);
        Call(receiver, "LateUpdate");
        Expect(receiver.LastFrameIndex == 3 && receiver.FramesApplied == 2 && receiver.BonesBound == 4,
               "the next good frame is applied with the skeleton unchanged");
        Expect(Near(a.lower.position - a.upper.position, new Vector3(0f, 0.25f, 0f)), "and poses the arm");
    }

    static void RestartAndSkeletonChange()
    {
        Section("restart and skeleton change");
        var a = MakeAvatar(0f);
        var rest = a.upper.rotation;
        OscServer server;
        var receiver = MakeReceiver(a, true, out server);
        // a 200-frame run, shown at 30 Hz, the arm raised 30 degrees
        for (int k = 0; k < 200; k++)
        {
            if (k % 30 == 0) SendSkeleton(server, k, FourJoints);
            SendFrame(server, k, ArmRaised(4, 2, 30f), Positions(4), false);
            Time.unscaledTimeAsDouble = k / 30f + 0.005f;
            Call(receiver, "LateUpdate");
        }
        Expect(receiver.LastFrameIndex == 199 && Math.Abs(ArmAngle(a, rest) - 30f) < 0.01f, "the first run is shown");

        // gesturecast restarts 2 s later: skeleton and frame 0 again, the arm raised 60 degrees
        float t0 = 199 / 30f + 2f;
        SendSkeleton(server, 0, FourJoints);
        SendFrame(server, 0, ArmRaised(4, 2, 60f), Positions(4), false);
        Time.unscaledTimeAsDouble = t0;
        Call(receiver, "LateUpdate");
        Expect(receiver.LastFrameIndex == 0 && receiver.Assembler.Generation == 1, "frame 0 of the new run is taken at once");
        Expect(Math.Abs(ArmAngle(a, rest) - 60f) < 0.01f, "and shown at once: arm at " + ArmAngle(a, rest));
        Expect(Logged("a new stream started (frame index 0)") == 1, "the console says a new stream started");
        for (int k = 1; k <= 5; k++)
        {
            SendFrame(server, k, ArmRaised(4, 2, 60f + 3f * k), Positions(4), false);
            Time.unscaledTimeAsDouble = t0 + k / 30f;
            Call(receiver, "LateUpdate");
        }
        float angle = ArmAngle(a, rest);
        Expect(receiver.LastFrameIndex == 5 && angle > 70f && angle < 75.01f,
               "the new run is followed, one frame behind (72 deg shown of 75 received): " + angle);

        // another restart whose skeleton datagrams were lost: the frame header alone tells
        SendFrame(server, 0, ArmRaised(4, 2, 10f), Positions(4), false);
        Time.unscaledTimeAsDouble = t0 + 1f;
        Call(receiver, "LateUpdate");
        Expect(receiver.Assembler.Generation == 2 && Math.Abs(ArmAngle(a, rest) - 10f) < 0.01f,
               "a restart without its skeleton description is followed too");

        // a model with another skeleton: five joints, the arm now joint 3
        string[] five = { "Hips", "Spine", "LeftShoulder", "LeftUpperArm", "LeftForeArm" };
        float t1 = t0 + 3f;
        SendFrame(server, 0, ArmRaised(5, 3, 45f), Positions(5), false); // its description was lost
        Time.unscaledTimeAsDouble = t1;
        Call(receiver, "LateUpdate");
        Call(receiver, "LateUpdate");
        Expect(Logged("frames have 5 joints but the skeleton description has 4") == 1,
               "frames that do not match the description are reported once");
        SendSkeleton(server, 30, five);
        SendFrame(server, 30, ArmRaised(5, 3, 45f), Positions(5), false);
        Time.unscaledTimeAsDouble = t1 + 1f;
        Call(receiver, "LateUpdate");
        Expect(Logged("the skeleton changed from 4 to 5 joints (new: LeftShoulder; gone: none); now 4 bones bound") == 1,
               "the console says what changed in the skeleton");
        Expect(Math.Abs(ArmAngle(a, rest) - 45f) < 0.01f, "frames of the new skeleton are applied: " + ArmAngle(a, rest));
        for (int k = 31; k <= 61; k++)
        {
            if (k % 30 == 0) SendSkeleton(server, k, five);
            SendFrame(server, k, ArmRaised(5, 3, 45f), Positions(5), false);
            Time.unscaledTimeAsDouble = t1 + 1f + (k - 30) / 30f;
            Call(receiver, "LateUpdate");
        }
        Expect(Logged("the skeleton changed") == 1, "the same description resent every 30 frames is not reported again");
        string[] none = { "Root", "Pelvis" };
        SendSkeleton(server, 62, none);
        SendFrame(server, 62, Identity(2), Positions(2), false);
        Call(receiver, "LateUpdate");
        Expect(Logged("no joint of this skeleton is bound") == 1, "a skeleton that binds no bone is reported");
    }

    static void Interpolation()
    {
        Section("interpolation at 144 Hz");
        var q = Identity(2);
        var q90 = ArmRaised(2, 1, 90f);
        var r = new float[4];
        GesturecastOscReceiver.Slerp(q, 4, q90, 4, 0.25f, r, 0);
        Expect(Math.Abs(r[0] - Math.Cos(Math.PI / 16)) < 1e-6 && Math.Abs(r[3] - Math.Sin(Math.PI / 16)) < 1e-6,
               "Slerp a quarter of the way to 90 deg about Z is 22.5 deg");
        GesturecastOscReceiver.Slerp(q, 4, q90, 4, 1.5f, r, 0);
        Expect(Math.Abs(r[0] - Math.Cos(Math.PI * 135 / 360)) < 1e-6, "Slerp extrapolates along the arc (u = 1.5: 135 deg)");
        var negated = new float[] { -q90[4], -q90[5], -q90[6], -q90[7] };
        GesturecastOscReceiver.Slerp(q, 4, negated, 0, 0.5f, r, 0);
        Expect(Math.Abs(Math.Abs(r[0]) - Math.Cos(Math.PI / 8)) < 1e-6, "Slerp takes the shorter arc of q and -q");

        var a = MakeAvatar(0f);
        var rest = a.upper.rotation;
        OscServer server;
        var receiver = MakeReceiver(a, true, out server);
        var stepped = MakeAvatar(0f);
        var steppedRest = stepped.upper.rotation;
        OscServer steppedServer;
        var steppedReceiver = MakeReceiver(stepped, false, out steppedServer);
        // the arm turns at 60 deg/s, 2 deg a frame; frames arrive 5 ms after their time; frame 30 is lost;
        // the stream stops after frame 36; the display runs at 144 Hz for 2.8 s
        const int lost = 30, last = 36;
        int next = 0;
        float previous = 0f;
        float smallest = float.MaxValue, largest = 0f, lag = 0f, minLag = float.MaxValue, stoppedAt = 0f;
        int stillTicks = 0, ticks = 0, steppedStill = 0;
        float steppedPrevious = 0f;
        for (int n = 0; n < 400; n++)
        {
            float now = n / 144f;
            while (next <= last && next / 30f + 0.005f <= now)
            {
                foreach (var s in new[] { server, steppedServer })
                {
                    if (next % 30 == 0) SendSkeleton(s, next, FourJoints);
                    if (next != lost) SendFrame(s, next, ArmRaised(4, 2, 2f * next), Positions(4), false);
                }
                next++;
            }
            Time.unscaledTimeAsDouble = now;
            Call(receiver, "LateUpdate");
            Call(steppedReceiver, "LateUpdate");
            float angle = ArmAngle(a, rest), steppedAngle = ArmAngle(stepped, steppedRest);
            if (now > 3f / 30f && now < (last + 1) / 30f) // moving: from the third frame until the stream stops
            {
                float step = angle - previous;
                smallest = Math.Min(smallest, step);
                largest = Math.Max(largest, step);
                lag = Math.Max(lag, now - angle / 60f); // how long ago the source had the angle shown
                minLag = Math.Min(minLag, now - angle / 60f);
                ticks++;
                if (steppedAngle == steppedPrevious) steppedStill++;
            }
            if (now > (last + 6) / 30f)
            {
                if (angle == previous) stillTicks++;
                stoppedAt = angle;
            }
            previous = angle;
            steppedPrevious = steppedAngle;
        }
        float mean = 60f / 144f;
        Expect(steppedStill > ticks / 2,
               "without interpolation the arm stands still on most 144 Hz frames: " + steppedStill + " of " + ticks);
        Expect(smallest > 0.5f * mean && largest < 1.5f * mean,
               "with it the arm moves on every 144 Hz frame, lost frame included, by " + smallest + ".." + largest +
               " deg (" + mean + " expected)");
        Expect(minLag > 1f / 30f && lag < 1f / 30f + 0.015f, "shown one frame (plus the 5 ms the datagrams took) " +
               "behind the source, lost frame included: " + minLag + ".." + lag + " s");
        Expect(stoppedAt > 2f * last && stoppedAt <= 2f * last + 2f * 2f + 0.01f && stillTicks > 100,
               "after the stream stops it extrapolates at most two frames, then holds: " + stoppedAt + " deg, still for " +
               stillTicks + " frames");
    }

    static void NonTPoseRest()
    {
        Section("a rest pose that is not a T-pose");
        var a = MakeAvatar(45f); // arms 45 degrees down: an A-pose
        var restUpper = a.upper.rotation;
        var restLower = a.lower.localRotation;
        var restHand = a.hand.localRotation;
        var restDirection = Direction(a.lower.position - a.upper.position);
        OscServer server;
        var receiver = MakeReceiver(a, false, out server);
        Expect(Near(restDirection, new Vector3(-S, -S, 0f)), "the avatar starts with its arm 45 deg down: " + restDirection);
        SendSkeleton(server, 0, FourJoints);
        SendFrame(server, 0, Identity(4), Positions(4), false);
        Call(receiver, "LateUpdate");
        Expect(Quaternion.Angle(a.upper.rotation, restUpper) < 0.01f && Quaternion.Angle(a.lower.localRotation, restLower) < 0.01f
               && Quaternion.Angle(a.hand.localRotation, restHand) < 0.01f,
               "the source's T-pose (identity) leaves every bone at its own rest");
        // the source raises the arm 90 deg about +Z: the avatar's arm turns 90 deg up from its rest
        SendFrame(server, 1, ArmRaised(4, 2, 90f), Positions(4), false);
        Call(receiver, "LateUpdate");
        var up = Direction(a.lower.position - a.upper.position);
        Expect(Near(up, new Vector3(-S, S, 0f)), "the arm turns 90 deg from its rest, to 45 deg up: " + up);
        Expect(Near(Direction(a.hand.position - a.lower.position), up), "the forearm keeps its rest angle to the upper arm");
        Expect(Quaternion.Angle(a.lower.localRotation, restLower) < 0.01f,
               "an identity joint relative to its bound parent keeps the bone's rest local rotation");
        // the source bends the forearm 90 deg about +Z relative to the upper arm
        var bent = ArmRaised(4, 2, 90f);
        bent[12] = S;
        bent[15] = S;
        SendFrame(server, 2, bent, Positions(4), false);
        Call(receiver, "LateUpdate");
        var forearm = Direction(a.hand.position - a.lower.position);
        Expect(Near(forearm, new Vector3(S, S, 0f)), "a forearm bend turns it 90 deg further: " + forearm);
    }
}
