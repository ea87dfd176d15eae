"""The SPS model file: the subsea production system's objects, their poses and feature points.

YAML layout (metres, SPS frame z up)::

    version: 1
    frame: sps
    objects:
      - id: manifold
        kind: manifold
        T_sps_obj: [[1,0,0,x], [0,1,0,y], [0,0,1,z], [0,0,0,1]]   # object -> SPS, row-major
        feature_points: [[x, y, z], ...]                          # object frame, >= 3
        bbox_min: [x, y, z]        # optional, object frame: the mesh's axis-aligned box
        bbox_max: [x, y, z]
        mesh: meshes/manifold.ply  # optional, relative to the model file

Validated on load with pydantic; every problem is reported as one line naming the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, field_validator, model_validator

from vcrn.errors import InputError
from vcrn.yamlfile import load_yaml_model

SPS_MODEL_VERSION = 1


class SpsModelError(InputError):
    """An SPS model file that cannot be used; the message names the file and the problem."""


def _finite(values: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{what} contains NaN or infinite values")


class SpsObject(BaseModel):
    """One structure of the cluster, with its own coordinate system."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str
    kind: str = "structure"
    T_sps_obj: list[list[float]]
    feature_points: list[list[float]]
    bbox_min: list[float] | None = None
    bbox_max: list[float] | None = None
    mesh: str | None = None

    @field_validator("T_sps_obj")
    @classmethod
    def _rigid(cls, v: list[list[float]]) -> list[list[float]]:
        T = np.asarray(v, dtype=float)
        if T.shape != (4, 4):
            raise ValueError(f"T_sps_obj must be 4x4, got shape {T.shape}")
        _finite(T, "T_sps_obj")
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError("T_sps_obj rotation is not orthonormal with det +1")
        if not np.allclose(T[3], [0, 0, 0, 1]):
            raise ValueError("T_sps_obj last row must be [0, 0, 0, 1]")
        return v

    @field_validator("feature_points")
    @classmethod
    def _points(cls, v: list[list[float]]) -> list[list[float]]:
        P = np.asarray(v, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3:
            raise ValueError(f"feature_points must be a list of [x, y, z], got shape {P.shape}")
        if len(P) < 3:
            raise ValueError(f"needs at least 3 feature points, got {len(P)}")
        _finite(P, "feature_points")
        sv = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
        if sv[1] < 1e-6 * max(sv[0], 1e-12):
            raise ValueError("feature points are collinear: the object's pose would be undetermined")
        return v

    @field_validator("bbox_min", "bbox_max")
    @classmethod
    def _box(cls, v: list[float] | None) -> list[float] | None:
        if v is not None:
            if len(v) != 3:
                raise ValueError("bounding box corners must be [x, y, z]")
            _finite(np.asarray(v, dtype=float), "bounding box")
        return v

    @property
    def T(self) -> np.ndarray:
        """``T_sps_obj`` as a 4x4 array."""
        return np.asarray(self.T_sps_obj, dtype=float)

    @property
    def points(self) -> np.ndarray:
        """Feature points (N, 3) in the object frame."""
        return np.asarray(self.feature_points, dtype=float)


class SpsModel(BaseModel):
    """All objects of one SPS cluster, in the SPS frame."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    version: int = SPS_MODEL_VERSION
    frame: str = "sps"
    objects: list[SpsObject]

    @model_validator(mode="after")
    def _check(self) -> SpsModel:
        if self.version != SPS_MODEL_VERSION:
            raise ValueError(f"unsupported SPS model version {self.version} (expected {SPS_MODEL_VERSION})")
        if not self.objects:
            raise ValueError("the model has no objects")
        ids = [o.id for o in self.objects]
        dupes = sorted({i for i in ids if ids.count(i) > 1})
        if dupes:
            raise ValueError(f"duplicate object ids: {', '.join(dupes)}")
        return self

    def get(self, object_id: str) -> SpsObject:
        """The object with this id; ``KeyError`` naming the known ids otherwise."""
        for o in self.objects:
            if o.id == object_id:
                return o
        raise KeyError(f"unknown SPS object id {object_id!r}; known: {', '.join(o.id for o in self.objects)}")

    def save(self, path: str | Path) -> None:
        """Write the model as YAML."""
        Path(path).write_text(yaml.safe_dump(self.model_dump(exclude_none=True), sort_keys=False))


def load_sps_model(path: str | Path) -> SpsModel:
    """Read and validate an SPS model file; raises ``SpsModelError`` with a one-line message."""
    return load_yaml_model(path, SpsModel, "SPS model", SpsModelError)
