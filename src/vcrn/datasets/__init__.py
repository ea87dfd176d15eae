"""Stereo dataset readers (KITTI odometry, EuRoC/ASL), trajectory file formats and the SPS model file."""

from __future__ import annotations

from pathlib import Path

from vcrn.datasets.asl import AslDataset, is_asl
from vcrn.datasets.base import StereoDataset, StereoFrame
from vcrn.datasets.kitti import KittiDataset, is_kitti
from vcrn.errors import InputError

__all__ = ["AslDataset", "KittiDataset", "StereoDataset", "StereoFrame", "open_dataset"]


def open_dataset(path: str | Path) -> StereoDataset:
    """Open a KITTI or ASL/EuRoC folder, recognised by its layout."""
    path = Path(path)
    if not path.is_dir():
        raise InputError(f"{path}: dataset folder not found")
    if is_asl(path):
        return AslDataset(path)
    if is_kitti(path):
        return KittiDataset(path)
    raise InputError(f"{path}: not a KITTI (image_0|image_l, calib.txt) or ASL (mav0/cam0) folder")
