"""Stereo dataset readers (KITTI odometry, EuRoC/ASL, ROS bags), trajectory file formats and the SPS
model file."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from vcrn.datasets.asl import AslDataset, is_asl
from vcrn.datasets.base import StereoDataset, StereoFrame
from vcrn.datasets.kitti import KittiDataset, is_kitti
from vcrn.errors import InputError

__all__ = ["AslDataset", "DatasetOptions", "KittiDataset", "StereoDataset", "StereoFrame", "open_dataset"]


@dataclass(frozen=True)
class DatasetOptions:
    """How to read a mission beyond its path: a bag's image topics and pairing tolerance, and a
    Kalibr camchain that replaces the mission's own calibration."""

    left_topic: str | None = None
    right_topic: str | None = None
    calib: Path | None = None
    pair_tolerance_s: float = 1e-3

    def open(self, path: str | Path) -> StereoDataset:
        """``open_dataset`` with these options."""
        return open_dataset(path, self.left_topic, self.right_topic, self.calib, self.pair_tolerance_s)


def open_dataset(
    path: str | Path,
    left_topic: str | None = None,
    right_topic: str | None = None,
    calib: Path | None = None,
    pair_tolerance_s: float = 1e-3,
) -> StereoDataset:
    """Open a KITTI or ASL/EuRoC folder or a ROS bag (a ``.bag`` file, a ROS 2 bag folder),
    recognised by its layout. Topics are for bags only; ``calib`` (a Kalibr camchain) for ASL
    folders and bags."""
    from vcrn.datasets.bag import BagDataset, is_bag  # rosbags is imported only for bags

    path = Path(path)
    if is_bag(path):
        return BagDataset(path, left_topic, right_topic, calib, pair_tolerance_s)
    if not path.exists():
        raise InputError(f"{path}: dataset folder or bag not found")
    if not path.is_dir():
        raise InputError(f"{path}: not a dataset folder or a ROS bag (.bag, or a folder with metadata.yaml)")
    if left_topic is not None or right_topic is not None:
        raise InputError(f"{path}: --left and --right are for ROS bags only")
    if is_asl(path):
        return AslDataset(path, calib)
    if calib is not None:
        raise InputError(f"{calib}: a Kalibr camchain is for ASL folders and ROS bags only")
    if is_kitti(path):
        return KittiDataset(path)
    raise InputError(
        f"{path}: not a KITTI (image_0|image_l, calib.txt) or ASL (mav0/cam0) folder, nor a ROS bag"
    )
