"""The configuration of a navigation run: one tree over every tunable stage.

Its keys are those of ``vcrn config dump``: ``navigator.*`` (the survey and inspection logic
below), ``odometry.*`` with ``odometry.frontend.*``, ``registration.*`` (referencing) and
``recognition.*`` with ``recognition.corners.*``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from vcrn import config as config_file
from vcrn.odometry.stereo_odometry import OdometryConfig
from vcrn.params import Count, Fraction, NonNegative, NonNegativeInt, Positive
from vcrn.recognition.recognizer import RecognitionParams
from vcrn.referencing.registration import RegistrationConfig

CONFIG_FILE = "config.yaml"
"""The configuration a command writes into its result folder."""


@dataclass(frozen=True)
class NavigatorConfig:
    """Parameters of the survey and inspection logic (tuned on simulated runs)."""

    drift_per_m: Positive = 0.01  # predicted sigma growth per metre flown since the last reference
    rotation_drift_deg_per_m: NonNegative = 0.01  # the same for the orientation, deg per metre
    reference_sigma_m: NonNegative = 0.01  # sigma a registration adds to its reference point's, m
    # the survey forms PR1s on its first metres only, where its drift is small: 25 s at 0.5 m/s,
    # as the specified survey (PR1s on its first 20-30 s) and the paper's (positions 9 and 18 s)
    survey_pr1_distance_m: NonNegative = 12.5  # distance the survey forms PR1s over, m
    pr1_spacing_m: Positive = 1.0  # distance between PR1s (m): footprints overlap along the path
    inspection_pr1_max_sigma_m: NonNegative = 0.04  # later runs add PR1s where their sigma is below this, m
    reference_every: Count = 1  # positions between referencing attempts
    reference_min_sigma_m: NonNegative = 0.03  # below this predicted error (m) VO is as good as a reference
    only_gainful_references: bool = True  # use a reference only where it lowers the predicted error
    recognition_every: Count = 3  # positions between direct recognition attempts
    neighbourhood_m: NonNegative = 1.5  # half-size of the search box (m), grown by 3 sigma
    near_start_m: NonNegative = 3.0  # coarse-navigation distance that counts as a near start, m
    min_footprint_overlap: Fraction = 0.3  # footprint overlap a candidate needs (of the smaller area)
    max_candidates: Count = 3  # most stored points tried per referencing attempt
    own_point_min_age: NonNegativeInt = 30  # positions before a run may reference its own new points
    point_max_features: Count = 1200  # features a stored point keeps (52 bytes each: <= 64 KB)
    sps_fit_min_positions: Count = 5  # positions with WCS1 and SPS poses before T_sps_w1 is fitted


@dataclass(frozen=True)
class Config:
    """Every tunable parameter of a navigation run."""

    navigator: NavigatorConfig = field(default_factory=NavigatorConfig)  # survey and inspection logic
    odometry: OdometryConfig = field(default_factory=OdometryConfig)  # stereo VO and its front end
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)  # referencing to points
    recognition: RecognitionParams = field(default_factory=RecognitionParams)  # SPS object recognition


def load_config(path: Path | None = None, settings: tuple[str, ...] | list[str] = ()) -> Config:
    """The defaults, changed by a YAML file (``--config``) and then by ``key=value`` settings (``--set``)."""
    return config_file.load_config(Config(), path, settings)


def write_config(config: Config, folder: Path) -> Path:
    """``config.yaml`` in a result folder: the configuration the run used, every key written."""
    path = folder / CONFIG_FILE
    path.write_text(config_file.dump_config(config))
    return path
