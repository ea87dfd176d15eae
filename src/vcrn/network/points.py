"""What the network stores: runs (sessions) and the reference points PR1/PR2 they formed.

Plain dataclasses with numpy arrays, no file I/O and no OpenCV types. Each one checks its own
shapes, dtypes and values on construction and raises ``ValueError`` naming the field, so a
malformed point is refused before it can reach the store (and a damaged stored one is recognised
when it is read back). Arrays handed out by the store are read-only.

Poses follow the project convention: ``T_a_b`` maps b-coordinates into a.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import shapely

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import transform_points


class PointKind(StrEnum):
    """A reference point: type 1 (seabed, pose in WCS1) or type 2 (also an object's frame)."""

    PR1 = "PR1"
    PR2 = "PR2"


class RunKind(StrEnum):
    """A survey defines WCS1; inspections link to it."""

    SURVEY = "survey"
    INSPECTION = "inspection"


class LinkMethod(StrEnum):
    """How a run's ``T_w1_w2`` was found: ``survey`` (the run defines WCS1, identity), ``start-pair``
    (matching the two start stereo pairs, paper eq. 1), ``reference-point`` (at a PR1, eq. 2 and 8)."""

    SURVEY = "survey"
    START_PAIR = "start-pair"
    REFERENCE_POINT = "reference-point"


POINT_KINDS: tuple[str, ...] = tuple(PointKind)
RUN_KINDS: tuple[str, ...] = tuple(RunKind)
LINK_METHODS: tuple[str, ...] = tuple(LinkMethod)

ORB_DESCRIPTOR_BYTES = 32
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_EYE3 = np.eye(3)
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
ORTHONORMAL_TOLERANCE = 1e-6


def check_rigid(T: np.ndarray, what: str) -> np.ndarray:
    """``T`` as a finite 4x4 float64 rigid transform; ``ValueError`` naming ``what`` otherwise."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{what} must be 4x4, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{what} contains NaN or infinite values")
    R = T[:3, :3]
    if np.abs(R.T @ R - _EYE3).max() > ORTHONORMAL_TOLERANCE or np.linalg.det(R) < 0:
        raise ValueError(f"{what} rotation is not orthonormal with det +1")
    if T[3].tolist() != [0.0, 0.0, 0.0, 1.0]:
        raise ValueError(f"{what} last row must be [0, 0, 0, 1]")
    return T


def rigid_mask(T: np.ndarray) -> np.ndarray:
    """Which of the (N, 4, 4) transforms pass :func:`check_rigid`, all at once (NaN fails)."""
    R = T[:, :3, :3]
    orthonormal = np.abs(R.transpose(0, 2, 1) @ R - _EYE3).max(axis=(1, 2)) <= ORTHONORMAL_TOLERANCE
    with np.errstate(invalid="ignore"):  # NaN rows are already caught by ``orthonormal``
        rigid = orthonormal & (np.linalg.det(R) >= 0) & (T[:, 3] == _LAST_ROW).all(axis=1)
    return rigid & np.isfinite(T[:, :3, 3]).all(axis=1)


def _array(value: np.ndarray, dtype: type, width: int, what: str) -> np.ndarray:
    a = np.asarray(value)
    if a.ndim != 2 or a.shape[1] != width:
        raise ValueError(f"{what} must have shape (N, {width}), got {a.shape}")
    return np.ascontiguousarray(a, dtype=dtype)


def _one_of(value: str, allowed: tuple[str, ...], what: str) -> None:
    if value not in allowed:
        raise ValueError(f"{what} must be one of {', '.join(allowed)}; got {value!r}")


@dataclass(frozen=True, eq=False)
class FrameFeatures:
    """The front end's results for one stereo frame, enough to reference to it without images.

    Row ``i`` of every array is one stereo-matched feature: its left-image pixel ``keypoints[i]``
    (float32, (N, 2)), ORB descriptor ``descriptors[i]`` (uint8, (N, 32)) and triangulated point
    ``points_cam[i]`` in the frame's camera frame (float32, (N, 3), metres).
    """

    keypoints: np.ndarray
    descriptors: np.ndarray
    points_cam: np.ndarray

    def __post_init__(self) -> None:
        if np.asarray(self.descriptors).dtype != np.uint8:
            raise ValueError(f"descriptors must be uint8 (ORB), got {np.asarray(self.descriptors).dtype}")
        keypoints = _array(self.keypoints, np.float32, 2, "keypoints")
        descriptors = _array(self.descriptors, np.uint8, ORB_DESCRIPTOR_BYTES, "descriptors")
        points_cam = _array(self.points_cam, np.float32, 3, "points_cam")
        if not len(keypoints) == len(descriptors) == len(points_cam):
            raise ValueError(
                f"feature arrays differ in length: {len(keypoints)} keypoints, "
                f"{len(descriptors)} descriptors, {len(points_cam)} points"
            )
        if not (np.all(np.isfinite(keypoints)) and np.all(np.isfinite(points_cam))):
            raise ValueError("keypoints or points_cam contain NaN or infinite values")
        object.__setattr__(self, "keypoints", keypoints)
        object.__setattr__(self, "descriptors", descriptors)
        object.__setattr__(self, "points_cam", points_cam)

    def __len__(self) -> int:
        return len(self.keypoints)

    def thinned(self, n: int) -> FrameFeatures:
        """At most ``n`` features, evenly through the front end's order (which spans the image and
        the pyramid levels): what a stored point keeps, to bound its size."""
        if len(self) <= n:
            return self
        keep = np.linspace(0, len(self) - 1, n).round().astype(int)
        return FrameFeatures(self.keypoints[keep], self.descriptors[keep], self.points_cam[keep])


@dataclass(frozen=True, eq=False)
class FilmingParameters:
    """What fixes the patch of ground a reference point saw (paper section 2).

    ``footprint_xy`` (float64, (M, 2), M >= 3) is the footprint polygon in the x-y coordinates of
    the plane frame whose pose in WCS1 is ``T_w1_plane`` (its z axis is the plane's normal): the
    convex hull of the frame's 3D points projected on the plane fitted to them.
    ``altitude_m`` is the camera's distance to that ground, when known.
    """

    camera: StereoCamera
    altitude_m: float | None
    T_w1_plane: np.ndarray
    footprint_xy: np.ndarray

    def __post_init__(self) -> None:
        if not isinstance(self.camera, StereoCamera):
            raise ValueError(f"camera must be a StereoCamera, got {type(self.camera).__name__}")
        if self.altitude_m is not None and not (np.isfinite(self.altitude_m) and self.altitude_m >= 0):
            raise ValueError(f"altitude_m must be finite and >= 0, got {self.altitude_m}")
        footprint = _array(self.footprint_xy, np.float64, 2, "footprint_xy")
        if len(footprint) < 3 or not np.all(np.isfinite(footprint)):
            raise ValueError("footprint_xy needs at least 3 finite vertices")
        polygon = shapely.Polygon(footprint)
        if not polygon.is_valid or polygon.area <= 0:
            raise ValueError("footprint_xy is not a simple polygon with positive area")
        object.__setattr__(self, "T_w1_plane", check_rigid(self.T_w1_plane, "T_w1_plane"))
        object.__setattr__(self, "footprint_xy", footprint)

    def footprint_polygon(self) -> shapely.Polygon:
        """The footprint as a shapely polygon in the plane's x-y coordinates."""
        return shapely.Polygon(self.footprint_xy)

    def footprint_w1(self) -> np.ndarray:
        """The footprint's vertices (M, 3) in WCS1, to compare with footprints in other planes."""
        xyz = np.column_stack([self.footprint_xy, np.zeros(len(self.footprint_xy))])
        return transform_points(self.T_w1_plane, xyz)


@dataclass(frozen=True, eq=False)
class PointSummary:
    """What the candidate search needs of a stored point, read without its feature payload.

    The navigator ranks the points near it by footprint overlap on these and loads the full
    :class:`ReferencePoint` only for the few it tries, so a search reads a few hundred bytes per
    point instead of ~60 KiB.
    """

    id: int
    kind: PointKind
    run_id: int
    position_index: int
    sigma_m: float
    rough_position: np.ndarray | None
    T_w1_plane: np.ndarray
    footprint_hull: np.ndarray  # (M, 2) float32 convex hull of the footprint, plane x-y coordinates


@dataclass(frozen=True, eq=False)
class StereoPairPng:
    """The stereo pair of a reference point, each image PNG-compressed (optional payload)."""

    left_png: bytes
    right_png: bytes

    def __post_init__(self) -> None:
        for name in ("left_png", "right_png"):
            data = getattr(self, name)
            if not isinstance(data, bytes) or not data.startswith(PNG_SIGNATURE):
                raise ValueError(f"{name} must be the bytes of a PNG file")


@dataclass(frozen=True, eq=False)
class ReferencePoint:
    """One PR1 or PR2: a position of a run with the data needed to reference to it later.

    ``T_w1_pr`` is its pose in WCS1 and ``sigma_m`` the predicted standard deviation of its
    position there (metres). ``rough_position`` is the vehicle's position from coarse navigation
    (INS/DVL/USBL, external/SPS frame) at that time, ``None`` without coarse navigation. A PR2 also
    holds the recognised ``object_id`` and ``T_obj_pr`` (its pose in that object's frame); a PR1
    holds neither. ``id`` is ``None`` until the store assigns one.
    """

    kind: PointKind
    run_id: int
    position_index: int
    timestamp: float
    T_w1_pr: np.ndarray
    sigma_m: float
    rough_position: np.ndarray | None
    filming: FilmingParameters
    features: FrameFeatures
    stereo_pair: StereoPairPng | None = None
    object_id: str | None = None
    T_obj_pr: np.ndarray | None = None
    id: int | None = None

    def __post_init__(self) -> None:
        _one_of(self.kind, POINT_KINDS, "kind")
        if self.position_index < 0:
            raise ValueError(f"position_index must be >= 0, got {self.position_index}")
        if not np.isfinite(self.timestamp):
            raise ValueError(f"timestamp must be finite, got {self.timestamp}")
        if not (np.isfinite(self.sigma_m) and self.sigma_m >= 0):
            raise ValueError(f"sigma_m must be finite and >= 0, got {self.sigma_m}")
        object.__setattr__(self, "T_w1_pr", check_rigid(self.T_w1_pr, "T_w1_pr"))
        if self.rough_position is not None:
            rough = np.asarray(self.rough_position, dtype=np.float64)
            if rough.shape != (3,) or not np.all(np.isfinite(rough)):
                raise ValueError(f"rough_position must be 3 finite numbers, got {rough!r}")
            object.__setattr__(self, "rough_position", rough)
        if not isinstance(self.features, FrameFeatures):
            raise ValueError("features must be FrameFeatures")
        if not isinstance(self.filming, FilmingParameters):
            raise ValueError("filming must be FilmingParameters")
        if self.kind == "PR2":
            if not self.object_id or self.T_obj_pr is None:
                raise ValueError("a PR2 needs object_id and T_obj_pr")
            object.__setattr__(self, "T_obj_pr", check_rigid(self.T_obj_pr, "T_obj_pr"))
        elif self.object_id is not None or self.T_obj_pr is not None:
            raise ValueError("a PR1 has no object_id or T_obj_pr")

    @property
    def position_w1(self) -> np.ndarray:
        """Its position (3,) in WCS1."""
        return self.T_w1_pr[:3, 3]


@dataclass(frozen=True, eq=False)
class Run:
    """One session over the site: the survey run (defines WCS1) or an inspection run.

    ``T_w1_w2`` maps the run's own frame (WCS2: its first camera pose) into WCS1; it is ``None``
    until an inspection run is linked, and the identity for the survey run (set when omitted).
    ``link_method`` says how it was found (see ``LINK_METHODS``); for a ``reference-point`` link,
    ``link_point_id`` is the PR1 used and ``link_position_index`` the run's position at which it
    was referenced.
    """

    name: str
    kind: RunKind
    T_w1_w2: np.ndarray | None = None
    link_method: LinkMethod | None = None
    link_position_index: int | None = None
    link_point_id: int | None = None
    id: int | None = None

    def __post_init__(self) -> None:
        if not self.name or not self.name.strip():
            raise ValueError("a run needs a non-empty name")
        _one_of(self.kind, RUN_KINDS, "run kind")
        if self.kind == "survey" and self.T_w1_w2 is None and self.link_method is None:
            object.__setattr__(self, "T_w1_w2", np.eye(4))
            object.__setattr__(self, "link_method", "survey")
        if (self.T_w1_w2 is None) != (self.link_method is None):
            raise ValueError("T_w1_w2 and link_method are given together or not at all")
        if self.T_w1_w2 is not None:
            _one_of(self.link_method, LINK_METHODS, "link_method")
            object.__setattr__(self, "T_w1_w2", check_rigid(self.T_w1_w2, "T_w1_w2"))
        if (self.kind == "survey") != (self.link_method == "survey"):
            raise ValueError("only the survey run has, and it always has, the 'survey' link")
        if self.link_method == "survey" and not np.array_equal(self.T_w1_w2, np.eye(4)):
            raise ValueError("the survey run defines WCS1: its T_w1_w2 is the identity")
        if self.link_method == "reference-point" and self.link_point_id is None:
            raise ValueError("a reference-point link needs link_point_id")

    @property
    def linked(self) -> bool:
        """Whether the run's frame is known in WCS1."""
        return self.T_w1_w2 is not None
