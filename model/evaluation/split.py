"""The test split: the takes of a prepared folder with the ground truth its source synth corpus describes, and
each take's exemplar (the nearest other take in style space)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.json_file import read_json
from gesturecast.model.evaluation.region import in_region
from gesturecast.model.inference.pretrained import PretrainedModel
from gesturecast.model.synth.corpus import MANIFEST as SYNTH_MANIFEST
from gesturecast.model.synth.style import AXES, PRESETS
from gesturecast.model.training.dataset import PreparedData


@dataclass(frozen=True)
class EvalTake:
    """One test take: prepared features (raw, unnormalised), its ground-truth style and source files."""

    name: str
    label: str
    style: np.ndarray
    in_region: bool
    audio: np.ndarray
    truth: np.ndarray
    wav: Path
    bvh: Path
    group: int


def _synth_manifest(corpus: Path) -> dict[str, Any]:
    """The takes of a synth corpus's manifest, with a clear error for a folder that is not one."""
    path = corpus / SYNTH_MANIFEST
    if not path.is_file():
        raise InputFileError(corpus, f"not a `gesturecast synth` corpus (no {SYNTH_MANIFEST})")
    manifest = read_json(path)
    if not isinstance(manifest, dict) or not isinstance(manifest.get("takes"), dict):
        raise InputFileError(path, "no 'takes' object")
    return manifest["takes"]


def load_split(
    data_dir: str | Path, corpus_dir: str | Path, region: list[tuple[str, str, float]], group: int = 0, prefix: str = ""
) -> list[EvalTake]:
    """The takes of a prepared split that its source synth corpus describes (mirrored copies are skipped)."""
    data, corpus = PreparedData.load(data_dir), Path(corpus_dir)
    takes = _synth_manifest(corpus)
    out = []
    for take in data.takes:
        entry = takes.get(take.name)
        if entry is None:
            continue
        style = {a: float(entry["style"][a]) for a in AXES}
        out.append(
            EvalTake(
                prefix + take.name,
                str(entry["style_label"]),
                np.array([style[a] for a in AXES]),
                in_region(style, region),
                take.audio,
                take.motion,
                corpus / f"{take.name}.wav",
                corpus / f"{take.name}.bvh",
                group,
            )
        )
    if not out:
        raise InputFileError(data.root, f"none of its takes is in {corpus / SYNTH_MANIFEST} (was it prepared from it?)")
    return out


def check_compatible(model: PretrainedModel, data_dir: str | Path) -> None:
    """Refuse a split prepared with another skeleton or feature layout than the model's."""
    manifest = PreparedData.load(data_dir).manifest
    if manifest["layout"] != model.layout.to_dict() or manifest["skeleton"]["names"] != list(model.skeleton.names):
        raise InputFileError(
            Path(data_dir),
            "prepared with another skeleton or feature layout than the model (prepare it with the model's config)",
        )


def choose_exemplars(takes: Sequence[EvalTake]) -> list[int]:
    """For each take, the nearest other take in style space of the same corpus: among those with the same preset
    label when there are any, else among all (for 'random' and 'custom' styles)."""
    chosen = []
    for i, take in enumerate(takes):
        others = [j for j, t in enumerate(takes) if j != i and t.group == take.group] or [
            j for j in range(len(takes)) if j != i
        ]
        if not others:
            raise GesturecastError("evaluation needs at least two test takes (an exemplar must come from another take)")
        same = [j for j in others if take.label in PRESETS and takes[j].label == take.label]
        pool = same or others
        chosen.append(min(pool, key=lambda j: (float(np.linalg.norm(takes[j].style - take.style)), j)))
    return chosen
