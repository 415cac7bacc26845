"""Helpers the tests share: independent decoders, stand-in devices, chunked feeding, prerequisites."""
