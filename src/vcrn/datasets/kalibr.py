"""Kalibr camchain files (``camchain.yaml``): two pinhole cameras, radtan or equidistant (fisheye)
distortion, and ``T_cn_cnm1`` (cam0 -> cam1), read into the raw-camera description the ASL reader
rectifies."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from vcrn.core.geometry import inv_T
from vcrn.datasets.asl import AslCamera, check_rigid, read_text
from vcrn.errors import InputError


def read_camchain(path: Path) -> tuple[AslCamera, AslCamera, tuple[str | None, str | None]]:
    """cam0 and cam1 of a camchain (cam0's frame is the body: ``T_body_cam0`` = identity, or
    ``inv(T_cam_imu)`` where cam0 has one) and their ``rostopic`` entries (None where absent)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: Kalibr camchain not found")
    try:
        data = yaml.safe_load(read_text(path))
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML ({' '.join(str(exc).split())})") from exc
    if not isinstance(data, dict) or "cam0" not in data or "cam1" not in data:
        raise InputError(f"{path}: not a Kalibr camchain (needs cam0 and cam1)")
    T_body_cam0 = np.eye(4)
    if "T_cam_imu" in data["cam0"]:
        T_body_cam0 = inv_T(_matrix(path, data["cam0"], "T_cam_imu", "cam0"))
    cam0 = _camera(path, data["cam0"], "cam0", T_body_cam0)
    T_c1_c0 = _matrix(path, data["cam1"], "T_cn_cnm1", "cam1")
    cam1 = _camera(path, data["cam1"], "cam1", T_body_cam0 @ inv_T(T_c1_c0))
    topics = (data["cam0"].get("rostopic"), data["cam1"].get("rostopic"))
    return cam0, cam1, topics


def _matrix(path: Path, entry: dict, key: str, name: str) -> np.ndarray:
    """A rigid 4x4 transform of a camera entry."""
    if key not in entry:
        raise InputError(f"{path}: {name} has no {key}")
    try:
        T = np.asarray(entry[key], dtype=float).reshape(4, 4)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: {name}.{key} is not a 4x4 matrix") from exc
    if not np.all(np.isfinite(T)):
        raise InputError(f"{path}: NaN or infinite value in {name}.{key}")
    check_rigid(path, T, f"{name}.{key}")
    return T


def _camera(path: Path, entry: object, name: str, T_body_cam: np.ndarray) -> AslCamera:
    """One camera entry: pinhole intrinsics, radtan or equidistant distortion, resolution."""
    if not isinstance(entry, dict):
        raise InputError(f"{path}: {name} is not a mapping")
    model = entry.get("camera_model", "pinhole")
    if model != "pinhole":
        raise InputError(f"{path}: {name}.camera_model {model!r} is not supported (pinhole only)")
    dist_model = entry.get("distortion_model", "radtan")
    if dist_model not in ("radtan", "equidistant", "none"):
        raise InputError(
            f"{path}: {name}.distortion_model {dist_model!r} is not supported (radtan, equidistant or none)"
        )
    try:
        fu, fv, pu, pv = (float(v) for v in entry["intrinsics"])
        width, height = (int(v) for v in entry["resolution"])
        distortion = np.asarray(entry.get("distortion_coeffs", [0, 0, 0, 0]), dtype=float).reshape(-1)
    except KeyError as exc:
        raise InputError(f"{path}: {name} has no {exc.args[0]}") from exc
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: {name}: invalid intrinsics, resolution or distortion ({exc})") from exc
    if dist_model == "equidistant" and distortion.size != 4:
        raise InputError(f"{path}: {name}.distortion_coeffs has {distortion.size} values (equidistant: 4)")
    if distortion.size not in (0, 4, 5):
        raise InputError(f"{path}: {name}.distortion_coeffs has {distortion.size} values (radtan: 4)")
    if not np.all(np.isfinite([fu, fv, pu, pv, *distortion])):
        raise InputError(f"{path}: NaN or infinite value in {name}")
    if fu <= 0 or fv <= 0 or width <= 0 or height <= 0:
        raise InputError(f"{path}: {name}: focal lengths and resolution must be positive")
    K = np.array([[fu, 0, pu], [0, fv, pv], [0, 0, 1.0]])
    kind = "equidistant" if dist_model == "equidistant" else "radtan"
    return AslCamera(K, distortion, T_body_cam, width, height, kind)
