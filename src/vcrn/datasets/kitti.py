"""KITTI odometry folders: ``image_0``/``image_1`` (or ``image_l``/``image_r``), ``calib.txt``,
optional ``poses.txt`` and ``times.txt``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vcrn.datasets.base import StereoDataset, dataset_camera, load_gray
from vcrn.datasets.formats import KITTI_RATE_HZ, _load_rows, read_kitti_poses
from vcrn.errors import InputError

IMAGE_DIRS = (("image_0", "image_1"), ("image_l", "image_r"))
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".pgm", ".bmp")


def is_kitti(path: Path) -> bool:
    """A folder with ``calib.txt`` or a KITTI image folder pair."""
    return (path / "calib.txt").is_file() or any((path / a).is_dir() for a, _ in IMAGE_DIRS)


def read_kitti_calib(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """P0 and P1 (3x4) from ``calib.txt``; lines may carry ``P0:`` labels or none."""
    if not path.is_file():
        raise InputError(f"{path}: calibration file not found")
    try:
        text = path.read_text()
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text file ({exc.reason} at byte {exc.start})") from exc
    matrices: dict[str, np.ndarray] = {}
    unlabelled = []
    for n, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        label, _, rest = line.partition(":")
        values = rest if rest else label
        try:
            numbers = np.array([float(v) for v in values.split()])
        except ValueError as exc:
            raise InputError(f"{path}:{n}: not a row of numbers") from exc
        if len(numbers) != 12:
            continue
        if not np.all(np.isfinite(numbers)):
            raise InputError(f"{path}:{n}: NaN or infinite value in calibration")
        if rest:
            matrices[label.strip()] = numbers.reshape(3, 4)
        else:
            unlabelled.append(numbers.reshape(3, 4))
    if "P0" in matrices and "P1" in matrices:
        return matrices["P0"], matrices["P1"]
    if len(unlabelled) >= 2:
        return unlabelled[0], unlabelled[1]
    raise InputError(f"{path}: needs projection matrices P0 and P1 (12 numbers each)")


class KittiDataset(StereoDataset):
    """A KITTI odometry sequence folder."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        names = next(((a, b) for a, b in IMAGE_DIRS if (self.path / a).is_dir()), None)
        if names is None:
            raise InputError(f"{self.path}: no image_0/image_1 or image_l/image_r folders")
        left_name, right_name = names
        self.left_files = _images(self.path / left_name)
        right_dir = self.path / right_name
        if not right_dir.is_dir():
            raise InputError(f"{right_dir}: right image folder not found")
        right_by_name = {p.name: p for p in _images(right_dir)}
        missing = [p.name for p in self.left_files if p.name not in right_by_name]
        if missing:
            raise InputError(
                f"{right_dir}: no right image for {len(missing)} left images (first: {missing[0]})"
            )
        self.right_files = [right_by_name[p.name] for p in self.left_files]

        calib_path = self.path / "calib.txt"
        P0, P1 = read_kitti_calib(calib_path)
        for name, P in (("P0", P0), ("P1", P1)):
            if P[0, 0] <= 0 or P[1, 1] <= 0:
                raise InputError(
                    f"{calib_path}: {name} focal lengths must be positive, got fx={P[0, 0]:g}, fy={P[1, 1]:g}"
                )
        # Python floats: an overflow becomes inf (refused below) without a numpy warning on stderr
        baseline = (float(P0[0, 3]) - float(P1[0, 3])) / float(P1[0, 0])
        if baseline <= 0:
            raise InputError(f"{calib_path}: P1 gives a non-positive baseline ({baseline:.4f} m)")
        first = load_gray(self.left_files[0])
        self.camera = dataset_camera(
            calib_path, P0[0, 0], P0[1, 1], P0[0, 2], P0[1, 2], baseline, first.shape[1], first.shape[0]
        )

        times_path = self.path / "times.txt"
        if times_path.is_file():
            times = _load_rows(times_path)[:, 0]
            if len(times) != len(self.left_files):
                raise InputError(f"{times_path}: {len(times)} times for {len(self.left_files)} frames")
            self.timestamps = times
        else:
            self.timestamps = np.arange(len(self.left_files)) / KITTI_RATE_HZ

        poses_path = self.path / "poses.txt"
        if poses_path.is_file():
            gt = read_kitti_poses(poses_path)
            if len(gt) != len(self.left_files):
                raise InputError(f"{poses_path}: {len(gt)} poses for {len(self.left_files)} frames")
            gt.timestamps = self.timestamps.copy()
            self.ground_truth = gt

    def _load_pair(self, index: int) -> tuple[np.ndarray, np.ndarray, Path]:
        return (
            load_gray(self.left_files[index]),
            load_gray(self.right_files[index]),
            self.left_files[index],
        )


def _images(folder: Path) -> list[Path]:
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise InputError(f"{folder}: no images in folder")
    return files
