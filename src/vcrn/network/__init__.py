"""The virtual coordinate reference network (paper sections 2 and 3.1): runs and reference points.

A survey run forms the first reference points; inspection runs reference them and add more, so
the network grows with every session. This package holds what a point is and where it lives:

- ``points``: the records. ``ReferencePoint`` (PR1, or PR2 with its object id and ``T_obj_pr``)
  with its pose ``T_w1_pr``, predicted sigma, rough position from coarse navigation, filming
  parameters (camera, altitude, footprint polygon) and the front end's ``FrameFeatures``
  (keypoints, ORB descriptors, 3D points), optionally the PNG stereo pair; ``Run`` with its link
  ``T_w1_w2`` to the survey frame WCS1 and how it was found.
- ``store``: ``NetworkStore``, one SQLite file with R*Tree look-ups by WCS1 position and by rough
  position, a checked schema version, and transactions that keep the file consistent even when
  the process is killed.

Typical use::

    with NetworkStore.create("site.vcrn") as net:
        survey_id = net.add_run(Run(name="survey", kind="survey"))
        point_id = net.add_reference_point(ReferencePoint(kind="PR1", run_id=survey_id, ...))

    with NetworkStore.open("site.vcrn", readonly=True) as net:
        for point_id in net.query_w1_box(x - r, x + r, y - r, y + r):
            point = net.get_reference_point(point_id)
"""

from vcrn.network.points import (
    LINK_METHODS,
    POINT_KINDS,
    RUN_KINDS,
    FilmingParameters,
    FrameFeatures,
    PointSummary,
    ReferencePoint,
    Run,
    StereoPairPng,
)
from vcrn.network.store import SCHEMA_VERSION, NetworkFileError, NetworkStore

__all__ = [
    "LINK_METHODS",
    "POINT_KINDS",
    "RUN_KINDS",
    "SCHEMA_VERSION",
    "FilmingParameters",
    "FrameFeatures",
    "NetworkFileError",
    "NetworkStore",
    "PointSummary",
    "ReferencePoint",
    "Run",
    "StereoPairPng",
]
