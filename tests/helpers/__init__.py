"""Helpers the tests share: independent decoders, stand-in devices, chunked feeding, prerequisites, the test
recordings (data), a training take synthesised at test time (corpus) and the browser driver (browser)."""
