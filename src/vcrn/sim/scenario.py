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

Validated with pydantic (unknown keys are errors); every problem is one line naming the file.
Checks that need the scene (waypoints on the seafloor, clearance) live in ``vcrn.sim.trajectory``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    model_validator,
)

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import exp_so3, make_T
from vcrn.errors import InputError
from vcrn.yamlfile import load_yaml_model

SCENARIO_VERSION = 1
PRESETS_DIR = Path(__file__).parent / "presets"
WaterPreset = Literal["none", "clear", "coastal", "turbid"]


class ScenarioError(InputError):
    """A scenario that cannot be flown; the message names the file (or run) and the problem."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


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

    width: int = Field(1200, gt=0)
    height: int = Field(900, gt=0)
    hfov_deg: float = Field(70.0, gt=0, lt=170)
    baseline: float = Field(0.25, gt=0)
    fps: float = Field(10.0, gt=0)
    pitch_deg: float = Field(0.0, ge=-60, le=60, description="0 = straight down, + = tilted forward")
    calibration_error: CalibrationError = CalibrationError()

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
    speed_mps: float = Field(0.5, gt=0)
    altitude_m: float | list[float] = 4.0
    object_clearance_m: float | list[float] = 3.0
    turn_radius_m: float = Field(2.5, gt=0)
    start_time_s: float = Field(0.0, ge=0)
    disturbance: Disturbance = Disturbance()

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
    seed: int = 0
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
        return self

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
