"""EuRoC/ASL folders: ``mav0/cam0``, ``mav0/cam1`` (``data.csv``, ``sensor.yaml``, ``data/``) and
optional ``mav0/state_groundtruth_estimate0/data.csv``.

Raw cameras (pinhole + radial-tangential distortion, ``T_BS`` extrinsics) are rectified on load
with OpenCV; the dataset's camera frame is then the *rectified* left camera, and ground truth
(body poses) is carried through ``T_BS`` and the rectifying rotation.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import inv_T, make_T
from vcrn.datasets.base import StereoDataset, dataset_camera, load_gray
from vcrn.datasets.formats import read_asl_groundtruth
from vcrn.errors import InputError

GT_MAX_GAP_S = 0.1
RIGID_TOLERANCE = 1e-3
"""How far a ``T_BS`` may be from rigid (``R^T R`` from the identity, the last row from
``[0, 0, 0, 1]``): matrices written to 4 decimals pass."""
MAX_AXIS_ANGLE_DEG = 45.0
"""The most two stereo cameras' optical axes may differ: beyond, their views hardly overlap."""


def is_asl(path: Path) -> bool:
    """A folder holding ``mav0/cam0`` (or the ``mav0`` folder itself)."""
    return (path / "mav0" / "cam0").is_dir() or (path / "cam0").is_dir() and path.name == "mav0"


@dataclass(frozen=True)
class AslCamera:
    """One raw camera (a ``sensor.yaml``, a camchain entry): intrinsics, distortion and
    ``T_body_sensor``; ``model`` is ``radtan`` (OpenCV's plumb bob) or ``equidistant`` (fisheye)."""

    K: np.ndarray
    distortion: np.ndarray
    T_body_cam: np.ndarray
    width: int
    height: int
    model: str = "radtan"


def read_sensor_yaml(path: Path) -> AslCamera:
    """Parse an EuRoC camera ``sensor.yaml`` (tolerates OpenCV's ``%YAML:1.0`` first line)."""
    if not path.is_file():
        raise InputError(f"{path}: camera calibration (sensor.yaml) not found")
    lines = read_text(path).splitlines()
    text = "\n".join(line for line in lines if not line.startswith("%YAML"))
    try:
        data = yaml.safe_load(text)
        model = data.get("camera_model", "pinhole")
        if model != "pinhole":
            raise InputError(f"{path}: camera_model {model!r} is not supported (pinhole only)")
        fu, fv, cu, cv = (float(v) for v in data["intrinsics"])
        width, height = (int(v) for v in data["resolution"])
        dist_model = data.get("distortion_model", "radial-tangential")
        if dist_model not in ("radial-tangential", "radtan", "none"):
            raise InputError(f"{path}: distortion_model {dist_model!r} is not supported")
        distortion = np.asarray(data.get("distortion_coefficients", [0, 0, 0, 0]), dtype=float)
        tbs = data["T_BS"]
        T = np.asarray(tbs["data"] if isinstance(tbs, dict) else tbs, dtype=float).reshape(4, 4)
    except InputError:
        raise
    except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise InputError(f"{path}: invalid camera calibration ({type(exc).__name__}: {exc})") from exc
    values = np.concatenate([[fu, fv, cu, cv], distortion, T.reshape(-1)])
    if not np.all(np.isfinite(values)):
        raise InputError(f"{path}: NaN or infinite value in camera calibration")
    if fu <= 0 or fv <= 0 or width <= 0 or height <= 0:
        raise InputError(f"{path}: focal lengths and resolution must be positive")
    check_rigid(path, T)
    K = np.array([[fu, 0, cu], [0, fv, cv], [0, 0, 1.0]])
    return AslCamera(K, distortion, T, width, height)


def check_rigid(path: Path, T: np.ndarray, name: str = "T_BS") -> None:
    """A transform (``T_BS``) must be a rotation and a translation; anything else has no camera pose."""
    R = T[:3, :3]
    if np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max() > RIGID_TOLERANCE:
        raise InputError(
            f"{path}: {name} is not a rigid transform (last row {T[3].tolist()}, not [0, 0, 0, 1])"
        )
    error = float(np.abs(R.T @ R - np.eye(3)).max())
    if error > RIGID_TOLERANCE:
        raise InputError(
            f"{path}: {name} is not a rigid transform (rotation not orthonormal: R^T R is off the "
            f"identity by {error:.3g})"
        )
    if np.linalg.det(R) < 0:
        raise InputError(f"{path}: {name} is not a rigid transform (rotation is a mirror: determinant -1)")


def read_text(path: Path) -> str:
    """A file's text; a binary file is an ``InputError`` naming it."""
    try:
        return path.read_text()
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text file ({exc.reason} at byte {exc.start})") from exc


def read_image_list(csv_path: Path) -> dict[int, Path]:
    """Timestamp (ns) -> image path from a camera ``data.csv``.

    Each stamp once, each name inside the camera's ``data/`` folder: a name such as
    ``../../x.png`` or ``/etc/x.png`` is refused (checked on the name, so that image files that
    are symlinks into a store elsewhere, as git-annex makes them, still work).
    """
    if not csv_path.is_file():
        raise InputError(f"{csv_path}: camera image list not found")
    images: dict[int, Path] = {}
    line_of: dict[int, int] = {}
    for n, line in enumerate(read_text(csv_path).splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        text_stamp, _, name = line.partition(",")
        name = name.strip()
        try:
            stamp = int(text_stamp)
        except ValueError as exc:
            raise InputError(f"{csv_path}:{n}: bad row {line[:60]!r}") from exc
        if not name:
            raise InputError(f"{csv_path}:{n}: no image name after timestamp {stamp}")
        relative = Path(os.path.normpath(name))
        if relative.is_absolute() or relative.parts[:1] == ("..",):
            raise InputError(f"{csv_path}:{n}: image name {name[:60]!r} leaves the camera's data folder")
        if stamp in line_of:
            raise InputError(f"{csv_path}:{n}: timestamp {stamp} repeats line {line_of[stamp]}")
        line_of[stamp] = n
        images[stamp] = csv_path.parent / "data" / name
    return images


class AslDataset(StereoDataset):
    """An ASL/EuRoC stereo folder; frames are paired by timestamp and rectified on load."""

    def __init__(self, path: str | Path, calib: Path | None = None) -> None:
        """``calib``: a Kalibr camchain to use instead of the two ``sensor.yaml`` files."""
        path = Path(path)
        self.path = path
        mav0 = path if path.name == "mav0" else path / "mav0"
        cam0, cam1 = mav0 / "cam0", mav0 / "cam1"
        left_list = read_image_list(cam0 / "data.csv")
        right_list = read_image_list(cam1 / "data.csv")
        stamps = sorted(
            t for t in left_list if t in right_list and left_list[t].is_file() and right_list[t].is_file()
        )
        dropped = len(set(left_list) | set(right_list)) - len(stamps)
        if dropped:
            warnings.warn(
                f"{mav0}: dropped {dropped} frames listed in one camera only or without an image file",
                stacklevel=2,
            )
        if not stamps:
            raise InputError(f"{mav0}: no stereo frames with both image files present")
        self.stamps_ns = np.asarray(stamps, dtype=np.int64)
        self.timestamps = self.stamps_ns * 1e-9
        self.left_files = [left_list[t] for t in stamps]
        self.right_files = [right_list[t] for t in stamps]

        if calib is None:
            calib_path = cam0 / "sensor.yaml"
            left_cam, right_cam = read_sensor_yaml(calib_path), read_sensor_yaml(cam1 / "sensor.yaml")
        else:
            from vcrn.datasets.kalibr import read_camchain  # kalibr imports this module

            calib_path = Path(calib)
            left_cam, right_cam, _ = read_camchain(calib_path)
        self.camera, self.T_cam0_rect, self._maps = rectify(left_cam, right_cam, calib_path)

        gt_path = mav0 / "state_groundtruth_estimate0" / "data.csv"
        if gt_path.is_file() and calib is not None and np.array_equal(left_cam.T_body_cam, np.eye(4)):
            warnings.warn(
                f"{calib}: no T_cam_imu for cam0, so the ground truth's body frame is unknown: ground truth "
                "left out",
                stacklevel=2,
            )
        elif gt_path.is_file():
            body = read_asl_groundtruth(gt_path)
            inside = (self.timestamps >= body.timestamps[0] - 1e-9) & (
                self.timestamps <= body.timestamps[-1] + 1e-9
            )
            try:
                gt = body.interpolate(self.timestamps[inside], max_gap=GT_MAX_GAP_S)
            except ValueError as exc:
                raise InputError(f"{gt_path}: {exc}") from exc
            self.ground_truth = gt.with_extrinsic(left_cam.T_body_cam @ self.T_cam0_rect)

    def _load_pair(self, index: int) -> tuple[np.ndarray, np.ndarray, Path]:
        left = load_gray(self.left_files[index])
        right = load_gray(self.right_files[index])
        if self._maps is not None and left.shape == right.shape == (
            self.camera.height,
            self.camera.width,
        ):
            (l1, l2), (r1, r2) = self._maps
            left = cv2.remap(left, l1, l2, cv2.INTER_LINEAR)
            right = cv2.remap(right, r1, r2, cv2.INTER_LINEAR)
        return left, right, self.left_files[index]


def rectify(
    left: AslCamera, right: AslCamera, calib_path: Path
) -> tuple[StereoCamera, np.ndarray, tuple | None]:
    """Rectified stereo camera, ``T_cam0_rect`` and the remap tables (None if already ideal)."""
    if (left.width, left.height) != (right.width, right.height):
        raise InputError(f"{calib_path}: left and right resolutions differ")
    if left.model != right.model:
        raise InputError(f"{calib_path}: the cameras' distortion models differ ({left.model}, {right.model})")
    T_c1_c0 = inv_T(right.T_body_cam) @ left.T_body_cam
    R, t = T_c1_c0[:3, :3].copy(), T_c1_c0[:3, 3].copy()
    baseline = float(np.linalg.norm(t))
    if baseline <= 1e-6:
        raise InputError(f"{calib_path}: the two cameras' T_BS give a zero baseline")
    _check_side_by_side(calib_path, R, t)
    K = left.K
    # the rig's bounds before any remap table of width x height is allocated
    raw = dataset_camera(calib_path, K[0, 0], K[1, 1], K[0, 2], K[1, 2], baseline, left.width, left.height)
    ideal = (
        not np.any(left.distortion)
        and not np.any(right.distortion)
        and np.allclose(left.K, right.K)
        and np.allclose(R, np.eye(3), atol=1e-9)
        and abs(t[1]) < 1e-9
        and abs(t[2]) < 1e-9
        and t[0] < 0
    )
    if ideal:
        return raw, np.eye(4), None
    size = (left.width, left.height)
    if left.model == "equidistant":
        return _rectify_fisheye(left, right, calib_path, R, t)
    R1, R2, P1, P2, *_ = cv2.stereoRectify(
        left.K,
        left.distortion,
        right.K,
        right.distortion,
        size,
        R,
        t.reshape(3, 1),
        flags=cv2.CALIB_ZERO_DISPARITY,
        alpha=0,
    )
    maps = (
        cv2.initUndistortRectifyMap(left.K, left.distortion, R1, P1, size, cv2.CV_16SC2),
        cv2.initUndistortRectifyMap(right.K, right.distortion, R2, P2, size, cv2.CV_16SC2),
    )
    rect_baseline = float(-P2[0, 3] / P2[0, 0])
    camera = dataset_camera(
        calib_path, P1[0, 0], P1[1, 1], P1[0, 2], P1[1, 2], rect_baseline, left.width, left.height
    )
    return camera, make_T(R1.T), maps


def _rectify_fisheye(
    left: AslCamera, right: AslCamera, calib_path: Path, R: np.ndarray, t: np.ndarray
) -> tuple[StereoCamera, np.ndarray, tuple]:
    """``rectify`` for equidistant (fisheye) cameras, with OpenCV's ``cv2.fisheye``; the
    rectified view keeps only valid pixels (balance 0), as ``alpha=0`` does for radtan."""
    size = (left.width, left.height)
    D1, D2 = (cam.distortion.reshape(4, 1).astype(float) for cam in (left, right))
    R1, R2, P1, P2, _ = cv2.fisheye.stereoRectify(
        left.K, D1, right.K, D2, size, R, t.reshape(3, 1), cv2.CALIB_ZERO_DISPARITY, balance=0.0
    )
    maps = (
        cv2.fisheye.initUndistortRectifyMap(left.K, D1, R1, P1, size, cv2.CV_16SC2),
        cv2.fisheye.initUndistortRectifyMap(right.K, D2, R2, P2, size, cv2.CV_16SC2),
    )
    rect_baseline = float(-P2[0, 3] / P2[0, 0])
    camera = dataset_camera(
        calib_path, P1[0, 0], P1[1, 1], P1[0, 2], P1[1, 2], rect_baseline, left.width, left.height
    )
    return camera, make_T(R1.T), maps


def _check_side_by_side(calib_path: Path, R_c1_c0: np.ndarray, t_c1_c0: np.ndarray) -> None:
    """cam1 must look the same way as cam0 and sit to its right, mostly along cam0's x axis:
    otherwise rectification turns the pair into nonsense (negative focal lengths or baselines)."""
    axis_angle = float(np.degrees(np.arccos(np.clip(R_c1_c0[2, 2], -1.0, 1.0))))
    if axis_angle > MAX_AXIS_ANGLE_DEG:
        raise InputError(
            f"{calib_path}: the two cameras' T_BS turn cam1's optical axis {axis_angle:.1f} deg from "
            f"cam0's (a stereo pair looks the same way: at most {MAX_AXIS_ANGLE_DEG:g} deg)"
        )
    x, y, z = -R_c1_c0.T @ t_c1_c0  # cam1's centre in cam0's frame
    if abs(x) <= max(abs(y), abs(z)):
        raise InputError(
            f"{calib_path}: the two cameras' T_BS put cam1 at ({x:.3f}, {y:.3f}, {z:.3f}) m from cam0, "
            "not beside it along cam0's x axis (only side-by-side stereo is supported)"
        )
    if x < 0:
        raise InputError(
            f"{calib_path}: the two cameras' T_BS put cam1 {-x:.3f} m to the left of cam0, a negative "
            "baseline (are cam0 and cam1 swapped?)"
        )
