"""The benchmark behind `gesturecast bench`: what one streaming frame costs, part by part, on one thread.

Per frame (numpy fp32 and int8, torch fp32, onnxruntime fp32 step backends): audio features, speech-encoder
step, generator step, decoding (features -> joints, FK), retargeting and publishing (raw OSC + VMC encoded and
sent to a local UDP socket), each p50/p99, plus the whole frame through the real StreamingGenerator/Engine
path (frame_costs.py); batched model steps for B streams and whole frames of B avatars in one process, the path
of `stream --avatars`, which the streams targets count (batching.py); launch-to-first-pose and RSS of a fresh
process (launch.py); offline generation throughput (offline.py). run.py runs them all, targets.py holds the
targets they are checked against and report.py prints the result. A config name (small, paper, a TOML) gets
random weights on the procedural humanoid skeleton (inputs.py): costs do not depend on the weights' values, and
the output says they are random. `--skeleton zeggs` instead times the whole `gesturecast stream --fast` command
(WAV in, every publisher, with and without `--record`) on a ZEGGS-shaped model (zeggs.py) and the recorder alone
(end_to_end.py).
"""
