"""The virtual scene: layout, height queries, feature points, texture determinism."""

from __future__ import annotations

import numpy as np
import pytest

from vcrn.core.geometry import transform_points
from vcrn.datasets.sps import load_sps_model
from vcrn.sim.objects import top_corners
from vcrn.sim.scene import build_scene
from vcrn.sim.texture import BLOCK_SIZE, SeabedTexture


@pytest.fixture(scope="module")
def scene():
    return build_scene(0)


def test_same_seed_same_scene_other_seed_other_seafloor(scene):
    again = build_scene(0)
    assert np.array_equal(again.heights, scene.heights)
    assert again.sps_model == scene.sps_model
    other = build_scene(1)
    assert not np.allclose(other.heights, scene.heights)


def test_extent_and_relief(scene):
    assert scene.extent == (-50.0, 50.0, -30.0, 30.0)
    assert scene.grid_x[0] == -50.0 and scene.grid_x[-1] == 50.0
    assert scene.grid_y[0] == -30.0 and scene.grid_y[-1] == 30.0
    assert abs(scene.seafloor_height(np.array([0.0]), np.array([0.0]))[0]) < 0.05
    h = scene.heights
    assert 0.3 < h.max() - h.min() < 3.0  # gentle relief, not flat
    slope = np.hypot(*np.gradient(h, scene.grid_y, scene.grid_x))
    assert np.percentile(slope, 50) < 0.3


def test_seafloor_height_interpolates_the_mesh(scene):
    i, j = 321, 123
    x, y = scene.grid_x[i], scene.grid_y[j]
    assert scene.seafloor_height(np.array([x]), np.array([y]))[0] == pytest.approx(scene.heights[j, i])
    # the mid-point of the shared diagonal lies on both triangles of the cell
    mid = scene.seafloor_height(np.array([x + 0.05]), np.array([y + 0.05]))[0]
    assert mid == pytest.approx(0.5 * (scene.heights[j, i] + scene.heights[j + 1, i + 1]))


def test_cluster_layout_and_feature_points(scene):
    objs = {o.id: o for o in scene.sps_model.objects}
    assert len(objs) >= 4
    assert len({o.kind for o in objs.values()}) == len(objs)
    expected = {"manifold": (0, 0), "wellhead": (6, 3), "protection": (-7, -2), "spool": (2, -6)}
    for oid, (x, y) in expected.items():
        assert objs[oid].T[:2, 3] == pytest.approx((x, y), abs=1e-9)
    yaws = [np.degrees(np.arctan2(o.T[1, 0], o.T[0, 0])) for o in objs.values()]
    assert sum(abs(((y + 45) % 90) - 45) > 5 for y in yaws) >= 3  # not axis-aligned
    for o in objs.values():
        pts = o.points
        assert 10 <= len(pts) <= 60
        assert np.all(pts >= np.asarray(o.bbox_min) - 1e-9) and np.all(pts <= np.asarray(o.bbox_max) + 1e-9)
        assert len(np.unique(np.round(pts, 6), axis=0)) == len(pts)
        assert o.bbox_max[2] <= 2.5
    spool_end = transform_points(objs["spool"].T, np.array([[13.5, 1.5, 0.0]]))[0]
    assert np.hypot(*(spool_end[:2] - [16.0, -8.0])) < 1.5


def test_objects_stand_on_the_local_seabed(scene):
    for o in scene.sps_model.objects:
        lo, hi = np.asarray(o.bbox_min), np.asarray(o.bbox_max)
        corners = np.array([[x, y, 0.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
        p = transform_points(o.T, corners)
        ground = scene.seafloor_height(p[:, 0], p[:, 1])
        assert np.all(np.abs(ground - o.T[2, 3]) < 0.3)  # buried skirts reach 0.4 m down


def test_surface_height_sees_object_tops(scene):
    for mesh, o in zip(scene.objects, scene.sps_model.objects, strict=True):
        centres = np.array([np.mean(top_corners(part), axis=0) for part in mesh.parts])
        p = transform_points(o.T, centres)
        top = scene.surface_height(p[:, 0], p[:, 1])
        assert np.all(top >= p[:, 2] - 1e-9)  # each part's top face is at or under the surface
        assert np.sum(np.abs(top - p[:, 2]) < 1e-9) >= 3  # and for uncovered parts is the surface
    x = np.array([30.0, -40.0])
    y = np.array([20.0, -25.0])
    assert scene.surface_height(x, y) == pytest.approx(scene.seafloor_height(x, y))
    assert np.all(scene.surface_height(x, y) > -1.0)


def test_sps_model_round_trips_through_yaml(scene, tmp_path):
    path = tmp_path / "sps.yaml"
    scene.sps_model.save(path)
    assert load_sps_model(path) == scene.sps_model


def test_texture_is_deterministic_and_seed_dependent():
    x = np.linspace(-40, 40, 5000)
    y = np.linspace(-25, 25, 5000) ** 2 / 25
    a = SeabedTexture(3).albedo(x, y)
    assert a.shape == (5000, 3)
    assert np.array_equal(a, SeabedTexture(3).albedo(x, y))
    assert np.abs(a - SeabedTexture(4).albedo(x, y)).mean() > 0.02
    assert a.min() >= 0.0 and a.max() <= 1.0
    assert a.std() > 0.05


def test_texture_is_not_a_shifted_copy_of_itself():
    """Two 1 m patches 20 m apart share no structure: their correlation stays near zero."""
    tex = SeabedTexture(0)
    u, v = np.meshgrid(np.arange(0, 1.0, 0.004), np.arange(0, 1.0, 0.004))
    base = tex.albedo(u + 3.0, v - 7.0).mean(axis=-1)
    base = (base - base.mean()) / base.std()
    for dx, dy in ((20.0, 0.0), (0.0, 20.0), (-25.0, 14.0)):
        other = tex.albedo(u + 3.0 + dx, v - 7.0 + dy).mean(axis=-1)
        other = (other - other.mean()) / other.std()
        spectrum = np.fft.fft2(base) * np.conj(np.fft.fft2(other))
        xcorr = np.real(np.fft.ifft2(spectrum)) / base.size
        assert np.abs(xcorr).max() < 0.3


def test_mattress_shows_dark_joints_between_blocks_of_their_own_shade():
    """The silted concrete: joints darker than the blocks they separate, blocks that differ."""
    tex = SeabedTexture(0)
    k = np.arange(40)
    # along the joint at x = 0 versus along the middles of the blocks either side of it
    y = np.linspace(-5.0, 5.0, 4000)
    joint = tex.silted(np.zeros_like(y), y).mean(axis=-1)
    inside = tex.silted(np.full_like(y, BLOCK_SIZE / 2), y).mean(axis=-1)
    assert joint.mean() < 0.6 * inside.mean()
    u = np.linspace(0.2, 0.8, 15) * BLOCK_SIZE  # inside a block, clear of its joints
    gx, gy = np.meshgrid(u, u)
    block_means = np.array([tex.silted(gx + i * BLOCK_SIZE, gy).mean() for i in k])
    assert block_means.std() > 0.08 * block_means.mean()
