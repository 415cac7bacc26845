"""The machine and process a bench run measured on: single-thread read bandwidth, CPU model, library versions,
and resident memory."""

from __future__ import annotations

import platform
import time
from pathlib import Path

import numpy as np


def read_bandwidth_gb_s(megabytes: int = 128, repeats: int = 7) -> float:
    """Single-thread memory read bandwidth now (median of summing a float32 array far larger than the L3):
    what bounds a batch-1 step, which reads every weight once per frame (docs/design.md, "Performance")."""
    data = np.ones(megabytes * 2**20 // 4, dtype=np.float32)
    timings = []
    for _ in range(repeats):
        start = time.perf_counter()
        data.sum()
        timings.append(time.perf_counter() - start)
    return data.nbytes / float(np.median(timings)) / 1e9


def cpu_name() -> str:
    """The CPU model as the OS names it."""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    return platform.processor() or platform.machine()


def library_versions() -> dict[str, str]:
    """Versions of the libraries that set the figures."""
    import torch

    versions = {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__}
    try:
        import onnxruntime

        versions["onnxruntime"] = onnxruntime.__version__
    except ImportError:
        versions["onnxruntime"] = "absent"
    return versions


def rss_mb() -> dict[str, float]:
    """Current and peak resident set size of this process (MB)."""
    fields = {}
    status = Path("/proc/self/status")
    if status.is_file():
        for line in status.read_text().splitlines():
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                fields[key] = float(value.split()[0]) / 1024.0
    if not fields:
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        fields = {"VmRSS": peak, "VmHWM": peak}
    return {"rss_mb": fields["VmRSS"], "peak_rss_mb": fields["VmHWM"]}
