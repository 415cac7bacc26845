// The face part of the check program (ReceiverCheck.cs): /gesturecast/face messages, as gesturecast sends them,
// set a stub SkinnedMeshRenderer's blendshapes through the receiver's name map; names the stream or the mesh
// lacks are skipped; malformed face messages are rejected and counted, never thrown out of the callback.

using System;
using System.Collections.Generic;
using Gesturecast;
using OscJack;
using UnityEngine;

static partial class ReceiverCheck
{
    static readonly string[] FaceNames = { "aa", "ih", "ou", "ee", "oh", "blink", "lookUp", "lookDown", "lookLeft", "lookRight", "mouthOpen" };

    static object[] FaceMessage(int index, float[] values)
    {
        var args = new List<object> { index, index / 30f };
        for (int k = 0; k < FaceNames.Length; k++) { args.Add(FaceNames[k]); args.Add(values[k]); }
        return args.ToArray();
    }

    static void FaceBlendShapes()
    {
        Section("face blendshapes");
        var a = MakeAvatar(0f);
        var mesh = new Mesh();
        mesh.blendShapeNames.AddRange(new[] { "Neutral", "A", "I", "U", "E", "O", "Blink", "LookUp", "LookLeft", "Jaw" });
        var renderer = new SkinnedMeshRenderer { sharedMesh = mesh };
        OscServer server;
        var receiver = MakeReceiver(a, false, out server);
        receiver.faceRenderer = renderer;
        Expect(receiver.expressions.Count == 10 && receiver.expressions[0].blendShape == "A",
               "the default map names the VRM 0.x presets (aa -> A ... lookRight -> LookRight)");
        receiver.expressions.Add(new ExpressionBinding("mouthOpen", "Jaw", 0.5f));
        receiver.expressions.Add(new ExpressionBinding("smile", "Jaw", 1f));     // a channel the stream lacks
        receiver.expressions.Add(new ExpressionBinding("aa", "Fcl_MTH_A", 1f));  // a blendshape the mesh lacks

        var values = new float[] { 0.6f, 0f, 0.25f, 0f, 0f, 1f, 0.3f, 0f, 0f, 0.5f, 0.8f };
        Send(server, "/gesturecast/face", FaceMessage(0, values));
        Call(receiver, "LateUpdate");
        Func<string, float> weight = name => renderer.GetBlendShapeWeight(mesh.GetBlendShapeIndex(name));
        Expect(Math.Abs(weight("A") - 60f) < 1e-3f && Math.Abs(weight("U") - 25f) < 1e-3f && weight("Blink") == 100f,
               "values 0..1 become blendshape weights 0..100: A " + weight("A") + ", U " + weight("U"));
        Expect(Math.Abs(weight("LookUp") - 30f) < 1e-3f && weight("LookLeft") == 0f, "the gaze too: LookUp " + weight("LookUp"));
        Expect(Math.Abs(weight("Jaw") - 40f) < 1e-3f, "a binding's weight scales its value: mouthOpen 0.8 x 0.5 -> " + weight("Jaw"));
        Expect(weight("Neutral") == 0f && receiver.FaceMap.BlendShapesBound == 10,
               "unknown names are skipped: 10 of 13 bindings found, the rest untouched");
        Expect(Logged("10 of 13 face bindings found on the mesh (missing: LookDown, LookRight, Fcl_MTH_A)") == 1,
               "the console names the blendshapes the mesh lacks, once");

        int set = renderer.weightsSet;
        Call(receiver, "LateUpdate");
        Expect(renderer.weightsSet == set, "nothing is set again until a new face message comes");
        values[0] = 0.1f;
        Send(server, "/gesturecast/face", FaceMessage(1, values));
        Call(receiver, "LateUpdate");
        Expect(Math.Abs(weight("A") - 10f) < 1e-3f, "the newest face message is applied: A " + weight("A"));

        int rejected = receiver.Assembler.MessagesRejected;
        var huge = new List<object> { 2, 0.1f };
        for (int k = 0; k < 40; k++) { huge.Add("aa"); huge.Add(1f); }
        var malformed = new List<object[]>
        {
            new object[] { 2, 0.1f },                                  // no channel
            new object[] { 2, 0.1f, "aa" },                            // a name without its value
            huge.ToArray(),                                            // 40 channels (32 allowed)
            new object[] { -1, 0.1f, "aa", 1f },                       // negative index
            new object[] { 2, float.NaN, "aa", 1f },                   // time not finite
            new object[] { 2, 0.1f, "aa", float.NaN },
            new object[] { 2, 0.1f, "aa", float.PositiveInfinity },
            new object[] { 2, 0.1f, "aa", 1.5f },                      // outside 0..1
            new object[] { 2, 0.1f, "aa", -0.1f },
            new object[] { 2, 0.1f, "", 1f },                          // empty name
            new object[] { 2, 0.1f, new string('x', 65), 1f },         // name too long
            new object[] { 2, 0.1f, "aa", OscDataHandle.Truncated },   // a datagram cut short: the getter throws
        };
        foreach (var args in malformed) Send(server, "/gesturecast/face", args);
        Call(receiver, "LateUpdate");
        Expect(!server.LoopEnded, "no face callback threw: OscJack's receive loop would still be running");
        Expect(receiver.Assembler.MessagesRejected - rejected == malformed.Count,
               "each malformed face message is rejected and counted: " + (receiver.Assembler.MessagesRejected - rejected));
        Expect(Math.Abs(weight("A") - 10f) < 1e-3f && weight("Blink") == 100f, "and none of them changed a blendshape");
        values[0] = 0.9f;
        Send(server, "/gesturecast/face", FaceMessage(3, values));
        Call(receiver, "LateUpdate");
        Expect(Math.Abs(weight("A") - 90f) < 1e-3f, "the next good face message is applied: A " + weight("A"));
        receiver.faceRenderer = null;
        Send(server, "/gesturecast/face", FaceMessage(4, values));
        Call(receiver, "LateUpdate");
        Expect(!server.LoopEnded && Math.Abs(weight("A") - 90f) < 1e-3f, "without a face renderer the face is ignored");
    }
}
