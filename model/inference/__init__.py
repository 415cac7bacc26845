"""Running a trained model: the pretrained-model loader, offline generation, and every step backend (numpy fp32,
torch int8, ONNX export and runtime) with the interface and factory they share."""
