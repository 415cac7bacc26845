"""Human-likeness statistics of procedural takes, averaged per style label, and their printed table.

The statistics are those of `gesturecast.model.features.humanlike`, with pauses found in each take's own audio
by `energy_pauses`, exactly as for real mocap, so the corpus can be compared with a real take on the same scale.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import soundfile as sf

from gesturecast.model.features.humanlike import STATISTICS, energy_pauses, humanlike_statistics
from gesturecast.model.geometry.bvh import read_bvh
from gesturecast.model.geometry.skeleton import Motion

#: File `synthesize_corpus` writes with the mean statistics per style label.
STATISTICS_FILE = "statistics.json"


def take_statistics(motion: Motion, audio: np.ndarray, sr: int) -> dict[str, float]:
    """The human-likeness statistics of one take, pauses from its audio (pause drops also as counts)."""
    pauses = energy_pauses(np.asarray(audio, dtype=np.float32), sr)
    stats = humanlike_statistics(motion, pauses)
    stats["pauses_dropped"] = 0.0 if np.isnan(stats["pause_drops"]) else stats["pause_drops"] * stats["pauses_counted"]
    return stats


def mean_statistics(rows: list[dict[str, float]]) -> dict[str, float]:
    """Mean of each statistic over takes; pause drops pooled over all counted pauses."""
    means = {key: float(np.mean([r[key] for r in rows])) for key in STATISTICS if key != "pause_drops"}
    counted = sum(r["pauses_counted"] for r in rows)
    means["pause_drops"] = sum(r["pauses_dropped"] for r in rows) / counted if counted else float("nan")
    means["pauses_counted"] = float(counted)
    means["takes"] = float(len(rows))
    return {key: means[key] for key in (*STATISTICS, "pauses_counted", "takes")}


def statistics_by_label(rows: dict[str, list[dict[str, float]]]) -> dict[str, dict[str, float]]:
    """{label: mean statistics} for takes grouped by style label."""
    return {label: mean_statistics(takes) for label, takes in rows.items() if takes}


def format_table(columns: dict[str, dict[str, float]]) -> str:
    """A plain-text table: one row per statistic, one column per style (or reference)."""
    keys = [*STATISTICS, "pauses_counted"]
    width = max(len(k) for k in keys) + 2
    header = "statistic".ljust(width) + "".join(f"{name:>11}" for name in columns)
    lines = [header, "-" * len(header)]
    for key in keys:
        cells = "".join(f"{c.get(key, float('nan')):>11.2f}" for c in columns.values())
        lines.append(key.ljust(width) + cells)
    return "\n".join(lines)


def corpus_statistics(folder: str | Path, manifest: str = "synth_manifest.json") -> dict[str, dict[str, float]]:
    """Mean statistics per style label of a corpus folder written by `gesturecast synth`."""
    folder = Path(folder)
    takes = json.loads((folder / manifest).read_text())["takes"]
    rows: dict[str, list[dict[str, float]]] = {}
    for name, entry in takes.items():
        audio, sr = sf.read(folder / f"{name}.wav", dtype="float32")
        rows.setdefault(entry["style_label"], []).append(take_statistics(read_bvh(folder / f"{name}.bvh"), audio, sr))
    return statistics_by_label(rows)
