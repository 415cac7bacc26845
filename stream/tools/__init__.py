"""Tools around a live stream: the benchmark and the monitor."""
