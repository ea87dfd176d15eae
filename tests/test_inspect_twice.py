"""The network grows (paper section 2): a second inspection run over the same ground finds and uses
the PR1s the first inspection run added where the survey formed none.

The second run starts far from the survey start (by coarse navigation), over ground only the first
inspection run covered, so it is linked to WCS1 at one of that run's PR1s and then references more
of them on its way back towards the survey.
"""

from __future__ import annotations

import numpy as np
import pytest

from vcrn.core.geometry import inv_T
from vcrn.datasets.nav import NavFixes
from vcrn.navigation.config import Config
from vcrn.navigation.navigator import Navigator
from vcrn.network.store import NetworkStore
from vcrn.sim.warped_texture import WarpedTextureSequence

from helpers.plane_site import CONFIG, NAV, path

pytestmark = pytest.mark.slow  # the inner loop (-m 'not slow') leaves these out


def coarse_navigation(seq: WarpedTextureSequence, seed: int) -> NavFixes:
    """INS/USBL-like fixes: the true positions with 10 cm noise, claimed good to 20 cm."""
    rng = np.random.default_rng(seed)
    n, xyz = len(seq), seq.ground_truth.positions
    timestamps_ns = np.round(seq.timestamps * 1e9).astype(np.int64)
    return NavFixes(
        timestamps_ns, xyz + rng.normal(0, 0.1, (n, 3)), np.zeros((n, 3)), xyz[:, 2].copy(), np.full(n, 0.2)
    )


def fly(store, world, poses, name: str, kind: str, seed: int):
    """One run over the shared seabed, position by position."""
    seq = WarpedTextureSequence(CONFIG, poses)
    seq._texture, seq._origin = world._texture, world._origin  # one seabed for all runs
    navigator = Navigator(
        store, seq.camera, None, name, kind, coarse_navigation(seq, seed), Config(navigator=NAV)
    )
    for frame in seq:
        navigator.process(frame)
    return navigator, seq


@pytest.fixture(scope="module")
def inspected_twice(tmp_path_factory):
    """A 1.5 m survey; a first inspection from its start to 5 m; a second one from 4.5 m back."""
    world = WarpedTextureSequence(CONFIG, path([-2, -2, 2.5], [7, 2, 2.5], 0, 0, 2))
    store = NetworkStore.create(tmp_path_factory.mktemp("net") / "net.sqlite")
    survey, survey_seq = fly(store, world, path([0, 0, 2.5], [1.5, 0, 2.5], 0, 5, 12), "survey", "survey", 1)
    first = fly(store, world, path([0.2, 0.3, 2.6], [5.0, 0.3, 2.5], 10, 0, 16), "first", "inspection", 2)
    second = fly(
        store, world, path([4.5, -0.2, 2.5], [2.5, -0.3, 2.6], 170, 180, 8), "second", "inspection", 3
    )
    return store, survey_seq.ground_truth.poses[0], survey, first, second


def test_second_inspection_links_at_and_references_the_pr1s_the_first_one_added(inspected_twice) -> None:
    store, T_world_w1, survey, (first, first_seq), (second, second_seq) = inspected_twice
    survey_reach = max(p.position_w1[0] for p in store.reference_points(run_id=survey.run.id))
    added = {p.id: p for p in store.reference_points(run_id=first.run.id, kind="PR1")}
    beyond = {i for i, p in added.items() if p.position_w1[0] > survey_reach + 1.0}
    assert len(beyond) >= 3, (
        f"the first inspection added PR1s at {[p.position_w1[0] for p in added.values()]}"
    )

    run = store.get_run(second.run.id)
    assert run.link_method == "reference-point" and run.link_point_id in beyond
    accepted = [e for e in second.events if e["kind"] == "PR1" and e["accepted"]]
    used = [e for e in accepted if e["id"] in beyond]
    assert len({e["id"] for e in used}) >= 2, [(e["position"], e["id"]) for e in accepted]
    for e in used:
        point = added[e["id"]]
        # its own true error: the first run's estimate against the truth at the point's position
        T_w1_pr_true = inv_T(T_world_w1) @ first_seq.ground_truth.poses[point.position_index]
        point_error = np.linalg.norm(point.position_w1 - T_w1_pr_true[:3, 3])
        T_w1_cam_true = inv_T(T_world_w1) @ second_seq.ground_truth.poses[e["position"]]
        after = second.estimates[e["position"]].T_w1_cam
        assert np.allclose(after, e["T_after"])  # the reference is applied at that position
        assert np.linalg.norm(after[:3, 3] - T_w1_cam_true[:3, 3]) <= point_error + 0.03, e


def test_second_inspection_is_in_wcs1_from_its_link_on_and_accurate(inspected_twice) -> None:
    store, T_world_w1, _, _, (second, second_seq) = inspected_twice
    link = store.get_run(second.run.id).link_position_index
    assert link > 0 and all(e.T_w1_cam is None for e in second.estimates[:link])
    for estimate, T_world_cam in zip(
        second.estimates[link:], second_seq.ground_truth.poses[link:], strict=True
    ):
        T_w1_cam_true = inv_T(T_world_w1) @ T_world_cam
        assert np.linalg.norm(estimate.T_w1_cam[:3, 3] - T_w1_cam_true[:3, 3]) < 0.03
