"""BVH reader/writer: real files round-trip, FK agrees with an independent matrix FK, bad files fail clearly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gesturecast.model.core.errors import InputFileError
from gesturecast.model.geometry.bvh import read_bvh, write_bvh
from gesturecast.model.geometry.rotations import quat_to_matrix
from gesturecast.model.geometry.skeleton import Motion, Skeleton

REAL_FILES = {
    "bvh/test_mocapbank.bvh": (19, 455),
    "bvh/test_freebvh.bvh": (55, 69),
}

# A small file exercising the awkward parts: interleaved channel order, 6 channels on a non-root joint,
# a position-only joint, a joint without channels, braces on the same line, tabs, several spaces,
# scientific notation, and a Frames count that disagrees with the data (3 declared, 2 present).
SMALL = (
    "HIERARCHY\n"
    "ROOT root\n"
    "{\n"
    "\tOFFSET 1 2 3\n"
    "\tCHANNELS 6 Zrotation Xposition Yrotation  Yposition Xrotation Zposition\n"
    "\tJOINT mid\n"
    "\t{\n"
    "\t\tOFFSET\t0\t10\t0\n"
    "\t\tCHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation\n"
    "\t\tJOINT posonly\n"
    "\t\t{\n"
    "\t\t\tOFFSET 0 5 0\n"
    "\t\t\tCHANNELS 3 Xposition Yposition Zposition\n"
    "\t\t\tEnd Site\n"
    "\t\t\t{\n"
    "\t\t\t\tOFFSET 0 1 0\n"
    "\t\t\t}\n"
    "\t\t}\n"
    "\t}\n"
    "\tJOINT norot {\n"
    "\t\tOFFSET 1 0 0\n"
    "\t\tEnd Site { OFFSET 0 0 1 }\n"
    "\t}\n"
    "}\n"
    "MOTION\n"
    "Frames:   3\n"
    "Frame Time:\t4.1666667e-02\n"
    "10 1.5e1 -20 7 3E1 -2 0.5 0.25 -1 45 -30 60 1 2 3\n"
    "-10\t0 5  0   0 0 1 1 1 0 0 90 -1 -2 -3\n"
)
SMALL_DATA_LINES = (28, 29)


def _write(tmp_path: Path, text: str, name: str = "take.bvh", newline: str = "\n") -> Path:
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode())
    return path


def _raw_frames(path: Path) -> np.ndarray:
    """The data lines after 'Frame Time' parsed with numpy (independent of the reader's data parsing)."""
    lines = path.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip().lower().startswith("frame time")) + 1
    return np.array([line.split() for line in lines[start:] if line.strip()], dtype=np.float64)


def _independent_fk(path: Path, skeleton: Skeleton) -> np.ndarray:
    """World joint positions with 4x4 matrices built from scipy's from_euler on the raw channel values."""
    raw = _raw_frames(path)
    frames = raw.shape[0]
    world: list[np.ndarray] = []
    column = 0
    for j, names in enumerate(skeleton.channels):
        values = raw[:, column : column + len(names)]
        column += len(names)
        local = np.tile(np.eye(4), (frames, 1, 1))
        local[:, :3, 3] = skeleton.offsets[j]
        rot = [(c[0], values[:, k]) for k, c in enumerate(names) if c.endswith("rotation")]
        if rot:
            order = "".join(a for a, _ in rot)
            local[:, :3, :3] = Rotation.from_euler(order, np.stack([v for _, v in rot], 1), degrees=True).as_matrix()
        for k, c in enumerate(names):
            if c.endswith("position"):
                local[:, "XYZ".index(c[0]), 3] = values[:, k]
        parent = skeleton.parents[j]
        world.append(local if parent < 0 else world[parent] @ local)
    return np.stack([m[:, :3, 3] for m in world], axis=1)


def _assert_round_trip(motion: Motion, tmp_path: Path) -> None:
    """Writing `motion` and reading it back gives the same skeleton and poses, and leaves one file."""
    out = tmp_path / "copy.bvh"
    write_bvh(out, motion)
    again = read_bvh(out)
    assert again.skeleton.names == motion.skeleton.names
    assert again.skeleton.parents == motion.skeleton.parents
    assert again.skeleton.channels == motion.skeleton.channels
    assert len(again.skeleton.end_sites) == len(motion.skeleton.end_sites)
    np.testing.assert_allclose(again.skeleton.offsets, motion.skeleton.offsets, atol=1e-6)
    np.testing.assert_allclose(again.positions, motion.positions, atol=1e-4)
    np.testing.assert_allclose(quat_to_matrix(again.rotations), quat_to_matrix(motion.rotations), atol=1e-4)
    np.testing.assert_allclose(again.world()[1], motion.world()[1], atol=1e-4)
    assert again.fps == motion.fps
    assert list(tmp_path.iterdir()) == [out]


@pytest.mark.parametrize("name", sorted(REAL_FILES))
def test_real_file_round_trip(data_dir: Path, tmp_path: Path, name: str) -> None:
    joints, frames = REAL_FILES[name]
    motion = read_bvh(data_dir / name)
    assert motion.skeleton.num_joints == joints and motion.num_frames == frames and motion.fps == 30.0
    _assert_round_trip(motion, tmp_path)


@pytest.mark.parametrize("name", sorted(REAL_FILES))
def test_fk_matches_independent_matrix_fk(data_dir: Path, name: str) -> None:
    motion = read_bvh(data_dir / name)
    np.testing.assert_allclose(motion.world()[1], _independent_fk(data_dir / name, motion.skeleton), atol=1e-3)


def test_zeggs_facts(zeggs_dir: Path, tmp_path: Path) -> None:
    """The format a user trains on: 75 joints incl. fingers and ...End joints, 2065 frames at 30 fps."""
    path = zeggs_dir / "067_Speech_2_x_1_0.bvh"
    motion = read_bvh(path)
    assert motion.skeleton.num_joints == 75 and motion.num_frames == 2065 and motion.fps == 30.0
    _assert_round_trip(motion, tmp_path)
    np.testing.assert_allclose(motion.world()[1], _independent_fk(path, motion.skeleton), atol=1e-3)
    skeleton = motion.skeleton
    assert skeleton.names[0] == "Hips" and skeleton.channels[0][:3] == ("Xposition", "Yposition", "Zposition")
    assert all(cs[-3:] == ("Zrotation", "Yrotation", "Xrotation") for cs in skeleton.channels)
    assert sum(len(cs) for cs in skeleton.channels) == 228
    assert motion.duration == pytest.approx(68.83, abs=0.01)
    assert motion.positions[0, 0, 1] == pytest.approx(87.304039)


def test_small_file_values_tabs_crlf_sci_and_frames_warning(tmp_path: Path) -> None:
    for newline in ("\n", "\r\n"):
        path = _write(tmp_path, SMALL, newline=newline)
        with pytest.warns(UserWarning, match="3 frames"):
            motion = read_bvh(path)
        skeleton = motion.skeleton
        assert skeleton.names == ("root", "mid", "posonly", "norot")
        assert skeleton.parents == (-1, 0, 1, 0)
        assert skeleton.channels[3] == () and len(skeleton.end_sites) == 2
        assert motion.num_frames == 2 and motion.fps == pytest.approx(24.0, abs=1e-5)
        np.testing.assert_allclose(motion.positions[0, 0], [15.0, 7.0, -2.0])
        np.testing.assert_allclose(motion.positions[:, 1], [[0.5, 0.25, -1.0], [1.0, 1.0, 1.0]])
        np.testing.assert_allclose(motion.positions[:, 2], [[1, 2, 3], [-1, -2, -3]])
        np.testing.assert_allclose(motion.positions[:, 3], [[1, 0, 0], [1, 0, 0]])
        expected_root = Rotation.from_euler("ZYX", [10, -20, 30], degrees=True).as_matrix()
        np.testing.assert_allclose(quat_to_matrix(motion.rotations[0, 0]), expected_root, atol=1e-12)
        expected_mid = Rotation.from_euler("XYZ", [0, 0, 90], degrees=True).as_matrix()
        np.testing.assert_allclose(quat_to_matrix(motion.rotations[1, 1]), expected_mid, atol=1e-12)
        np.testing.assert_allclose(motion.world()[1], _independent_fk(path, skeleton), atol=1e-9)


def test_small_file_write_keeps_layout(tmp_path: Path) -> None:
    with pytest.warns(UserWarning):
        motion = read_bvh(_write(tmp_path, SMALL))
    out = tmp_path / "out.bvh"
    write_bvh(out, motion, precision=8)
    again = read_bvh(out)
    assert again.skeleton.channels == motion.skeleton.channels
    assert again.skeleton.end_sites == motion.skeleton.end_sites
    np.testing.assert_allclose(again.world()[1], motion.world()[1], atol=1e-6)
    np.testing.assert_allclose(again.fps, 24.0, atol=1e-5)


def _error(path: Path) -> InputFileError:
    with pytest.raises(InputFileError) as info:
        read_bvh(path)
    assert str(info.value).startswith(f"{path}:{info.value.line}: ")
    return info.value


def test_truncated_data_line(tmp_path: Path) -> None:
    error = _error(_write(tmp_path, SMALL[: SMALL.rindex(" 1 1 1")]))
    assert error.line == SMALL_DATA_LINES[1] and "truncated" in error.problem


def test_truncated_hierarchy(tmp_path: Path) -> None:
    text = SMALL[: SMALL.index("\tJOINT norot")]
    error = _error(_write(tmp_path, text))
    assert error.line == text.count("\n") and "truncated" in error.problem


def test_wrong_channel_count(tmp_path: Path) -> None:
    lines = SMALL.splitlines()
    lines[SMALL_DATA_LINES[0] - 1] += " 4"
    error = _error(_write(tmp_path, "\n".join(lines) + "\n"))
    assert error.line == SMALL_DATA_LINES[0] and "16 values, expected 15" in error.problem


def test_non_numeric_value(tmp_path: Path) -> None:
    error = _error(_write(tmp_path, SMALL.replace("-1 -2 -3", "-1 abc -3")))
    assert error.line == SMALL_DATA_LINES[1] and "'abc'" in error.problem


@pytest.mark.parametrize("bad", ["nan", "inf", "-Infinity"])
def test_non_finite_value(tmp_path: Path, bad: str) -> None:
    error = _error(_write(tmp_path, SMALL.replace("0.5 0.25", f"0.5 {bad}")))
    assert error.line == SMALL_DATA_LINES[0] and "not finite" in error.problem


def test_non_bvh_files(tmp_path: Path) -> None:
    assert "not a BVH file" in _error(_write(tmp_path, "hello world\n", "a.bvh")).problem
    binary = tmp_path / "b.bvh"
    binary.write_bytes(b"RIFF\x00\x00\x00\x00WAVEfmt ")
    assert _error(binary).line == 1
    assert _error(_write(tmp_path, "", "empty.bvh")).line == 1


def test_header_errors(tmp_path: Path) -> None:
    bad_channel = _error(_write(tmp_path, SMALL.replace("CHANNELS 3 Xposition", "CHANNELS 3 Wposition")))
    assert bad_channel.line == 13 and "Wposition" in bad_channel.problem
    partial = _error(_write(tmp_path, SMALL.replace("CHANNELS 3 Xposition Yposition", "CHANNELS 2 Yposition")))
    assert partial.line == 13
    bad_time = _error(_write(tmp_path, SMALL.replace("4.1666667e-02", "0")))
    assert bad_time.line == 27
    no_frames = _error(_write(tmp_path, SMALL[: SMALL.index("10 1.5e1")]))
    assert "no frame data" in no_frames.problem


def test_write_replaces_atomically(tmp_path: Path) -> None:
    with pytest.warns(UserWarning):
        motion = read_bvh(_write(tmp_path, SMALL, "in.bvh"))
    out = tmp_path / "out.bvh"
    out.write_text("old")
    write_bvh(out, motion)
    assert out.read_text().startswith("HIERARCHY")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.bvh", "out.bvh"]
