"""ASL/EuRoC mission folder writer for one simulated run (layout: ``docs/formats.md``).

``run_dir/mav0/cam0|cam1/{data/<ns>.png, data.csv, sensor.yaml}``, optional
``mav0/depth0/data/<ns>.png`` (uint16 millimetres, 0 = nothing hit),
``mav0/state_groundtruth_estimate0/data.csv`` (left camera = body, SPS frame),
``mav0/nav0/{data.csv, sensor.yaml}`` (coarse navigation) and ``run_dir/groundtruth.tum``.

Images are encoded on a small background thread pool (OpenCV releases the GIL) with a bounded
queue, so rendering goes on while PNGs are written and no run is ever held in memory.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import make_T, quat_xyzw_from_R
from vcrn.core.trajectory import Trajectory
from vcrn.datasets.formats import write_tum
from vcrn.sim.nav import NavFixes
from vcrn.sim.scenario import NavNoise

ASL_IMAGE_HEADER = "#timestamp [ns],filename"
ASL_GROUNDTRUTH_HEADER = (
    "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []"
)
NAV_HEADER = "#timestamp [ns],x [m],y [m],z [m],roll [rad],pitch [rad],yaw [rad],altitude [m],sigma_xy [m]"
DEPTH_MAX_MM = np.iinfo(np.uint16).max
IMAGE_WORKERS = 2
MAX_PENDING_IMAGES = 12


class StereoImages(Protocol):
    """What the writer needs of ``vcrn.sim.render.StereoRender``."""

    left: np.ndarray
    right: np.ndarray
    depth: np.ndarray


def _matrix_block(name: str, T: np.ndarray) -> str:
    rows = [", ".join(repr(float(v)) for v in row) for row in T]
    data = (",\n         ").join(rows)
    return f"{name}:\n  cols: 4\n  rows: 4\n  data: [{data}]\n"


def _rate(rate_hz: float) -> str:
    return f"{rate_hz:.10g}"


def camera_sensor_yaml(camera: StereoCamera, T_body_cam: np.ndarray, rate_hz: float, comment: str) -> str:
    """A camera ``sensor.yaml`` in EuRoC's own layout (ideal pinhole, zero distortion)."""
    return (
        "%YAML:1.0\n"
        "# General sensor definitions.\n"
        "sensor_type: camera\n"
        f"comment: {comment}\n\n"
        "# Sensor extrinsics wrt. the body-frame.\n"
        f"{_matrix_block('T_BS', T_body_cam)}\n"
        "# Camera specific definitions.\n"
        f"rate_hz: {_rate(rate_hz)}\n"
        f"resolution: [{camera.width}, {camera.height}]\n"
        "camera_model: pinhole\n"
        f"intrinsics: [{camera.fx!r}, {camera.fy!r}, {camera.cx!r}, {camera.cy!r}]"
        " #fu, fv, cu, cv\n"
        "distortion_model: radial-tangential\n"
        "distortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n"
    )


def nav_sensor_yaml(T_vehicle_cam: np.ndarray, noise: NavNoise, rate_hz: float) -> str:
    """``nav0/sensor.yaml``: the camera's mounting on the vehicle and the fixes' noise model."""
    params = "".join(f"  {k}: {v:.10g}\n" for k, v in noise.model_dump().items())
    return (
        "%YAML:1.0\n"
        "# Coarse navigation (INS/DVL/USBL-like) fixes of the vehicle, SPS frame.\n"
        "sensor_type: navigation\n"
        "comment: vcrn simulator coarse navigation; vehicle frame x forward, y left, z up; "
        "attitude ZYX (yaw, pitch, roll)\n\n"
        "# Left camera (= body) pose in the vehicle frame: p_vehicle = T_vehicle_cam p_cam.\n"
        f"{_matrix_block('T_vehicle_cam', T_vehicle_cam)}\n"
        f"rate_hz: {_rate(rate_hz)}\n"
        "noise:\n"
        f"{params}"
    )


def _groundtruth_rows(timestamps_ns: np.ndarray, T_sps_cam: np.ndarray) -> Iterator[str]:
    for ns, T in zip(timestamps_ns, T_sps_cam, strict=True):
        qx, qy, qz, qw = quat_xyzw_from_R(T[:3, :3])
        values = (*T[:3, 3], qw, qx, qy, qz)
        yield f"{int(ns)}," + ",".join(f"{v:.12g}" for v in values)


def _nav_rows(nav: NavFixes) -> Iterator[str]:
    for k, ns in enumerate(nav.timestamps_ns):
        values = (*nav.position[k], *nav.roll_pitch_yaw[k], nav.altitude[k], nav.sigma_xy[k])
        yield f"{int(ns)}," + ",".join(f"{v:.9g}" for v in values)


def depth_to_mm(depth: np.ndarray) -> np.ndarray:
    """Metres (inf = nothing hit) to uint16 millimetres (0 = nothing hit, clipped at 65.535 m)."""
    mm = np.where(np.isfinite(depth), np.rint(depth * 1000.0), 0.0)
    return np.clip(mm, 0, DEPTH_MAX_MM).astype(np.uint16)


class _ImagePool:
    """PNG writes on background threads; at most ``MAX_PENDING_IMAGES`` waiting at any time."""

    def __init__(self) -> None:
        self._executor = ThreadPoolExecutor(IMAGE_WORKERS, thread_name_prefix="vcrn-png")
        self._pending: deque[Future] = deque()

    def submit(self, path: Path, image: np.ndarray) -> None:
        while len(self._pending) >= MAX_PENDING_IMAGES:
            self._pending.popleft().result()
        self._pending.append(self._executor.submit(_write_png, path, image))

    def close(self) -> None:
        try:
            while self._pending:
                self._pending.popleft().result()
        finally:
            self._executor.shutdown(wait=True, cancel_futures=True)


def _write_png(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise OSError(f"{path}: could not write image")


def write_run(
    run_dir: Path,
    camera: StereoCamera,
    rate_hz: float,
    T_sps_cam: np.ndarray,
    nav: NavFixes,
    nav_noise: NavNoise,
    T_vehicle_cam: np.ndarray,
    frames: Iterable[StereoImages],
    with_depth: bool = True,
) -> int:
    """Write one run's mission folder; ``frames`` yields one render per row of ``nav``.

    The i-th frame is stored under ``nav.timestamps_ns[i]`` with pose ``T_sps_cam[i]``. Returns the
    number of frames written; the csv files list exactly those.
    """
    mav0 = run_dir / "mav0"
    folders = {name: mav0 / name / "data" for name in ("cam0", "cam1", *(["depth0"] if with_depth else []))}
    for folder in folders.values():
        folder.mkdir(parents=True, exist_ok=True)
    stamps = nav.timestamps_ns
    pool = _ImagePool()
    written = 0
    try:
        for frame in frames:
            if written >= len(stamps):
                raise ValueError(f"{run_dir}: more frames rendered than timestamps ({len(stamps)})")
            name = f"{int(stamps[written])}.png"
            pool.submit(folders["cam0"] / name, cv2.cvtColor(frame.left, cv2.COLOR_RGB2BGR))
            pool.submit(folders["cam1"] / name, cv2.cvtColor(frame.right, cv2.COLOR_RGB2BGR))
            if with_depth:
                pool.submit(folders["depth0"] / name, depth_to_mm(frame.depth))
            written += 1
    finally:
        pool.close()
    if written != len(stamps):
        raise ValueError(f"{run_dir}: {written} frames rendered for {len(stamps)} timestamps")

    image_list = "\n".join([ASL_IMAGE_HEADER, *(f"{int(ns)},{int(ns)}.png" for ns in stamps)]) + "\n"
    T_body_cam1 = make_T(t=[camera.baseline, 0.0, 0.0])
    for name, T_body_cam, comment in (
        ("cam0", np.eye(4), "vcrn simulator left camera (body)"),
        ("cam1", T_body_cam1, "vcrn simulator right camera"),
    ):
        (mav0 / name / "data.csv").write_text(image_list)
        (mav0 / name / "sensor.yaml").write_text(camera_sensor_yaml(camera, T_body_cam, rate_hz, comment))
    if with_depth:
        (mav0 / "depth0" / "data.csv").write_text(image_list)

    gt_dir = mav0 / "state_groundtruth_estimate0"
    gt_dir.mkdir(parents=True, exist_ok=True)
    (gt_dir / "data.csv").write_text(
        "\n".join([ASL_GROUNDTRUTH_HEADER, *_groundtruth_rows(stamps, T_sps_cam)]) + "\n"
    )
    write_tum(run_dir / "groundtruth.tum", Trajectory(stamps * 1e-9, T_sps_cam))

    nav_dir = mav0 / "nav0"
    nav_dir.mkdir(parents=True, exist_ok=True)
    (nav_dir / "data.csv").write_text("\n".join([NAV_HEADER, *_nav_rows(nav)]) + "\n")
    (nav_dir / "sensor.yaml").write_text(nav_sensor_yaml(T_vehicle_cam, nav_noise, rate_hz))
    return written
