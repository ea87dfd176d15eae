"""Write small raw ASL/EuRoC folders for tests: images from any camera pose over the synthetic
textured plane, sensor.yaml files in EuRoC's own layout, body ground truth."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from vcrn.core.geometry import quat_xyzw_from_R


def sensor_yaml(T_BS: np.ndarray, K: np.ndarray, size: tuple[int, int], dist=(0.0, 0.0, 0.0, 0.0)) -> str:
    data = ", ".join(f"{v:.12g}" for v in T_BS.reshape(-1))
    return (
        "%YAML:1.0\n# General sensor definitions.\nsensor_type: camera\ncomment: test\n"
        f"T_BS:\n  cols: 4\n  rows: 4\n  data: [{data}]\nrate_hz: 10\n"
        f"resolution: [{size[0]}, {size[1]}]\ncamera_model: pinhole\n"
        f"intrinsics: [{K[0, 0]}, {K[1, 1]}, {K[0, 2]}, {K[1, 2]}] #fu, fv, cu, cv\n"
        f"distortion_model: radial-tangential\ndistortion_coefficients: [{', '.join(map(str, dist))}]\n"
    )


def write_asl(
    root: Path,
    stamps_ns: np.ndarray,
    left: list[np.ndarray],
    right: list[np.ndarray],
    T_B_c0: np.ndarray,
    T_B_c1: np.ndarray,
    K: np.ndarray,
    gt_stamps_ns: np.ndarray | None = None,
    T_world_body: np.ndarray | None = None,
) -> Path:
    mav0 = root / "mav0"
    for cam, images, T in (("cam0", left, T_B_c0), ("cam1", right, T_B_c1)):
        (mav0 / cam / "data").mkdir(parents=True, exist_ok=True)
        rows = ["#timestamp [ns],filename"]
        for t, img in zip(stamps_ns, images, strict=True):
            cv2.imwrite(str(mav0 / cam / "data" / f"{t}.png"), img)
            rows.append(f"{t},{t}.png")
        (mav0 / cam / "data.csv").write_text("\n".join(rows) + "\n")
        h, w = images[0].shape[:2]
        (mav0 / cam / "sensor.yaml").write_text(sensor_yaml(T, K, (w, h)))
    if T_world_body is not None:
        gt = mav0 / "state_groundtruth_estimate0"
        gt.mkdir(parents=True)
        rows = [
            "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []"
        ]
        for t, T in zip(gt_stamps_ns, T_world_body, strict=True):
            q = quat_xyzw_from_R(T[:3, :3])
            rows.append(f"{t},{T[0, 3]},{T[1, 3]},{T[2, 3]},{q[3]},{q[0]},{q[1]},{q[2]}")
        (gt / "data.csv").write_text("\n".join(rows) + "\n")
    return root
