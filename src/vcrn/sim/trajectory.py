"""Vehicle and camera trajectories for the simulator, planned from a scenario run over a scene.

The path is a polyline through the waypoints with circular-arc corners (heading continuous,
then low-pass filtered so the yaw rate is continuous too), flown at constant speed. The height
follows the terrain: ``altitude_m`` above the smoothed seabed, and never less than
``object_clearance_m`` above any object top near the path, climbing ahead of an object.
Small seeded disturbances (sway, heave, roll/pitch/yaw wobble) make it look like a real AUV.

Frames: vehicle x forward, y left, z up (SPS frame z up; attitude ZYX yaw-pitch-roll). The
camera optical frame (x right, y down, z forward) is fixed on the vehicle by ``T_vehicle_cam``:
looking straight down with image x along the vehicle's forward axis, tilted forward by the
scenario's ``pitch_deg``; the left camera sits at the vehicle origin.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d
from scipy.spatial.transform import Rotation

from vcrn.core.geometry import make_T
from vcrn.core.trajectory import Trajectory
from vcrn.datasets.sps import SpsModel, SpsObject
from vcrn.sim.scenario import CameraConfig, Disturbance, ObjectAnchor, RunConfig, ScenarioError

PATH_STEP_M = 0.02
HEADING_SMOOTHING_S = 0.5
CLIMB_LOOKAHEAD_M = 2.0
OBJECT_SEARCH_RADIUS_M = 1.5
MIN_CLEARANCE_M = 0.5
CLEARANCE_PROBE_RADIUS_M = 0.3
DISTURBANCE_PERIODS_S = (6.0, 20.0)
DISTURBANCE_COMPONENTS = 3


class SceneGeometry(Protocol):
    """What trajectory planning needs from ``vcrn.sim.scene.Scene``."""

    extent: tuple[float, float, float, float]
    sps_model: SpsModel

    def seafloor_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray: ...
    def surface_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class RunTrajectory:
    """One run's ground truth at the full frame rate: stamps and vehicle poses in the SPS frame."""

    name: str
    timestamps_ns: np.ndarray
    T_sps_vehicle: np.ndarray
    T_vehicle_cam: np.ndarray

    def __len__(self) -> int:
        return len(self.timestamps_ns)

    @property
    def timestamps(self) -> np.ndarray:
        """Frame times in seconds."""
        return self.timestamps_ns * 1e-9

    @property
    def T_sps_cam(self) -> np.ndarray:
        """(N, 4, 4) left-camera poses in the SPS frame."""
        return self.T_sps_vehicle @ self.T_vehicle_cam

    def ground_truth(self, every: int = 1) -> Trajectory:
        """Left-camera poses of every ``every``-th frame as a ``Trajectory`` (world = SPS)."""
        return Trajectory(self.timestamps[::every], self.T_sps_cam[::every])


def T_vehicle_cam_for(camera: CameraConfig) -> np.ndarray:
    """Camera mounting: straight down (image x = vehicle forward), tilted forward by pitch_deg."""
    R_down = np.diag([1.0, -1.0, -1.0])
    R_tilt = Rotation.from_euler("y", -np.radians(camera.pitch_deg)).as_matrix()
    return make_T(R_tilt @ R_down)


def object_anchor_xy(obj: SpsObject) -> np.ndarray:
    """SPS x, y of an object's footprint centre (bounding-box centre, else feature-point mean)."""
    if obj.bbox_min is not None and obj.bbox_max is not None:
        centre_obj = (np.asarray(obj.bbox_min) + np.asarray(obj.bbox_max)) / 2.0
    else:
        centre_obj = obj.points.mean(axis=0)
    return (obj.T[:3, :3] @ centre_obj + obj.T[:3, 3])[:2]


def resolve_waypoints(run: RunConfig, sps_model: SpsModel) -> np.ndarray:
    """(N, 2) SPS x, y of the run's waypoints, object anchors replaced by positions."""
    xy = []
    for waypoint in run.waypoints:
        if isinstance(waypoint, ObjectAnchor):
            try:
                obj = sps_model.get(waypoint.object)
            except KeyError as exc:
                raise ScenarioError(f"run {run.name!r}: {exc.args[0]}") from exc
            offset = np.array([*waypoint.offset, 0.0])
            if waypoint.frame == "object":
                offset = obj.T[:3, :3] @ offset
            xy.append(object_anchor_xy(obj) + offset[:2])
        else:
            xy.append(np.asarray(waypoint, dtype=float))
    return np.asarray(xy)


def _check_on_seafloor(run: RunConfig, xy: np.ndarray, extent: tuple, margin: float) -> None:
    xmin, xmax, ymin, ymax = extent
    for i, (x, y) in enumerate(xy):
        if not (xmin + margin <= x <= xmax - margin and ymin + margin <= y <= ymax - margin):
            raise ScenarioError(
                f"run {run.name!r}: waypoint {i} ({x:.1f}, {y:.1f}) lies outside the seafloor "
                f"x [{xmin:g}, {xmax:g}], y [{ymin:g}, {ymax:g}] (less {margin:.1f} m for the "
                "camera footprint)"
            )


def _arc_samples(center: np.ndarray, radius: float, sign: float, h0: float, turn: float):
    n = max(2, int(np.ceil(radius * abs(turn) / PATH_STEP_M)) + 1)
    psi = h0 + np.linspace(0.0, turn, n)
    pts = center + sign * radius * np.stack([np.sin(psi), -np.cos(psi)], axis=1)
    return pts, psi


def _line_samples(a: np.ndarray, b: np.ndarray, heading: float):
    n = max(2, int(np.ceil(np.linalg.norm(b - a) / PATH_STEP_M)) + 1)
    pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    return pts, np.full(n, heading)


def filleted_path(waypoints: np.ndarray, turn_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Dense (M, 2) points and (M,) unwrapped headings of the polyline with arc corners.

    Each corner's radius shrinks where the adjacent legs are too short for ``turn_radius``.
    """
    if np.any(np.linalg.norm(np.diff(waypoints, axis=0), axis=1) < 1e-6):
        raise ScenarioError("two consecutive waypoints coincide")
    dirs = np.diff(waypoints, axis=0)
    lengths = np.linalg.norm(dirs, axis=1)
    dirs = dirs / lengths[:, None]
    headings = np.arctan2(dirs[:, 1], dirs[:, 0])
    pieces_xy, pieces_h = [], []
    start = waypoints[0]
    for i in range(1, len(waypoints) - 1):
        turn = float(np.angle(np.exp(1j * (headings[i] - headings[i - 1]))))
        if abs(turn) < 1e-9:
            continue
        half = abs(turn) / 2.0
        tangent = min(turn_radius * np.tan(half), lengths[i - 1] / 2.0, lengths[i] / 2.0)
        radius = tangent / np.tan(half)
        arc_start = waypoints[i] - dirs[i - 1] * tangent
        sign = np.sign(turn)
        h0 = headings[i - 1]
        center = arc_start - sign * radius * np.array([np.sin(h0), -np.cos(h0)])
        for pts, psi in (
            _line_samples(start, arc_start, h0),
            _arc_samples(center, radius, sign, h0, turn),
        ):
            pieces_xy.append(pts[:-1])
            pieces_h.append(psi[:-1])
        start = waypoints[i] + dirs[i] * tangent
    pts, psi = _line_samples(start, waypoints[-1], headings[-1])
    pieces_xy.append(pts)
    pieces_h.append(psi)
    return np.concatenate(pieces_xy), np.unwrap(np.concatenate(pieces_h))


def _wobble(rng: np.random.Generator, t: np.ndarray, sigma: float) -> np.ndarray:
    """A smooth zero-mean random signal with standard deviation ``sigma`` (sum of sinusoids)."""
    periods = rng.uniform(*DISTURBANCE_PERIODS_S, DISTURBANCE_COMPONENTS)
    phases = rng.uniform(0.0, 2 * np.pi, DISTURBANCE_COMPONENTS)
    amplitude = sigma * np.sqrt(2.0 / DISTURBANCE_COMPONENTS)
    return amplitude * np.sin(2 * np.pi * t[:, None] / periods + phases).sum(axis=1)


def _disturbances(d: Disturbance, t: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "sway": _wobble(rng, t, d.sway_m),
        "heave": _wobble(rng, t, d.heave_m),
        "roll": _wobble(rng, t, np.radians(d.roll_deg)),
        "pitch": _wobble(rng, t, np.radians(d.pitch_deg)),
        "yaw": _wobble(rng, t, np.radians(d.yaw_deg)),
    }


def _probe_offsets(radius: float, n: int = 8) -> np.ndarray:
    angles = np.arange(n) * 2 * np.pi / n
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return np.concatenate([[[0.0, 0.0]], 0.5 * radius * ring, radius * ring])


def _max_surface_near(scene: SceneGeometry, xy: np.ndarray, radius: float) -> np.ndarray:
    probes = xy[:, None, :] + _probe_offsets(radius)[None]
    z = scene.surface_height(probes[..., 0].ravel(), probes[..., 1].ravel())
    return np.asarray(z, dtype=float).reshape(len(xy), -1).max(axis=1)


def _profile(values: float | list[float], s: np.ndarray, s_waypoints: np.ndarray) -> np.ndarray:
    """A per-run value, or per-waypoint values interpolated along the path."""
    return np.interp(s, s_waypoints, values) if isinstance(values, list) else np.full(len(s), values)


def _height_profile(
    run: RunConfig,
    scene: SceneGeometry,
    xy: np.ndarray,
    s: np.ndarray,
    s_waypoints: np.ndarray,
    frames_per_m: float,
) -> np.ndarray:
    """Vehicle z per frame: the smoothed seabed plus altitude, or, near objects, their tops plus
    the clearance with a look-ahead climb (never below the tops plus the clearance)."""
    altitude = _profile(run.altitude_m, s, s_waypoints)
    clearance = _profile(run.object_clearance_m, s, s_waypoints)
    seabed = np.asarray(scene.seafloor_height(xy[:, 0], xy[:, 1]), dtype=float)
    tops = _max_surface_near(scene, xy, OBJECT_SEARCH_RADIUS_M)
    above_objects = tops + clearance
    window = max(1, int(round(CLIMB_LOOKAHEAD_M * frames_per_m)))
    climb = maximum_filter1d(above_objects, 2 * window + 1, mode="nearest")
    return np.maximum.reduce([
        gaussian_filter1d(seabed + altitude, window / 2.0, mode="nearest"),
        gaussian_filter1d(climb, window / 2.0, mode="nearest"),
        above_objects,
    ])  # fmt: skip


def _check_clearance(run: RunConfig, scene: SceneGeometry, xyz: np.ndarray, t: np.ndarray) -> None:
    beneath = _max_surface_near(scene, xyz[:, :2], CLEARANCE_PROBE_RADIUS_M)
    clearance = xyz[:, 2] - beneath
    bad = np.flatnonzero(clearance < MIN_CLEARANCE_M)
    if not len(bad):
        return
    k = int(bad[np.argmin(clearance[bad])])
    x, y, z = xyz[k]
    seabed = float(scene.seafloor_height(np.array([x]), np.array([y]))[0])
    where = f"at t={t[k]:.1f} s ({x:.1f}, {y:.1f})"
    if z < seabed:
        problem = f"would be {seabed - z:.2f} m under the seafloor"
    elif z < beneath[k]:
        problem = (
            f"would be inside an object ({z - seabed:.2f} m above the seabed, "
            f"object top {beneath[k] - seabed:.2f} m)"
        )
    else:
        problem = f"would be only {clearance[k]:.2f} m above what lies beneath (minimum {MIN_CLEARANCE_M} m)"
    raise ScenarioError(
        f"run {run.name!r}: {where} the camera {problem}; raise altitude_m or object_clearance_m"
    )


def run_seed(seed: int, run_name: str, purpose: int) -> np.random.Generator:
    """A generator seeded by the scenario seed, the run's name and what it is for."""
    return np.random.default_rng([seed, zlib.crc32(run_name.encode()), purpose])


def plan_run(run: RunConfig, camera: CameraConfig, scene: SceneGeometry, seed: int) -> RunTrajectory:
    """The full-rate trajectory; ``ScenarioError`` if it leaves the seafloor or hits something."""
    waypoints = resolve_waypoints(run, scene.sps_model)
    max_altitude = max(run.altitude_m) if isinstance(run.altitude_m, list) else run.altitude_m
    margin = max(0.0, max_altitude) * np.tan(np.radians(camera.hfov_deg) / 2.0)
    _check_on_seafloor(run, waypoints, scene.extent, margin)
    try:
        path_xy, path_heading = filleted_path(waypoints, run.turn_radius_m)
    except ScenarioError as exc:
        raise ScenarioError(f"run {run.name!r}: {exc}") from exc
    path_s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path_xy, axis=0), axis=1))])
    s_waypoints = np.array([path_s[np.argmin(np.linalg.norm(path_xy - w, axis=1))] for w in waypoints])
    s_waypoints[0], s_waypoints[-1] = 0.0, path_s[-1]
    s_waypoints = np.maximum.accumulate(s_waypoints)

    n = int(np.floor(path_s[-1] / run.speed_mps * camera.fps + 1e-9)) + 1
    t = np.arange(n) / camera.fps
    s = np.minimum(t * run.speed_mps, path_s[-1])
    xy = np.stack([np.interp(s, path_s, path_xy[:, k]) for k in range(2)], axis=1)
    heading = np.interp(s, path_s, path_heading)
    heading = gaussian_filter1d(heading, HEADING_SMOOTHING_S * camera.fps, mode="nearest")

    wobble = _disturbances(run.disturbance, t, run_seed(seed, run.name, 1))
    left = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    xy = xy + wobble["sway"][:, None] * left
    z = _height_profile(run, scene, xy, s, s_waypoints, camera.fps / run.speed_mps) + wobble["heave"]
    xyz = np.column_stack([xy, z])
    _check_clearance(run, scene, xyz, t)

    euler_zyx = np.column_stack([heading + wobble["yaw"], wobble["pitch"], wobble["roll"]])
    T_sps_vehicle = np.repeat(np.eye(4)[None], n, axis=0)
    T_sps_vehicle[:, :3, :3] = Rotation.from_euler("ZYX", euler_zyx).as_matrix()
    T_sps_vehicle[:, :3, 3] = xyz
    start_ns = int(round(run.start_time_s * 1e9))
    stamps = start_ns + np.rint(np.arange(n) * (1e9 / camera.fps)).astype(np.int64)
    return RunTrajectory(run.name, stamps, T_sps_vehicle, T_vehicle_cam_for(camera))
