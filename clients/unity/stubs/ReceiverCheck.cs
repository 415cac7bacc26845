// A check program, not part of the Unity package: runs GesturecastOscReceiver against the stubs (no Unity,
// no sockets) and exits 0 when it behaves. tests/stream/tools/test_monitor.py compiles it with mcs and runs it
// with mono.
// The avatar is a four-bone chain whose bones have arbitrary T-pose axes; the stream is the raw OSC address
// space (docs/osc-address-space.md) with each frame split into chunks, as gesturecast sends it.

using System;
using System.Collections.Generic;
using System.Reflection;
using Gesturecast;
using OscJack;
using UnityEngine;

static class ReceiverCheck
{
    static int failures;

    static void Expect(bool ok, string what)
    {
        Console.WriteLine((ok ? "ok    " : "FAIL  ") + what);
        if (!ok) failures++;
    }

    static bool Near(Vector3 a, Vector3 b) { return (a - b).magnitude < 1e-4f; }

    static void Call(object target, string method)
    {
        target.GetType().GetMethod(method, BindingFlags.Instance | BindingFlags.NonPublic).Invoke(target, null);
    }

    static Transform Bone(string name, Transform parent, Vector3 worldOffset, Quaternion tposeWorld)
    {
        var bone = new Transform(name, parent);
        bone.localPosition = Quaternion.Inverse(parent.rotation) * worldOffset;
        bone.rotation = tposeWorld;
        return bone;
    }

    static void Send(OscMessageDispatcher dispatcher, string address, params object[] args)
    {
        dispatcher.Dispatch(address, new OscDataHandle(args));
    }

    // Source (right-handed, Y-up, +Z forward, left side +X) quaternions are w, x, y, z.
    static void SendFrame(OscMessageDispatcher d, int index, float[] rotations, float[] positions, bool loseChunk)
    {
        float time = index / 30f;
        Send(d, "/gesturecast/frame", index, time, 4, 0.5f, "calm");
        Send(d, "/gesturecast/root", index, time, 0f, 0f, 0f, 1f, 0f, 0f, 0f);
        var first = new List<object> { index, time, 0 };
        var second = new List<object> { index, time, 2 };
        for (int v = 0; v < 8; v++) first.Add(rotations[v]);
        for (int v = 8; v < 16; v++) second.Add(rotations[v]);
        Send(d, "/gesturecast/joints/rot", first.ToArray());
        if (!loseChunk) Send(d, "/gesturecast/joints/rot", second.ToArray());
        var pos = new List<object> { index, time, 0 };
        foreach (var p in positions) pos.Add(p);
        Send(d, "/gesturecast/joints/pos", pos.ToArray());
    }

    static int Main()
    {
        var root = new Transform("Avatar", null);
        var hips = Bone("Hips", root, new Vector3(0f, 0.9f, 0f), Quaternion.AngleAxis(30f, new Vector3(0f, 1f, 0f)));
        var spine = Bone("Spine", hips, new Vector3(0f, 0.1f, 0f), Quaternion.identity);
        // Unity: the avatar's left side is -X; arbitrary bone axes in T-pose
        var upper = Bone("LeftUpperArm", spine, new Vector3(-0.2f, 0.3f, 0f),
                         Quaternion.AngleAxis(90f, new Vector3(0f, 0f, 1f)));
        var lower = Bone("LeftLowerArm", upper, new Vector3(-0.25f, 0f, 0f),
                         Quaternion.AngleAxis(-40f, new Vector3(1f, 1f, 0f)));
        var hand = Bone("LeftHand", lower, new Vector3(-0.2f, 0f, 0f), Quaternion.identity);
        var animator = new Animator { transform = root };
        animator.bones[HumanBodyBones.Hips] = hips;
        animator.bones[HumanBodyBones.Spine] = spine;
        animator.bones[HumanBodyBones.LeftUpperArm] = upper;
        animator.bones[HumanBodyBones.LeftLowerArm] = lower;
        animator.bones[HumanBodyBones.LeftHand] = hand;
        var tposeUpper = upper.rotation;

        var receiver = new GesturecastOscReceiver { animator = animator, bindings = new List<JointBinding>() };
        receiver.bindings.Add(new JointBinding("LeftForeArm", HumanBodyBones.LeftLowerArm)); // a ZEGGS-style name
        Call(receiver, "OnEnable");
        Call(receiver, "Start");
        var d = OscServer.LastCreated.MessageDispatcher;
        Expect(OscServer.LastCreated.Port == 9000, "listens on the default port 9000");

        // skeleton in two chunks: Hips, Spine, LeftUpperArm, LeftForeArm (no hand joint in the source)
        Send(d, "/gesturecast/skeleton", 0, 0f, 4, 2, "LeftUpperArm", 1, "LeftForeArm", 2);
        Send(d, "/gesturecast/skeleton", 0, 0f, 4, 0, "Hips", -1, "Spine", 0);

        // frame 0: the source raises its left arm 90 degrees about +Z (right-handed): +X (left) -> +Y (up)
        float s = (float)Math.Sqrt(0.5);
        var raised = new float[] { 1, 0, 0, 0, 1, 0, 0, 0, s, 0, 0, s, 1, 0, 0, 0 };
        var positions = new float[] { 0f, 0.9f, 0f, 0f, 1f, 0f, 0.2f, 1.3f, 0f, 0.2f, 1.55f, 0f };
        SendFrame(d, 0, raised, positions, false);
        Call(receiver, "LateUpdate");
        Expect(receiver.FramesApplied == 1 && receiver.LastFrameIndex == 0, "frame 0 reassembled from chunks and applied");
        Expect(Near(lower.position - upper.position, new Vector3(0f, 0.25f, 0f)),
               "upper arm points up (+Y) after the source's +90 deg about +Z: got " + (lower.position - upper.position));
        Expect(Near(hand.position - lower.position, new Vector3(0f, 0.2f, 0f)),
               "forearm (bound by its ZEGGS name) points up too: got " + (hand.position - lower.position));
        var expectedUpper = new Quaternion(0f, 0f, -s, s) * tposeUpper; // (x, -y, -z, w) of the source rotation
        Expect(Quaternion.Angle(upper.rotation, expectedUpper) < 0.01f, "upper arm = converted rotation x T-pose rotation");
        Expect(Quaternion.Angle(hips.rotation, Quaternion.AngleAxis(30f, new Vector3(0f, 1f, 0f))) < 0.01f,
               "identity source hips keep the avatar's T-pose hips");

        // frame 1: the source hips move 0.1 m to its left (+X, right-handed) -> Unity -X, scale 0.9 / 0.9
        var moved = (float[])positions.Clone();
        moved[0] = 0.1f;
        SendFrame(d, 1, raised, moved, false);
        Call(receiver, "LateUpdate");
        Expect(Near(hips.position, new Vector3(-0.1f, 0.9f, 0f)), "hips translation mirrored to Unity: got " + hips.position);

        // frame 2 loses a rotation chunk; frame 3 arrives whole: 3 is applied, 2 counted as dropped
        SendFrame(d, 2, raised, positions, true);
        SendFrame(d, 3, raised, positions, false);
        Call(receiver, "LateUpdate");
        Expect(receiver.LastFrameIndex == 3 && receiver.FramesApplied == 3, "the newest complete frame wins");
        Expect(receiver.Assembler.FramesDropped == 1, "the incomplete frame is dropped");

        // a late chunk of the dropped frame changes nothing; nothing new means no re-apply
        Send(d, "/gesturecast/joints/rot", 2, 2f / 30f, 2, 1f, 0f, 0f, 0f, 1f, 0f, 0f, 0f);
        Call(receiver, "LateUpdate");
        Expect(receiver.FramesApplied == 3, "a late chunk of a superseded frame is ignored");

        // malformed messages (wrong argument counts) are ignored, not thrown
        Send(d, "/gesturecast/joints/rot", 4, 0f, 0, 1f, 2f);
        Send(d, "/gesturecast/frame", 4, 0f);
        Call(receiver, "OnDisable");
        Expect(OscServer.LastCreated.Disposed, "OnDisable disposes the server");
        Console.WriteLine(failures == 0 ? "all checks passed" : failures + " checks failed");
        return failures == 0 ? 0 : 1;
    }
}
