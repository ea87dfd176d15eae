"""The simulator's scenario file: camera rig, coarse-navigation noise and the runs to fly.

YAML layout (metres, seconds, degrees; SPS frame, z up)::

    version: 1
    seed: 0
    water: coastal                   # none | clear | coastal | turbid
    camera: {width: 1200, height: 900, hfov_deg: 70, baseline: 0.25, fps: 10, pitch_deg: 0,
             calibration_error: {focal_scale: 0.0, baseline_scale: 0.0, right_rotation_deg: [0, 0, 0]}}
    nav: {position_sigma_m: 0.3, bias_sigma_m: 0.6, bias_tau_s: 120, ...}
    runs:
      - name: survey
        speed_mps: 0.5
        altitude_m: 3.5              # above the seabed; one value or one per waypoint
        object_clearance_m: 3.0      # at least this far above object tops; idem
        waypoints:
          - [-20, -2]                        # SPS x, y
          - {object: manifold, offset: [0, 1]}  # relative to an object's footprint centre
          - {object: manifold, offset: [0, -3], frame: object}  # offset along the object's axes

Validated with pydantic (unknown keys and non-finite numbers are errors, every number within
what a real AUV and camera rig do); every problem is one line naming the file. Checks that need
the scene (waypoints on the seafloor, clearance) live in ``vcrn.sim.trajectory``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    field_validator,
    model_validator,
)

from vcrn.core.camera import BASELINE_RANGE_M, IMAGE_SIDE_RANGE_PX, StereoCamera, check_camera_bounds
from vcrn.core.geometry import exp_so3, make_T
from vcrn.errors import InputError
from vcrn.yamlfile import load_yaml_model

SCENARIO_VERSION = 1
PRESETS_DIR = Path(__file__).parent / "presets"
WaterPreset = Literal["none", "clear", "coastal", "turbid"]
FPS_RANGE = (0.1, 100.0)
SPEED_RANGE_MPS = (0.05, 5.0)
ALTITUDE_RANGE_M = (0.3, 100.0)
START_TIME_RANGE_S = (0.0, 9e9)
MAX_RUN_FRAMES = 1_000_000
"""Frames in one run at the full rate: 28 h at 10 fps; more is a typo (the plan is held in memory)."""


def _in_range(value: float, bounds: tuple[float, float], unit: str, why: str) -> float:
    """``value`` if it lies in ``bounds``; a ``ValueError`` saying why the range otherwise."""
    low, high = bounds
    if not low <= value <= high:
        raise ValueError(f"{value:g} {unit} is outside {low:g}-{high:g} {unit} ({why})")
    return value


def _within(bounds: tuple[float, float], unit: str, why: str) -> AfterValidator:
    """A field check: ``Annotated[float, _within(...)]``."""
    return AfterValidator(lambda value: _in_range(value, bounds, unit, why))


ImageSide = Annotated[int, _within(IMAGE_SIDE_RANGE_PX, "px", "what a stereo matcher works on")]


class ScenarioError(InputError):
    """A scenario that cannot be flown; the message names the file (or run) and the problem."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class CalibrationError(_Strict):
    """How the rig that films differs from the calibration written beside the images (zero: ideal).

    A real rig's calibration is never exact: calibrated in a fresh-water tank and flown in sea
    water, a flat port's effective focal length grows with the refractive index (1.333 -> 1.339,
    +0.5 %), and the cameras' relative orientation is known to a few hundredths of a degree and
    shifts with pressure and handling. The images are rendered with the true rig; ``sensor.yaml``
    holds the nominal one, as a navigator would receive it.
    """

    focal_scale: float = Field(0.0, gt=-0.05, lt=0.05, description="true focal / written focal - 1")
    baseline_scale: float = Field(0.0, gt=-0.05, lt=0.05, description="true baseline / written - 1")
    right_rotation_deg: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="the right camera's true rotation about its x, y, z axes"
    )

    @model_validator(mode="after")
    def _small_rotation(self) -> CalibrationError:
        if max(abs(a) for a in self.right_rotation_deg) > 1.0:
            angles = self.right_rotation_deg
            raise ValueError(f"right_rotation_deg {angles} is too large for a calibration residual (> 1 deg)")
        return self


class CameraConfig(_Strict):
    """The stereo rig: rectified pinhole pair, frame rate and mounting on the vehicle."""

    width: ImageSide = 1200
    height: ImageSide = 900
    hfov_deg: float = Field(70.0, gt=0, lt=170)
    baseline: Annotated[float, _within(BASELINE_RANGE_M, "m", "a real stereo rig's baseline")] = 0.25
    fps: Annotated[float, _within(FPS_RANGE, "fps", "what survey cameras record at")] = 10.0
    pitch_deg: float = Field(0.0, ge=-60, le=60, description="0 = straight down, + = tilted forward")
    calibration_error: CalibrationError = CalibrationError()

    @model_validator(mode="after")
    def _real_rig(self) -> CameraConfig:
        try:
            check_camera_bounds(self.stereo_camera())
        except ValueError as exc:  # the focal length: the one bound no single field holds
            raise ValueError(f"{exc} (from width {self.width} and hfov_deg {self.hfov_deg:g})") from exc
        return self

    def stereo_camera(self) -> StereoCamera:
        """The rig as calibrated: the ``StereoCamera`` written into the mission's ``sensor.yaml``."""
        return StereoCamera.from_fov(self.width, self.height, self.hfov_deg, self.baseline)

    def filming_rig(self) -> tuple[StereoCamera, np.ndarray]:
        """The rig that renders the images: its intrinsics and ``T_left_right``, calibration error applied."""
        nominal = self.stereo_camera()
        err = self.calibration_error
        scale = 1.0 + err.focal_scale
        camera = replace(nominal, fx=nominal.fx * scale, fy=nominal.fy * scale)
        baseline = nominal.baseline * (1.0 + err.baseline_scale)
        T_left_right = make_T(exp_so3(np.radians(err.right_rotation_deg)), (baseline, 0.0, 0.0))
        return camera, T_left_right


class NavNoise(_Strict):
    """Coarse navigation (INS/DVL/USBL-like) error model: white noise plus a wandering xy bias."""

    position_sigma_m: float = Field(0.3, ge=0)
    bias_sigma_m: float = Field(0.6, ge=0)
    bias_tau_s: float = Field(120.0, gt=0)
    depth_sigma_m: float = Field(0.05, ge=0)
    attitude_sigma_deg: float = Field(1.0, ge=0)
    altitude_sigma_m: float = Field(0.03, ge=0)


class Disturbance(_Strict):
    """Amplitudes (standard deviations) of the small motions around the planned path."""

    sway_m: float = Field(0.08, ge=0)
    heave_m: float = Field(0.03, ge=0)
    roll_deg: float = Field(1.0, ge=0)
    pitch_deg: float = Field(0.7, ge=0)
    yaw_deg: float = Field(0.5, ge=0)


class ObjectAnchor(_Strict):
    """A waypoint relative to an SPS object: its footprint centre plus an offset along the SPS
    axes (``frame: sps``) or along the object's own x, y axes (``frame: object``, turns with it)."""

    object: str
    offset: tuple[float, float] = (0.0, 0.0)
    frame: Literal["sps", "object"] = "sps"


def _waypoint_kind(value: Any) -> str:
    return "object" if isinstance(value, dict | ObjectAnchor) else "xy"


Waypoint = Annotated[
    Annotated[tuple[float, float], Tag("xy")] | Annotated[ObjectAnchor, Tag("object")],
    Discriminator(_waypoint_kind),
]


class RunConfig(_Strict):
    """One run: a smooth path through the waypoints at constant speed, following the terrain."""

    name: str = Field(pattern=r"^[A-Za-z0-9_-]+$")
    waypoints: list[Waypoint] = Field(min_length=2)
    speed_mps: Annotated[float, _within(SPEED_RANGE_MPS, "m/s", "how fast an AUV flies")] = 0.5
    altitude_m: float | list[float] = 4.0
    object_clearance_m: float | list[float] = 3.0
    turn_radius_m: float = Field(2.5, gt=0)
    start_time_s: Annotated[
        float, _within(START_TIME_RANGE_S, "s", "nanosecond timestamps must fit in 64 bits")
    ] = 0.0
    disturbance: Disturbance = Disturbance()

    @field_validator("altitude_m")
    @classmethod
    def _sensible_altitude(cls, value: float | list[float]) -> float | list[float]:
        for altitude in value if isinstance(value, list) else [value]:
            _in_range(altitude, ALTITUDE_RANGE_M, "m", "a camera survey's height above the seabed")
        return value

    @model_validator(mode="after")
    def _profiles_match_waypoints(self) -> RunConfig:
        for key in ("altitude_m", "object_clearance_m"):
            values = getattr(self, key)
            if isinstance(values, list) and len(values) != len(self.waypoints):
                raise ValueError(f"{key} lists {len(values)} values for {len(self.waypoints)} waypoints")
        return self


class Scenario(_Strict):
    """A whole simulated mission: one scene, one rig, several runs."""

    version: int = SCENARIO_VERSION
    seed: int = Field(0, ge=0)
    water: WaterPreset = "coastal"
    camera: CameraConfig = CameraConfig()
    nav: NavNoise = NavNoise()
    runs: list[RunConfig] = Field(min_length=1)

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        if self.version != SCENARIO_VERSION:
            raise ValueError(f"unsupported scenario version {self.version} (expected {SCENARIO_VERSION})")
        names = [r.name for r in self.runs]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"duplicate run names: {', '.join(dupes)}")
        for run in self.runs:
            self._check_frame_count(run)
        return self

    def _check_frame_count(self, run: RunConfig) -> None:
        """Refuse a run of more than ``MAX_RUN_FRAMES`` frames; counted from the straight legs
        between its waypoints where they are all x, y (object anchors need the scene)."""
        if any(isinstance(w, ObjectAnchor) for w in run.waypoints):
            return
        length = float(np.linalg.norm(np.diff(np.asarray(run.waypoints), axis=0), axis=1).sum())
        frames = int(np.floor(length / run.speed_mps * self.camera.fps + 1e-9)) + 1
        if frames > MAX_RUN_FRAMES:
            raise ValueError(
                f"run {run.name!r}: {length:.0f} m at {run.speed_mps:g} m/s and {self.camera.fps:g} fps "
                f"is {frames:,} frames (at most {MAX_RUN_FRAMES:,} a run)"
            )

    def run(self, name: str) -> RunConfig:
        """The run with this name; ``ScenarioError`` naming the known runs otherwise."""
        for r in self.runs:
            if r.name == name:
                return r
        known = ", ".join(r.name for r in self.runs)
        raise ScenarioError(f"scenario has no run {name!r}; known runs: {known}")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file; raises ``ScenarioError`` with a one-line message."""
    return load_yaml_model(path, Scenario, "scenario", ScenarioError)


def preset_names() -> list[str]:
    """Names of the built-in scenarios."""
    return sorted(p.stem for p in PRESETS_DIR.glob("*.yaml"))


def load_preset(name: str) -> Scenario:
    """A built-in scenario by name (``paper``: the paper's survey + near/far working runs)."""
    path = PRESETS_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ScenarioError(f"unknown scenario preset {name!r}; available: {', '.join(preset_names())}")
    return load_scenario(path)
