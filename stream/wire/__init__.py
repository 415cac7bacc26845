"""What goes on the wire: the frame every publisher receives, OSC/VMC encoders and publishers, and the
WebSocket protocol and server."""
