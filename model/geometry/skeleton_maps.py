"""Skeleton maps (configs/skeletons/*.toml): which source joints make each Unity humanoid bone, read and checked.

A map names, for each HumanBodyBones bone, the source joint or the chain of source joints merged into it, the
source's units and axes, and how to find its T-pose; the Retargeter (retarget.py) turns it into bone rotations.

Map format (TOML): [source] units = "m"|"cm"|"mm"|"in", up and forward = "+x".."-z" (a right-handed
source); [tpose] mode = "rest" (the zero pose is a T-pose), "directions" (turn spine, arm and leg
bones to +Y, +-X, -Y) or "explicit" with [tpose.rotations] JOINT = [a, b, c] degrees in the joint's
BVH channel order (or [tpose] order); [bones] BONE = "Joint" or ["Joint", "ChildJoint", ...]; and
[optional_bones], used only when the skeleton has their joints (fingers).
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.core.humanoid_bones import HUMAN_BODY_BONES
from gesturecast.model.core.toml_file import parse_toml, read_toml_text
from gesturecast.model.geometry.units import METRES_PER_UNIT

MAP_PACKAGE = "gesturecast.configs"
MAP_FOLDER = "skeletons"
TPOSE_MODES = ("rest", "directions", "explicit")
AXES: Mapping[str, tuple[float, float, float]] = {
    "+x": (1.0, 0.0, 0.0),
    "-x": (-1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "+z": (0.0, 0.0, 1.0),
    "-z": (0.0, 0.0, -1.0),
}

Chains = tuple[tuple[str, tuple[str, ...]], ...]
EulerDegrees = tuple[tuple[str, tuple[float, float, float]], ...]


@dataclass(frozen=True)
class SkeletonMap:
    """A parsed skeleton map: humanoid bone -> source joint chain, source units and axes, T-pose rule.

    `optional_bones` are used when the skeleton has all their joints and skipped otherwise (fingers,
    which the model's skeleton drops). `tpose_rotations` are Euler degrees per joint ("explicit").
    """

    where: str
    bones: Chains
    optional_bones: Chains = ()
    scale: float = 0.01
    up: str = "+y"
    forward: str = "+z"
    tpose: str = "rest"
    tpose_order: str | None = None
    tpose_rotations: EulerDegrees = ()


def _check_keys(table: Mapping[str, Any], allowed: tuple[str, ...], where: str, section: str) -> None:
    """Reject keys a section may not hold, so a misspelt setting never silently falls back."""
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise InputFileError(where, f"[{section}]: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(allowed)}")


def _section(data: Mapping[str, Any], name: str, where: str, required: bool) -> dict[str, Any]:
    """A top-level table of the map (empty when optional and absent)."""
    if name not in data:
        if required:
            raise InputFileError(where, f"missing section [{name}]")
        return {}
    value = data[name]
    if not isinstance(value, dict):
        raise InputFileError(where, f"{name} must be a table [{name}]")
    return value


def _parse_chains(table: Mapping[str, Any], where: str, section: str) -> Chains:
    """Bone -> joint chain entries: a joint name, or a non-empty list of joint names (root side first)."""
    chains = []
    for bone, value in table.items():
        if bone not in HUMAN_BODY_BONES:
            close = [b for b in HUMAN_BODY_BONES if b.lower() == bone.lower() or bone.lower() in b.lower()]
            hint = f" (did you mean {', '.join(close[:3])}?)" if close else ""
            raise InputFileError(where, f"[{section}]: {bone!r} is not a Unity HumanBodyBones name{hint}")
        joints = (value,) if isinstance(value, str) else value
        if not isinstance(joints, (list, tuple)) or not joints or not all(isinstance(j, str) and j for j in joints):
            raise InputFileError(where, f"[{section}] {bone}: expected a joint name or a list of joint names")
        chains.append((bone, tuple(joints)))
    return tuple(chains)


def _parse_source(table: Mapping[str, Any], where: str) -> tuple[float, str, str]:
    """Scale to metres and the source's up and forward axes from [source]."""
    _check_keys(table, ("units", "up", "forward"), where, "source")
    units = table.get("units")
    if units not in METRES_PER_UNIT:
        raise InputFileError(where, f"[source] units must be one of {', '.join(METRES_PER_UNIT)}; got {units!r}")
    up, forward = table.get("up", "+y"), table.get("forward", "+z")
    for key, axis in (("up", up), ("forward", forward)):
        if axis not in AXES:
            raise InputFileError(where, f"[source] {key} must be one of {', '.join(AXES)}; got {axis!r}")
    if up[1] == forward[1]:
        raise InputFileError(where, f"[source] up {up} and forward {forward} must be different axes")
    return METRES_PER_UNIT[units], up, forward


def _parse_tpose(table: Mapping[str, Any], where: str) -> tuple[str, str | None, EulerDegrees]:
    """T-pose mode, optional Euler order and per-joint Euler degrees from [tpose]."""
    _check_keys(table, ("mode", "order", "rotations"), where, "tpose")
    mode = table.get("mode", "rest")
    if mode not in TPOSE_MODES:
        raise InputFileError(where, f"[tpose] mode must be one of {', '.join(TPOSE_MODES)}; got {mode!r}")
    order = table.get("order")
    if order is not None and not (isinstance(order, str) and re.fullmatch(r"[XYZ]{3}", order) and len(set(order)) == 3):
        raise InputFileError(where, f'[tpose] order must be three different letters of XYZ ("ZYX"); got {order!r}')
    rotations = table.get("rotations", {})
    if not isinstance(rotations, dict):
        raise InputFileError(where, "[tpose] rotations must be a table [tpose.rotations]")
    if (mode == "explicit") != bool(rotations):
        raise InputFileError(where, '[tpose.rotations] is required by mode = "explicit" and only allowed with it')
    parsed = []
    for joint, angles in rotations.items():
        if not (isinstance(angles, list) and len(angles) == 3 and all(isinstance(a, (int, float)) for a in angles)):
            raise InputFileError(where, f"[tpose.rotations] {joint}: expected three angles in degrees")
        parsed.append((joint, tuple(float(a) for a in angles)))
    return mode, order, tuple(parsed)


def parse_skeleton_map(text: str, where: str) -> SkeletonMap:
    """Parse a skeleton map's TOML text; `where` names the file in error messages."""
    data = parse_toml(text, where)
    _check_keys(data, ("source", "tpose", "bones", "optional_bones"), where, "top level")
    scale, up, forward = _parse_source(_section(data, "source", where, True), where)
    mode, order, rotations = _parse_tpose(_section(data, "tpose", where, False), where)
    bones = _parse_chains(_section(data, "bones", where, True), where, "bones")
    optional = _parse_chains(_section(data, "optional_bones", where, False), where, "optional_bones")
    named = [bone for bone, _ in bones + optional]
    twice = sorted({bone for bone in named if named.count(bone) > 1})
    if twice:
        raise InputFileError(where, f"bone(s) mapped twice: {', '.join(twice)}")
    joints = [joint for _, chain in bones + optional for joint in chain]
    shared = sorted({joint for joint in joints if joints.count(joint) > 1})
    if shared:
        raise InputFileError(where, f"source joint(s) used by more than one bone: {', '.join(shared)}")
    if "Hips" not in dict(bones):
        raise InputFileError(where, "[bones] must map Hips (the root of the humanoid)")
    return SkeletonMap(where, bones, optional, scale, up, forward, mode, order, rotations)


def shipped_skeleton_maps() -> list[str]:
    """Names of the skeleton maps shipped in the package (usable as `load_skeleton_map(name)`)."""
    folder = files(MAP_PACKAGE) / MAP_FOLDER
    return sorted(entry.name[:-5] for entry in folder.iterdir() if entry.name.endswith(".toml"))


def load_skeleton_map(name_or_path: str | os.PathLike[str]) -> SkeletonMap:
    """Load a skeleton map from a TOML path, or by the bare name of a shipped one ("zeggs", "humanoid")."""
    text = str(name_or_path)
    is_name = isinstance(name_or_path, str) and re.fullmatch(r"[A-Za-z0-9_-]+", text) is not None
    if is_name and not Path(text).is_file():
        resource = files(MAP_PACKAGE) / MAP_FOLDER / f"{text}.toml"
        if not resource.is_file():
            raise GesturecastError(f"no skeleton map named '{text}' (shipped: {', '.join(shipped_skeleton_maps())})")
        return parse_skeleton_map(resource.read_text(encoding="utf-8"), str(resource))
    path = Path(name_or_path)
    return parse_skeleton_map(read_toml_text(path), str(path))
