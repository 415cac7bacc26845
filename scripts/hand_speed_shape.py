"""How the hand speed of BVH takes is shaped: its median against its mean, the share of near-still frames, and the
speed peaks per second with their width at half height. These tell a train of short sharp strokes between dead
holds from a person's motion, which the mean speed of the human-likeness table does not.

    python scripts/hand_speed_shape.py ../shared/data/zeggs/067_Speech_2_x_1_0.bvh generated.bvh

The speed is the table's (both wrists in the body frame, averaged; the first 2 s skipped: model/features/humanlike.py).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.signal import find_peaks, peak_widths

from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.evaluation.reference import centimetres_per_unit
from gesturecast.model.features.humanlike import FPS, body_track, wrist_speed
from gesturecast.model.geometry.bvh import read_bvh

#: A frame is near-still below this mean wrist speed (cm/s).
STILL_CM_S = 10.0
#: A speed peak must rise this far (cm/s) above its surroundings and lie this far (s) from the next one.
PEAK_PROMINENCE, PEAK_DISTANCE_S = 15.0, 0.2


def speed_shape(speed: np.ndarray, fps: float = FPS) -> dict[str, float]:
    """Mean, median, near-still share (%), peaks per second and median peak width at half height (s) of a speed
    curve (T,) in cm/s."""
    peaks, _ = find_peaks(speed, prominence=PEAK_PROMINENCE, distance=max(1, round(PEAK_DISTANCE_S * fps)))
    widths = peak_widths(speed, peaks, rel_height=0.5)[0] / fps if len(peaks) else np.zeros(1)
    return {
        "mean": float(np.mean(speed)),
        "median": float(np.median(speed)),
        "still_percent": float(100.0 * np.mean(speed < STILL_CM_S)),
        "peaks_per_s": float(len(peaks) * fps / len(speed)),
        "peak_width_s": float(np.median(widths)),
    }


def take_speed(path: Path) -> np.ndarray:
    """The mean wrist speed (T,) in cm/s of a BVH take, as the human-likeness table measures it."""
    motion = read_bvh(path)
    return wrist_speed(body_track(motion, centimetres_per_unit(motion)))


def main() -> int:
    """Print one row per take."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("takes", nargs="+", type=Path, help="BVH files")
    args = parser.parse_args()
    try:
        rows = [(path.name, speed_shape(take_speed(path))) for path in args.takes]
    except GesturecastError as error:
        print(f"hand_speed_shape: {error}", file=sys.stderr)
        return 2
    print(f"{'take':<36}{'mean':>8}{'median':>8}{'still %':>9}{'peaks/s':>9}{'width s':>9}  (cm/s; still < 10)")
    for name, s in rows:
        print(
            f"{name[:35]:<36}{s['mean']:>8.1f}{s['median']:>8.1f}{s['still_percent']:>9.1f}"
            f"{s['peaks_per_s']:>9.2f}{s['peak_width_s']:>9.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
