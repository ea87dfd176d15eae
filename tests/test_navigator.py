"""Survey and inspection runs over a textured plane: the WCS1 link (near start by the start pairs,
far start at a PR1), PR1 references resetting the drift, the network growing."""

import json

import numpy as np
import pytest

from vcrn.core.geometry import exp_so3, inv_T, make_T
from vcrn.navigation.config import Config, NavigatorConfig
from vcrn.navigation.navigator import Navigator, footprint_overlaps
from vcrn.network import PointSummary
from vcrn.network.store import NetworkStore
from vcrn.sim.warped_texture import WarpedTextureSequence

from helpers.plane_site import CONFIG, NAV, fly, path

pytestmark = pytest.mark.slow  # the inner loop (-m 'not slow') leaves these out


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """A survey along +x, and a seabed texture that covers all the runs below."""
    every = np.concatenate(
        [path([0, 0, 2.5], [1.5, 0, 2.5], 0, 0, 2), path([-2, -2, 2.5], [3, 2, 2.5], 0, 0, 2)]
    )
    world = WarpedTextureSequence(CONFIG, every)
    store = NetworkStore.create(tmp_path_factory.mktemp("net") / "net.sqlite")
    survey, seq = fly(store, path([0, 0, 2.5], [1.5, 0, 2.5], 0, 5, 31), "survey", "survey", world)
    return store, world, survey, seq.ground_truth.poses[0]


def true_w1(T_world_survey0, T_world_cam):
    return inv_T(T_world_survey0) @ T_world_cam


def test_survey_forms_pr1s_on_its_initial_segment_only(site):
    store, _, survey, _ = site
    points = list(store.reference_points(kind="PR1"))
    assert len(points) >= 4
    assert all(np.linalg.norm(p.position_w1) <= NAV.survey_pr1_distance_m + 0.1 for p in points)
    assert survey.events == []


def test_near_start_links_by_the_start_pairs_and_references_pr1s(site):
    store, world, _, T0 = site
    poses = path([0.4, 0.5, 2.6], [0.3, -0.6, 2.5], 25, 5, 25)
    nav, seq = fly(store, poses, "near", "inspection", world)
    run = store.get_run(nav.run.id)
    assert run.link_method == "start-pair"
    link = [e for e in nav.events if e["kind"] == "start-link"]
    assert link and link[0]["accepted"]
    accepted = [e for e in nav.events if e["kind"] == "PR1" and e["accepted"]]
    assert len(accepted) >= 2
    for est, T in zip(nav.estimates, seq.ground_truth.poses, strict=True):
        assert np.linalg.norm(est.T_w1_cam[:3, 3] - true_w1(T0, T)[:3, 3]) < 0.03
    json.dumps(nav.events)  # the events are plain JSON


def test_far_start_is_linked_at_the_first_pr1_it_meets(site):
    store, world, _, T0 = site
    poses = path([1.2, 1.8, 2.5], [0.7, -0.8, 2.5], -30, -10, 35)
    nav, seq = fly(store, poses, "far", "inspection", world)
    run = store.get_run(nav.run.id)
    assert run.link_method == "reference-point"
    first = next(i for i, e in enumerate(nav.estimates) if e.T_w1_cam is not None)
    assert first > 0, "positions before the link are in WCS2 only"
    assert all(e.T_w1_cam is None for e in nav.estimates[:first])
    for est, T in zip(nav.estimates[first:], seq.ground_truth.poses[first:], strict=True):
        assert np.linalg.norm(est.T_w1_cam[:3, 3] - true_w1(T0, T)[:3, 3]) < 0.03


def test_kitti_even_frames_survey_odd_frames_inspect(tmp_path, kitti06):
    """Real images: a network from the even frames, an inspection run on the odd frames (about
    0.6 m away); no coarse navigation, so the start link is tried first. Every reference is used
    (not only those that lower the predicted error), to test the registrations on real images."""
    from vcrn.datasets import open_dataset

    ds = open_dataset(kitti06)
    gt = ds.ground_truth.poses
    store = NetworkStore.create(tmp_path / "kitti.sqlite")
    # a car covers 1.8 m between even frames: its survey forms PR1s over 12 m, not the AUV's 6
    even = NavigatorConfig(recognition_every=10**9, survey_pr1_distance_m=12.0)
    survey = Navigator(store, ds.camera, None, "even", "survey", None, Config(navigator=even))
    for i in range(0, len(ds), 2):
        survey.process(ds[i])
    every_reference = NavigatorConfig(
        recognition_every=10**9, survey_pr1_distance_m=12.0, only_gainful_references=False
    )
    inspect = Navigator(store, ds.camera, None, "odd", "inspection", None, Config(navigator=every_reference))
    odd = list(range(1, len(ds), 2))
    for i in odd:
        inspect.process(ds[i])
    assert store.get_run(inspect.run.id).link_method == "start-pair"
    accepted = [e for e in inspect.events if e["accepted"] and e["kind"] in ("PR1", "start-link")]
    assert len(accepted) >= 5
    for e in accepted:
        pr = store.get_reference_point(e["id"])
        frame_pr = 2 * pr.position_index
        frame_cur = odd[e["position"]]
        true = inv_T(gt[frame_pr]) @ gt[frame_cur]
        if e["kind"] == "start-link":
            est = inv_T(pr.T_w1_pr) @ store.get_run(inspect.run.id).T_w1_w2
        else:
            est = inv_T(pr.T_w1_pr) @ np.asarray(e["T_after"])
        assert np.linalg.norm(est[:3, 3] - true[:3, 3]) <= 0.10, e


def test_footprint_overlap_is_measured_on_each_points_ground_plane():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])

    def summary(T_w1_plane: np.ndarray) -> PointSummary:
        return PointSummary(1, "PR1", 1, 0, 0.01, None, T_w1_plane, square.astype(np.float32))

    level = make_T(np.eye(3), [0.0, 0.0, 3.0])
    shifted = make_T(np.eye(3), [1.0, 0.0, 3.0])  # its footprint covers WCS1 x in [1, 3]
    turned = make_T(exp_so3([0.0, 0.0, np.pi / 2]), [2.0, 0.0, 3.0])  # same square, turned frame
    far = make_T(np.eye(3), [10.0, 0.0, 3.0])
    outline = np.column_stack([square, np.full(4, 3.2)])  # 0.2 m off the plane: no matter
    overlap = footprint_overlaps(outline, [summary(T) for T in (level, shifted, turned, far)])
    np.testing.assert_allclose(overlap, [1.0, 0.5, 1.0, 0.0], atol=1e-9)
    collinear = np.array([[0.0, 0.0, 3.0], [1.0, 0.0, 3.0], [2.0, 0.0, 3.0]])
    assert footprint_overlaps(collinear, [summary(level)])[0] == 0.0
