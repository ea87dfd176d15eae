"""The common shape of a stereo dataset: lazily loaded frames, a camera, optional ground truth."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from vcrn.core.camera import StereoCamera, check_camera_bounds
from vcrn.core.trajectory import Trajectory
from vcrn.errors import InputError


@dataclass(frozen=True)
class StereoFrame:
    """One rectified stereo pair (grayscale uint8) with its index in the dataset and time (s)."""

    index: int
    timestamp: float
    left: np.ndarray
    right: np.ndarray


def load_gray(path: Path) -> np.ndarray:
    """Read an image as grayscale uint8; a missing or undecodable file is an ``InputError``."""
    if not path.is_file():
        raise InputError(f"{path}: image file not found")
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None or image.size == 0:
        raise InputError(f"{path}: cannot decode image (corrupt or truncated file)")
    return image


def dataset_camera(
    calib_path: Path, fx: float, fy: float, cx: float, cy: float, baseline: float, width: int, height: int
) -> StereoCamera:
    """The ``StereoCamera`` a calibration file gives; an ``InputError`` naming the file if its
    values are impossible or no real rig has them (``check_camera_bounds``)."""
    try:
        camera = StereoCamera(fx, fy, cx, cy, baseline, width, height)
        check_camera_bounds(camera)
    except ValueError as exc:
        raise InputError(f"{calib_path}: {exc}") from exc
    return camera


class StereoDataset:
    """Base class: subclasses fill ``camera``, ``timestamps`` and implement ``_load_pair``.

    ``ground_truth`` (or None) holds rectified left-camera poses ``T_world_cam`` in the dataset's
    own world frame, at the frame timestamps that it covers.
    """

    path: Path
    camera: StereoCamera
    timestamps: np.ndarray
    ground_truth: Trajectory | None = None

    def __len__(self) -> int:
        return len(self.timestamps)

    def __getitem__(self, index: int) -> StereoFrame:
        if not 0 <= index < len(self):
            raise IndexError(f"frame {index} out of range (dataset has {len(self)} frames)")
        left, right, left_path = self._load_pair(index)
        if left.shape != right.shape:
            raise InputError(
                f"{left_path}: left {left.shape[1]}x{left.shape[0]} and right "
                f"{right.shape[1]}x{right.shape[0]} images differ in size"
            )
        if left.shape != (self.camera.height, self.camera.width):
            raise InputError(
                f"{left_path}: image is {left.shape[1]}x{left.shape[0]} but the calibration says "
                f"{self.camera.width}x{self.camera.height}"
            )
        return StereoFrame(index, float(self.timestamps[index]), left, right)

    def __iter__(self) -> Iterator[StereoFrame]:
        for i in range(len(self)):
            yield self[i]

    def _load_pair(self, index: int) -> tuple[np.ndarray, np.ndarray, Path]:
        raise NotImplementedError

    def ground_truth_in_first_camera(self) -> Trajectory | None:
        """Ground truth expressed in the first ground-truth pose's camera frame (as VO estimates)."""
        return None if self.ground_truth is None else self.ground_truth.relative_to_first()
