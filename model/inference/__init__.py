"""Running a trained model: the pretrained-model loader and every step backend (numpy fp32, torch int8,
ONNX export and runtime)."""
