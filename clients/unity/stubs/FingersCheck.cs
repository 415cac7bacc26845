// The fingers part of the check program (ReceiverCheck.cs): GesturecastFingers beside the receiver poses a stub
// avatar's finger bones from /gesturecast/skeleton/fingers and /gesturecast/fingers as gesturecast sends them. The
// avatar's finger bones have arbitrary rest axes, its middle finger rests pointing 30 deg forward, and it lacks
// most bones (a ring distal, the little finger, the right hand but its index). The fingers keep the avatar's rest
// for the streamed T-pose, bend towards the palm, ride on the posed hand and are interpolated in step with the body;
// malformed finger messages are rejected and counted, never thrown out of the callback, and change nothing; a
// restarted stream is followed at once.

using System;
using System.Collections.Generic;
using Gesturecast;
using OscJack;
using UnityEngine;

static partial class ReceiverCheck
{
    static readonly string[] FingerBoneNames = FingerNamesInStreamOrder();
    // source (right-handed) flexion axes: about -Z on the left hand, +Z on the right; the left thumb's across the palm
    static readonly Vector3 LeftFlex = new Vector3(0f, 0f, -1f), RightFlex = new Vector3(0f, 0f, 1f);
    // (not S: the static fields of a partial class's files are initialized in no set order)
    static readonly Vector3 LeftThumbFlex = new Vector3(0.5f, (float)Math.Sqrt(0.5), -0.5f);
    static readonly Vector3 Down = new Vector3(0f, -1f, 0f);

    static string[] FingerNamesInStreamOrder()
    {
        var names = new List<string>();
        foreach (var side in new[] { "Left", "Right" })
            foreach (var finger in new[] { "Thumb", "Index", "Middle", "Ring", "Little" })
                foreach (var part in new[] { "Proximal", "Intermediate", "Distal" }) names.Add(side + finger + part);
        return names.ToArray();
    }

    /// <summary>`bones` bones of `finger` on `hand`, the first at `start` (world offset), then along `direction`.</summary>
    static void AddFinger(Avatar a, Dictionary<string, Transform> fingers, Transform hand, string finger, Vector3 start,
                          Vector3 direction, int bones)
    {
        string[] parts = { "Proximal", "Intermediate", "Distal" };
        var parent = hand;
        var offset = start;
        for (int k = 0; k < bones; k++)
        {
            var rest = Quaternion.AngleAxis(25f + 40f * k + 7f * finger.Length, new Vector3(0.3f + k, 1f, -0.4f * k));
            var bone = Bone(finger + parts[k], parent, offset, rest);
            a.animator.bones[(HumanBodyBones)Enum.Parse(typeof(HumanBodyBones), finger + parts[k])] = bone;
            fingers[finger + parts[k]] = bone;
            parent = bone;
            offset = direction * 0.03f;
        }
    }

    /// <summary>The check avatar's 14 finger bones; the right hand hangs from the spine, unposed by the stream.</summary>
    static Dictionary<string, Transform> AddFingers(Avatar a)
    {
        var fingers = new Dictionary<string, Transform>();
        float c30 = (float)Math.Cos(Math.PI / 6), s30 = 0.5f;
        AddFinger(a, fingers, a.hand, "LeftThumb", new Vector3(-0.025f, -0.01f, 0.025f), new Vector3(-S, 0f, S), 3);
        AddFinger(a, fingers, a.hand, "LeftIndex", new Vector3(-0.09f, 0f, 0.025f), new Vector3(-1f, 0f, 0f), 3);
        AddFinger(a, fingers, a.hand, "LeftMiddle", new Vector3(-0.095f, 0f, 0.005f), new Vector3(-c30, 0f, s30), 3);
        AddFinger(a, fingers, a.hand, "LeftRing", new Vector3(-0.09f, 0f, -0.015f), new Vector3(-1f, 0f, 0f), 2);
        var rightHand = Bone("RightHand", a.spine, new Vector3(0.65f, 0.3f, 0f),
                             Quaternion.AngleAxis(-60f, new Vector3(1f, 1f, 0f)));
        a.animator.bones[HumanBodyBones.RightHand] = rightHand;
        AddFinger(a, fingers, rightHand, "RightIndex", new Vector3(0.09f, 0f, 0.025f), new Vector3(1f, 0f, 0f), 3);
        return fingers;
    }

    static GesturecastFingers MakeFingers(GesturecastOscReceiver receiver)
    {
        var fingers = new GesturecastFingers { receiver = receiver };
        Call(fingers, "Start");
        return fingers;
    }

    static float[] FingersAtRest() { return Identity(FingerBoneNames.Length); }

    /// <summary>Set `bone`'s streamed rotation to `degrees` about the source axis `axis` (w, x, y, z).</summary>
    static void Turn(float[] pose, string bone, Vector3 axis, float degrees)
    {
        int k = Array.IndexOf(FingerBoneNames, bone);
        double half = degrees * Math.PI / 360.0;
        var unit = Direction(axis);
        pose[4 * k] = (float)Math.Cos(half);
        pose[4 * k + 1] = unit.x * (float)Math.Sin(half);
        pose[4 * k + 2] = unit.y * (float)Math.Sin(half);
        pose[4 * k + 3] = unit.z * (float)Math.Sin(half);
    }

    // the description and the rotations, as one message each or in two chunks, the second first
    static void SendFingerNames(OscServer server, int index, bool chunked)
    {
        int half = chunked ? FingerBoneNames.Length / 2 : 0;
        var second = new List<object> { index, index / 30f, FingerBoneNames.Length, half };
        for (int k = half; k < FingerBoneNames.Length; k++) second.Add(FingerBoneNames[k]);
        Send(server, "/gesturecast/skeleton/fingers", second.ToArray());
        if (!chunked) return;
        var first = new List<object> { index, index / 30f, FingerBoneNames.Length, 0 };
        for (int k = 0; k < half; k++) first.Add(FingerBoneNames[k]);
        Send(server, "/gesturecast/skeleton/fingers", first.ToArray());
    }

    static void SendFingers(OscServer server, int index, float[] pose, bool chunked)
    {
        int half = chunked ? FingerBoneNames.Length / 2 : 0;
        var second = new List<object> { index, index / 30f, half };
        for (int v = 4 * half; v < pose.Length; v++) second.Add(pose[v]);
        Send(server, "/gesturecast/fingers", second.ToArray());
        if (!chunked) return;
        var first = new List<object> { index, index / 30f, 0 };
        for (int v = 0; v < 4 * half; v++) first.Add(pose[v]);
        Send(server, "/gesturecast/fingers", first.ToArray());
    }

    /// <summary>A body frame (the arm raised `arm` degrees) and its fingers, then both components' LateUpdate.</summary>
    static void ShowFingers(OscServer server, GesturecastOscReceiver receiver, GesturecastFingers fingers, int index,
                            float arm, float[] pose)
    {
        SendFrame(server, index, ArmRaised(4, 2, arm), Positions(4), false);
        SendFingers(server, index, pose, false);
        Call(receiver, "LateUpdate");
        Call(fingers, "LateUpdate");
    }

    static Vector3 Pointing(Dictionary<string, Transform> f, string from, string to)
    {
        return Direction(f[to].position - f[from].position);
    }

    static Dictionary<string, Quaternion> LocalRotations(Dictionary<string, Transform> fingers)
    {
        var rotations = new Dictionary<string, Quaternion>();
        foreach (var pair in fingers) rotations[pair.Key] = pair.Value.localRotation;
        return rotations;
    }

    /// <summary>Whether the bones named in `only` (none: all) have the local rotations of `before`.</summary>
    static bool Unchanged(Dictionary<string, Transform> fingers, Dictionary<string, Quaternion> before,
                          params string[] only)
    {
        foreach (var pair in fingers)
        {
            bool checkedHere = only.Length == 0 || Array.IndexOf(only, pair.Key) >= 0;
            if (checkedHere && Quaternion.Angle(pair.Value.localRotation, before[pair.Key]) > 0.01f) return false;
        }
        return true;
    }

    static void FingerBones()
    {
        Section("finger bones (interpolation off)");
        var a = MakeAvatar(0f);
        var f = AddFingers(a);
        var rest = LocalRotations(f);
        OscServer server;
        var receiver = MakeReceiver(a, false, out server);
        var fingers = MakeFingers(receiver);
        SendSkeleton(server, 0, FourJoints);
        SendFrame(server, 0, Identity(4), Positions(4), false);
        SendFingers(server, 0, FingersAtRest(), false);
        Call(receiver, "LateUpdate");
        Call(fingers, "LateUpdate");
        Expect(fingers.FramesTaken == 0 && receiver.Assembler.MessagesRejected == 0,
               "finger rotations before their description are ignored, not rejected");
        SendFingerNames(server, 1, true);
        SendFrame(server, 1, Identity(4), Positions(4), false);
        SendFingers(server, 1, FingersAtRest(), true);
        Call(receiver, "LateUpdate");
        Call(fingers, "LateUpdate");
        Expect(fingers.BonesBound == 14 && fingers.FramesTaken == 1,
               "the description and the rotations are reassembled from chunks");
        var missing = new List<string>();
        foreach (var name in FingerBoneNames) if (!f.ContainsKey(name)) missing.Add(name);
        Expect(Logged("GesturecastFingers: 14 of 30 finger bones found on the avatar (missing: " +
                      string.Join(", ", missing.ToArray()) + ")") == 1,
               "the console names the 16 bones the avatar lacks, once");
        bool restNotIdentity = true;
        foreach (var q in rest.Values) restNotIdentity &= Quaternion.Angle(q, Quaternion.identity) > 10f;
        Expect(restNotIdentity && Unchanged(f, rest),
               "the streamed T-pose (identity) leaves every finger bone at its own rest");

        var pose = FingersAtRest();
        Turn(pose, "LeftIndexProximal", LeftFlex, 90f);
        Turn(pose, "LeftMiddleProximal", LeftFlex, 90f);
        Turn(pose, "RightIndexProximal", RightFlex, 90f);
        Turn(pose, "LeftThumbProximal", LeftThumbFlex, 90f);
        ShowFingers(server, receiver, fingers, 2, 0f, pose);
        Expect(Near(Pointing(f, "LeftIndexProximal", "LeftIndexIntermediate"), Down) &&
               Near(Pointing(f, "LeftIndexIntermediate", "LeftIndexDistal"), Down),
               "a left finger flexed 90 deg about the source's -Z bends down to the palm, the rest of it along: " +
               Pointing(f, "LeftIndexProximal", "LeftIndexIntermediate"));
        Expect(Near(Pointing(f, "RightIndexProximal", "RightIndexIntermediate"), Down),
               "a right one flexed about +Z bends down too: " + Pointing(f, "RightIndexProximal", "RightIndexIntermediate"));
        Expect(Near(Pointing(f, "LeftMiddleProximal", "LeftMiddleIntermediate"), Down),
               "a finger resting 30 deg forward bends straight down too, about the axis across it: " +
               Pointing(f, "LeftMiddleProximal", "LeftMiddleIntermediate"));
        Expect(Near(Pointing(f, "LeftThumbProximal", "LeftThumbIntermediate"), new Vector3(-0.5f, -S, -0.5f)),
               "the thumb flexes across and under the palm: " + Pointing(f, "LeftThumbProximal", "LeftThumbIntermediate"));
        Expect(Unchanged(f, rest, "LeftIndexIntermediate", "LeftIndexDistal", "LeftRingProximal", "LeftRingIntermediate"),
               "bones streamed as identity keep their rest local rotation");

        Turn(pose, "LeftIndexIntermediate", LeftFlex, 90f);
        ShowFingers(server, receiver, fingers, 3, 0f, pose);
        Expect(Near(Pointing(f, "LeftIndexIntermediate", "LeftIndexDistal"), new Vector3(1f, 0f, 0f)),
               "each bone turns relative to the previous one: the intermediate curls back under the palm: " +
               Pointing(f, "LeftIndexIntermediate", "LeftIndexDistal"));
        ShowFingers(server, receiver, fingers, 4, 90f, pose);
        Expect(Near(Pointing(f, "LeftIndexProximal", "LeftIndexIntermediate"), new Vector3(-1f, 0f, 0f)),
               "the fingers ride on the posed hand: with the arm raised 90 deg the flexed finger points to the left (-X): " +
               Pointing(f, "LeftIndexProximal", "LeftIndexIntermediate"));
        SendFingerNames(server, 30, false);
        ShowFingers(server, receiver, fingers, 30, 90f, pose);
        Expect(Logged("finger bones found on the avatar") == 1 && fingers.FramesTaken == 5,
               "the description resent every 30 frames is not reported again");
    }

    static void FingerPacketsMalformed()
    {
        Section("malformed finger messages");
        var a = MakeAvatar(0f);
        var f = AddFingers(a);
        OscServer server;
        var receiver = MakeReceiver(a, false, out server);
        var fingers = MakeFingers(receiver);
        SendSkeleton(server, 0, FourJoints);
        SendFingerNames(server, 0, false);
        var pose = FingersAtRest();
        Turn(pose, "LeftIndexProximal", LeftFlex, 40f);
        ShowFingers(server, receiver, fingers, 0, 0f, pose);
        var before = LocalRotations(f);
        int rejected = receiver.Assembler.MessagesRejected;
        float t = 1f / 30f, h = 0.5f;
        var tooMany = new List<object> { 1, t, 0 };
        for (int k = 0; k < 31; k++) tooMany.AddRange(new object[] { 1f, 0f, 0f, 0f });
        var tooManyNames = new List<object> { 1, t, 30, 0 };
        for (int k = 0; k < 31; k++) tooManyNames.Add("LeftThumbProximal");
        var malformed = new List<KeyValuePair<string, object[]>>();
        Action<object[]> rotations = args =>
            malformed.Add(new KeyValuePair<string, object[]>("/gesturecast/fingers", args));
        Action<object[]> names = args =>
            malformed.Add(new KeyValuePair<string, object[]>("/gesturecast/skeleton/fingers", args));
        rotations(new object[] { 1, t, 0 });                                       // no rotation
        rotations(new object[] { 1, t, 0, 1f, 0f, 0f });                           // a rotation of three values
        rotations(tooMany.ToArray());                                              // 31 bones (30 at most)
        rotations(new object[] { 1, t, int.MaxValue, 1f, 0f, 0f, 0f });            // first + count overflows
        rotations(new object[] { 1, t, -1, 1f, 0f, 0f, 0f });
        rotations(new object[] { 1, t, 29, 1f, 0f, 0f, 0f, 1f, 0f, 0f, 0f });      // past bone 30
        rotations(new object[] { -1, t, 0, 1f, 0f, 0f, 0f });                      // negative index
        rotations(new object[] { 1, float.NaN, 0, 1f, 0f, 0f, 0f });               // time not finite
        rotations(new object[] { 1, t, 0, float.NaN, 0f, 0f, 0f });
        rotations(new object[] { 1, t, 0, float.PositiveInfinity, 0f, 0f, 0f });
        rotations(new object[] { 1, t, 0, 3e30f, 3e30f, 0f, 0f });                 // squares overflow
        rotations(new object[] { 1, t, 0, h, h, h, -h, 2f, 0f, 0f, 0f });          // not a unit quaternion
        rotations(new object[] { 1, t, 0, 0f, 0f, 0f, 0f });
        rotations(new object[] { 1, t, 0, 1f, 0f, OscDataHandle.Truncated, 0f });  // a datagram cut short
        names(new object[] { 1, t, 30, 0 });                                       // no name
        names(tooManyNames.ToArray());                                             // 31 names
        names(new object[] { 1, t, int.MaxValue, 0, "LeftThumbProximal" });        // huge bone count
        names(new object[] { 1, t, 31, 0, "LeftThumbProximal" });
        names(new object[] { 1, t, 0, 0, "LeftThumbProximal" });
        names(new object[] { 1, t, 30, int.MaxValue, "LeftThumbProximal" });      // first + count overflows
        names(new object[] { 1, t, 30, 29, "RightLittleIntermediate", "RightLittleDistal" }); // past bone 30
        names(new object[] { -1, t, 30, 0, "LeftThumbProximal" });
        names(new object[] { 1, float.PositiveInfinity, 30, 0, "LeftThumbProximal" });
        names(new object[] { 1, t, 30, 0, "LeftHand" });                           // not a finger bone
        names(new object[] { 1, t, 30, 0, "leftThumbProximal" });                  // names are exact
        names(new object[] { 1, t, 30, 0, "" });
        names(new object[] { 1, t, 30, 0, new string('x', 5000) });
        names(new object[] { 1, t, 2, 0, "LeftIndexProximal", "LeftIndexProximal" }); // one bone twice
        names(new object[] { 1, t, 30, 0, OscDataHandle.Truncated });
        foreach (var message in malformed) Send(server, message.Key, message.Value);
        Call(receiver, "LateUpdate");
        Call(fingers, "LateUpdate");
        Expect(!server.LoopEnded, "no finger callback threw: OscJack's receive loop would still be running");
        Expect(receiver.Assembler.MessagesRejected - rejected == malformed.Count,
               "each malformed finger message is rejected and counted: " + (receiver.Assembler.MessagesRejected - rejected) +
               " of " + malformed.Count);
        Expect(Unchanged(f, before) && fingers.BonesBound == 14 && fingers.FramesTaken == 1,
               "and none of them changed a finger or the description");
        Turn(pose, "LeftIndexProximal", LeftFlex, 90f);
        ShowFingers(server, receiver, fingers, 2, 0f, pose);
        Expect(Near(Pointing(f, "LeftIndexProximal", "LeftIndexIntermediate"), Down),
               "the next good finger message is applied");
    }

    static void FingerTiming()
    {
        Section("fingers in step with the body at 144 Hz, and a restart");
        var a = MakeAvatar(0f);
        var f = AddFingers(a);
        var armRest = a.upper.rotation;
        var indexRest = f["LeftIndexProximal"].localRotation;
        OscServer server;
        var receiver = MakeReceiver(a, true, out server);
        var fingers = MakeFingers(receiver);
        Func<float> flexion = () => Quaternion.Angle(indexRest, f["LeftIndexProximal"].localRotation);
        // the arm turns 2 deg a frame and the index flexes 3 deg a frame; frames arrive 5 ms after their time
        int next = 0;
        float worst = 0f, smallest = float.MaxValue, largest = 0f, previous = 0f;
        for (int n = 0; n < 144; n++)
        {
            float now = n / 144f;
            while (next / 30f + 0.005f <= now)
            {
                if (next % 30 == 0)
                {
                    SendSkeleton(server, next, FourJoints);
                    SendFingerNames(server, next, false);
                }
                var pose = FingersAtRest();
                Turn(pose, "LeftIndexProximal", LeftFlex, 3f * next);
                SendFrame(server, next, ArmRaised(4, 2, 2f * next), Positions(4), false);
                SendFingers(server, next, pose, false);
                next++;
            }
            Time.unscaledTimeAsDouble = now;
            Call(receiver, "LateUpdate");
            Call(fingers, "LateUpdate");
            float flexed = flexion();
            if (now > 3f / 30f)
            {
                worst = Math.Max(worst, Math.Abs(flexed - 1.5f * ArmAngle(a, armRest)));
                smallest = Math.Min(smallest, flexed - previous);
                largest = Math.Max(largest, flexed - previous);
            }
            previous = flexed;
        }
        Expect(worst < 0.05f, "the fingers are shown at the body's playback time: flexion 1.5 x the arm's angle on every " +
               "frame, within " + worst + " deg");
        float mean = 90f / 144f;
        Expect(smallest > 0.5f * mean && largest < 1.5f * mean,
               "and move on every 144 Hz frame, by " + smallest + ".." + largest + " deg (" + mean + " expected)");

        // gesturecast restarts: description and frame 0 again, the index flexed 10 deg
        float t0 = next / 30f + 2f;
        SendSkeleton(server, 0, FourJoints);
        SendFingerNames(server, 0, false);
        var restarted = FingersAtRest();
        Turn(restarted, "LeftIndexProximal", LeftFlex, 10f);
        Time.unscaledTimeAsDouble = t0;
        ShowFingers(server, receiver, fingers, 0, 0f, restarted);
        Expect(Math.Abs(flexion() - 10f) < 0.01f && receiver.Assembler.Generation == 1,
               "a restarted stream's fingers are shown at once: " + flexion() + " deg");
        for (int k = 1; k <= 5; k++)
        {
            Turn(restarted, "LeftIndexProximal", LeftFlex, 10f + 3f * k);
            Time.unscaledTimeAsDouble = t0 + k / 30f;
            ShowFingers(server, receiver, fingers, k, 0f, restarted);
        }
        Expect(Math.Abs(flexion() - 22f) < 0.01f,
               "and followed, one frame behind as the body (22 deg shown of 25 received): " + flexion() + " deg");
    }
}
