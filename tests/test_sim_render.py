"""Rendering: the interface, GL vs ray-cast agreement, corners from the pixels, texture matching."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import exp_so3, inv_T, make_T, transform_points
from vcrn.errors import InputError
from vcrn.sim import render_gl
from vcrn.sim.albedo_atlas import SLOTS_PER_SIDE, TILE, AlbedoAtlas, ground_box
from vcrn.sim.render import make_renderer, right_camera_in_left
from vcrn.sim.scene import build_scene
from vcrn.sim.water import NOISE_FIELD, noise_field, noise_offset, post_process, water_model

pytestmark = pytest.mark.slow  # the inner loop (-m 'not slow') leaves these out

DOWN = np.diag([1.0, -1.0, -1.0])  # camera looking straight down, image x along SPS +x
CAMERA = StereoCamera.from_fov(1200, 900, 70.0, 0.25)


def Rz(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def looking_down(scene, x: float, y: float, yaw: float, altitude: float) -> np.ndarray:
    """``T_sps_cam`` at ``altitude`` above what lies beneath (x, y), heading ``yaw``."""
    z = scene.surface_height(np.array([x]), np.array([y]))[0] + altitude
    return make_T(Rz(yaw) @ DOWN, (x, y, z))


@pytest.fixture(scope="module")
def scene():
    return build_scene(0)


@pytest.fixture(scope="module")
def gl_none(scene):
    r = make_renderer(scene, CAMERA, water="none", backend="gl")
    yield r
    r.close()


def test_render_output_contract(scene, gl_none):
    T = looking_down(scene, 20.0, 10.0, 0.0, 4.0)
    out = gl_none.render(T)
    for img in (out.left, out.right):
        assert img.shape == (900, 1200, 3) and img.dtype == np.uint8
        assert 40 < img.mean() < 220 and img.std() > 10
    assert out.depth.shape == (900, 1200) and out.depth.dtype == np.float32
    # the principal ray hits the seabed straight below: its z-depth is the altitude
    c = gl_none.render(T).depth[450, 600]  # cy = 449.5: the ray between rows 449 and 450
    assert c == pytest.approx(4.0, abs=0.02)
    assert np.all(np.isfinite(out.depth)) and out.depth.min() > 3.0
    # the right camera sits at +baseline along x: a seabed point shifts left by bf / z
    gl = cv2.cvtColor(out.left, cv2.COLOR_RGB2GRAY)
    gr = cv2.cvtColor(out.right, cv2.COLOR_RGB2GRAY)
    patch = gl[400:500, 550:650]
    score = cv2.matchTemplate(gr[400:500, 450:650], patch, cv2.TM_CCOEFF_NORMED)
    shift = 100 - np.unravel_index(np.argmax(score), score.shape)[1]
    assert shift == pytest.approx(CAMERA.bf / 4.0, abs=1.5)


def test_bad_arguments_are_refused(scene):
    with pytest.raises(InputError, match="water"):
        make_renderer(scene, CAMERA, water="murky")
    with pytest.raises(InputError, match="backend"):
        make_renderer(scene, CAMERA, backend="vulkan")


def test_bad_pose_is_refused(gl_none):
    with pytest.raises(ValueError):
        gl_none.render(np.eye(3))
    with pytest.raises(ValueError):
        gl_none.render(np.diag([2.0, 1.0, 1.0, 1.0]))


def test_deterministic_and_noise_seeded_by_seed_and_frame(scene):
    T = looking_down(scene, -20.0, 15.0, 30.0, 4.0)
    small = StereoCamera.from_fov(400, 300, 70.0, 0.25)
    r = make_renderer(scene, small, water="coastal", seed=5, backend="gl")
    a, b, c = r.render(T, 7), r.render(T, 7), r.render(T, 8)
    r.close()
    r = make_renderer(scene, small, water="coastal", seed=6, backend="gl")
    d = r.render(T, 7)
    r.close()
    assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
    for other in (c, d):
        diff = np.abs(a.left.astype(int) - other.left.astype(int))
        assert 0.3 < diff.mean() < 8.0  # only the sensor noise differs
        assert np.array_equal(a.depth, other.depth)


def sensor_effects_in_float64(water, radiance, camera, camera_index, seed, frame_index):
    """water.py's definition of the sensor effects, step by step in float64 with a power per pixel."""
    taps = water.blur_weights()
    img = cv2.sepFilter2D(radiance, cv2.CV_64F, taps, taps, borderType=cv2.BORDER_REPLICATE)
    xn = (np.arange(camera.width) - camera.cx) / camera.fx
    yn = (np.arange(camera.height) - camera.cy) / camera.fy
    img *= ((1.0 + xn[None, :] ** 2 + yn[:, None] ** 2) ** (-2.0 * water.vignetting))[..., None]
    ox, oy = noise_offset(seed, frame_index, camera_index)
    rows = (np.arange(camera.height) + oy) % NOISE_FIELD
    cols = (np.arange(camera.width) + ox) % NOISE_FIELD
    noise = noise_field(seed)[rows[:, None], cols[None, :]].astype(np.float64)
    img += np.sqrt(water.read_noise**2 + water.shot_noise * np.maximum(img, 0.0)) * noise
    return np.floor(255.0 * np.clip(img, 0.0, 1.0) ** (1.0 / 2.2) + 0.5).astype(np.uint8)


@pytest.mark.parametrize("preset", ["none", "coastal", "turbid"])
def test_sensor_effects_kernel_computes_their_definition(preset):
    """The float32 kernel against float64: a level apart at most, where float32 rounding falls on
    the other side of a quantisation step; a noise window that wraps round the field included."""
    camera = StereoCamera.from_fov(320, 240, 70.0, 0.25)
    rng = np.random.default_rng(3)
    radiance = rng.uniform(-0.05, 1.1, (240, 320, 3)) * rng.uniform(0.0, 1.0, (240, 1, 1)) ** 2
    water = water_model(preset)
    for frame_index in range(3):
        got = post_process(water, radiance, camera, 1, 7, frame_index)
        want = sensor_effects_in_float64(water, radiance, camera, 1, 7, frame_index)
        diff = np.abs(got.astype(int) - want.astype(int))
        assert diff.max() <= 1
        assert np.mean(diff > 0) < 1e-3
    wrapping = [k for k in range(200) if max(noise_offset(7, k, 1)) > NOISE_FIELD - 320]
    got = post_process(water, radiance, camera, 1, 7, wrapping[0])
    want = sensor_effects_in_float64(water, radiance, camera, 1, 7, wrapping[0])
    assert np.abs(got.astype(int) - want.astype(int)).max() <= 1


def test_sensor_effects_refuse_a_radiance_of_another_size():
    camera = StereoCamera.from_fov(320, 240, 70.0, 0.25)
    with pytest.raises(ValueError, match="320x240"):
        post_process(water_model("coastal"), np.zeros((240, 300, 3)), camera, 0, 0, 0)


def _compare(scene, camera, water, poses):
    gl = make_renderer(scene, camera, water=water, backend="gl", antialias=False)
    rc = make_renderer(scene, camera, water=water, backend="raycast")
    try:
        for k, T in enumerate(poses):
            a, b = gl.render(T, k), rc.render(T, k)
            dz = np.abs(a.depth.astype(float) - b.depth.astype(float))
            assert np.array_equal(np.isfinite(a.depth), np.isfinite(b.depth))
            dz = dz[np.isfinite(dz)]
            assert np.median(dz) <= 0.001
            assert np.percentile(dz, 99) <= 0.05
            for x, y in ((a.left, b.left), (a.right, b.right)):
                assert np.abs(x.astype(int) - y.astype(int)).mean() <= 2.0
    finally:
        gl.close()
        rc.close()


def test_gl_and_raycast_agree_without_water(scene):
    camera = StereoCamera.from_fov(600, 450, 70.0, 0.25)
    poses = [looking_down(scene, 0.4, 0.8, 20.0, 4.0), looking_down(scene, -30.0, 12.0, 200.0, 3.0)]
    _compare(scene, camera, "none", poses)


def test_gl_and_raycast_agree_in_turbid_water(scene):
    camera = StereoCamera.from_fov(320, 240, 70.0, 0.25)
    _compare(scene, camera, "turbid", [looking_down(scene, 6.0, 2.0, -60.0, 4.5)])


def tilted(T_sps_cam: np.ndarray, pitch_deg: float) -> np.ndarray:
    """The camera turned about its x axis: its view moves from straight down towards the horizon."""
    c, s = np.cos(np.radians(pitch_deg)), np.sin(np.radians(pitch_deg))
    return T_sps_cam @ make_T(np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]))


def test_baked_albedo_draws_what_the_per_pixel_shader_draws(scene, monkeypatch):
    camera = StereoCamera.from_fov(600, 450, 70.0, 0.25)
    over_cluster = looking_down(scene, 0.4, 0.8, 20.0, 3.0)
    views = [
        over_cluster,
        looking_down(scene, -30.0, 12.0, 200.0, 5.0),
        tilted(looking_down(scene, 8.0, -3.0, 100.0, 4.0), 35.0),
        over_cluster,  # again, after the previous views baked other tiles into its slots
    ]
    horizon = tilted(looking_down(scene, 0.0, 0.0, 0.0, 4.0), 80.0)
    baked = make_renderer(scene, camera, water="coastal", backend="gl")
    direct = make_renderer(scene, camera, water="coastal", backend="gl")
    monkeypatch.setattr(direct, "_bake_views", lambda views: False)
    try:
        first = baked.render(over_cluster, len(views) - 1)  # the frame index the last view gets
        for k, T in enumerate(views):
            a, b = baked.render(T, k), direct.render(T, k)
            for x, y in ((a.left, b.left), (a.right, b.right)):
                d = np.abs(x.astype(int) - y.astype(int))
                assert d.mean() <= 1.0 and np.percentile(d, 99.9) <= 12
            assert np.array_equal(a.depth, b.depth)
        assert np.array_equal(a.left, first.left) and np.array_equal(a.right, first.right)
        # a view reaching the horizon sees more ground than the atlas holds: drawn per pixel
        assert ground_box(horizon, camera, -1.0, 1.0) is None
        out = baked.render(horizon, 9)
        ref = direct.render(horizon, 9)
        assert np.array_equal(out.left, ref.left)
    finally:
        baked.close()
        direct.close()


def test_albedo_atlas_bakes_only_the_tiles_its_slots_lack(monkeypatch):
    import moderngl

    ctx = moderngl.create_standalone_context(backend="egl")
    programs = []

    def compile_bake(defines: str):
        programs.append(defines)
        return ctx.program(
            vertex_shader="#version 330\nin vec2 a_tile_origin; in vec2 a_slot_origin;"
            "void main() { gl_Position = vec4(a_tile_origin + a_slot_origin, 0.0, 1.0); }",
            fragment_shader="#version 330\nout vec4 f; void main() { f = vec4(1.0); }",
        )

    try:
        atlas = AlbedoAtlas(ctx, compile_bake)
        baked = []
        monkeypatch.setattr(atlas, "_bake", lambda tiles, slots: baked.append(len(tiles)))
        assert "ALBEDO_TILE" in programs[0]
        n, tile = SLOTS_PER_SIDE, TILE
        assert atlas.make_resident([(0.1, 3 * tile - 0.1, 0.1, 2 * tile - 0.1)])  # 3 x 2 tiles
        assert atlas.make_resident([(0.1, 3 * tile - 0.1, 0.1, tile - 0.1)])  # held already
        assert atlas.make_resident([(0.1, 4 * tile - 0.1, 0.1, tile - 0.1)])  # one more tile
        assert atlas.make_resident([(n * tile + 0.1, n * tile + 0.2, 0.1, 0.2)])  # wraps onto (0, 0)
        assert atlas.make_resident([(0.1, 0.2, 0.1, 0.2)])  # so (0, 0) is baked again
        assert baked == [6, 1, 1, 1]
        assert not atlas.make_resident([(0.0, n * tile, 0.0, 1.0)])  # would collide with itself
        assert baked == [6, 1, 1, 1]
    finally:
        ctx.release()


def test_auto_falls_back_to_raycast_with_a_notice(scene, monkeypatch, capsys):
    import vcrn.sim.render_gl as render_gl

    def no_context(*args, **kwargs):
        raise RuntimeError("no EGL display")

    monkeypatch.setattr(render_gl, "GLRenderer", no_context)
    camera = StereoCamera.from_fov(64, 48, 70.0, 0.25)
    r = make_renderer(scene, camera, water="none", backend="auto")
    out = r.render(looking_down(scene, 10.0, 10.0, 0.0, 4.0))
    assert out.left.shape == (48, 64, 3)
    err = capsys.readouterr().err
    assert "ray casting" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(RuntimeError):
        make_renderer(scene, camera, water="none", backend="gl")


def _harris_subpix(grey: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Harris peak within +-1 px of each projection, refined by cornerSubPix in a 5x5 window."""
    response = cv2.cornerHarris(grey, 2, 3, 0.04)
    start = []
    for u, v in uv:
        iu, iv = int(round(u)), int(round(v))
        patch = response[iv - 1 : iv + 2, iu - 1 : iu + 2]
        j, i = np.unravel_index(np.argmax(patch), patch.shape)
        start.append((iu - 1 + i, iv - 1 + j))
    pts = np.array(start, np.float32).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 40, 0.001)
    cv2.cornerSubPix(grey, pts, (2, 2), (-1, -1), criteria)
    return pts.reshape(-1, 2)


def _unoccluded(depth: np.ndarray, uv: np.ndarray, z: np.ndarray, radius: int = 6) -> np.ndarray:
    """In the image, away from its border, and nothing nearer than the point around it."""
    h, w = depth.shape
    ok = np.zeros(len(uv), bool)
    for k, ((u, v), zk) in enumerate(zip(uv, z, strict=True)):
        iu, iv = int(round(u)), int(round(v))
        if radius + 2 <= iu < w - radius - 2 and radius + 2 <= iv < h - radius - 2:
            window = depth[iv - radius : iv + radius + 1, iu - radius : iu + radius + 1]
            ok[k] = window.min() >= zk - 0.02
    return ok


def test_object_corners_are_found_in_the_pixels(scene, gl_none):
    """Harris corners at the projected feature points give the points back (water none)."""
    disparity_err, point_err, frames = [], [], 0
    for o in scene.sps_model.objects:
        poses = ((0.3, -0.2, 10, 3.0), (-0.4, 0.3, 75, 3.6), (0.2, 0.5, -40, 2.8), (-0.5, -0.4, 140, 3.3))
        for k, (dx, dy, yaw, alt) in enumerate(poses):
            c = (
                transform_points(o.T, np.array([[3.0 + 3 * k, 0.0, 0.0]]))[0]
                if o.id == "spool"
                else o.T[:3, 3]
            )
            top = o.T[2, 3] + o.bbox_max[2]  # the camera flies `alt` above the object's top
            T = make_T(Rz(yaw) @ DOWN, (c[0] + dx, c[1] + dy, top + alt))
            T_right = T @ right_camera_in_left(CAMERA)
            out = gl_none.render(T)
            depth_right = gl_none.render(T_right).depth
            p_sps = transform_points(o.T, o.points)
            p_left = transform_points(inv_T(T), p_sps)
            p_right = transform_points(inv_T(T_right), p_sps)
            uv_l, uv_r = CAMERA.project(p_left), CAMERA.project(p_right)
            seen = _unoccluded(out.depth, uv_l, p_left[:, 2]) & _unoccluded(depth_right, uv_r, p_right[:, 2])
            seen &= (p_left[:, 2] >= 3.0) & (p_left[:, 2] <= 5.0)
            if not seen.any():
                continue
            frames += 1
            det_l = _harris_subpix(cv2.cvtColor(out.left, cv2.COLOR_RGB2GRAY).astype(np.float32), uv_l[seen])
            det_r = _harris_subpix(cv2.cvtColor(out.right, cv2.COLOR_RGB2GRAY).astype(np.float32), uv_r[seen])
            d = det_l[:, 0] - det_r[:, 0]
            disparity_err.append(d - (uv_l[seen, 0] - uv_r[seen, 0]))
            point_err.append(np.linalg.norm(CAMERA.triangulate(det_l, d) - p_left[seen], axis=1))
    disparity_err = np.abs(np.concatenate(disparity_err))
    point_err = np.concatenate(point_err)
    print(
        f"{frames} frames, {len(point_err)} corners: disparity error median "
        f"{np.median(disparity_err):.3f} max {disparity_err.max():.3f} px, 3D error median "
        f"{100 * np.median(point_err):.2f} max {100 * point_err.max():.2f} cm"
    )
    assert frames >= 10 and len(point_err) >= 60
    assert np.median(disparity_err) <= 0.3 and disparity_err.max() <= 1.0
    assert np.median(point_err) <= 0.025 and point_err.max() <= 0.08


def test_seafloor_texture_matches_only_nearby_views(scene):
    """ORB-2000 + ratio test + RANSAC homography: < 12 inliers 20 m apart, >= 200 at 0.5 m."""
    r = make_renderer(scene, CAMERA, water="none", backend="gl", antialias=False)
    orb = cv2.ORB_create(2000)
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    rng = np.random.default_rng(1)

    def features(x, y, yaw):
        img = r.render(looking_down(scene, x, y, yaw, 4.0)).left
        return orb.detectAndCompute(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), None)

    def inliers(a, b):
        good = [
            m[0]
            for m in matcher.knnMatch(a[1], b[1], k=2)
            if len(m) == 2 and m[0].distance < 0.8 * m[1].distance
        ]
        if len(good) < 4:
            return 0
        pa = np.float32([a[0][g.queryIdx].pt for g in good])
        pb = np.float32([b[0][g.trainIdx].pt for g in good])
        _, mask = cv2.findHomography(pa, pb, cv2.RANSAC, 3.0)
        return 0 if mask is None else int(mask.sum())

    places = []
    while len(places) < 8:
        p = rng.uniform([-45.0, -26.0], [45.0, 26.0])
        if np.hypot(*(p - [4.0, -2.0])) > 14 and all(np.hypot(*(p - q)) >= 20 for q in places):
            places.append(p)
    views = [features(x, y, rng.uniform(0, 360)) for x, y in places]
    far = [inliers(views[i], views[j]) for i in range(8) for j in range(i + 1, 8)][:20]
    near = []
    for x, y in places[:4]:
        yaw = rng.uniform(0, 360)
        step = 0.5 * np.array([np.cos(np.radians(yaw)), np.sin(np.radians(yaw))])
        near.append(inliers(features(x, y, yaw), features(x + step[0], y + step[1], yaw + 5)))
    r.close()
    assert len(far) == 20 and max(far) < 12
    assert min(near) >= 200


def test_multisampled_boxes_hold_every_painted_triangle_in_view(scene, gl_none):
    """Multisampling runs only inside the objects' boxes: every painted vertex in view must lie in
    its own object's box, and the boxes cover less of the image than their union would."""
    between = (scene.sps_model.get("manifold").T[:2, 3] + scene.sps_model.get("wellhead").T[:2, 3]) / 2
    T_view_sps = inv_T(looking_down(scene, *between, 20.0, 4.0))  # both at the image's sides
    boxes = gl_none._painted_boxes(T_view_sps)
    in_view = 0
    for group in gl_none.painted_groups:
        p = group.reshape(-1, 3) @ T_view_sps[:3, :3].T + T_view_sps[:3, 3]
        uv = CAMERA.project(p[p[:, 2] > 0.05]) + 0.5  # window coordinates
        seen = (uv[:, 0] >= 0) & (uv[:, 0] <= CAMERA.width) & (uv[:, 1] >= 0) & (uv[:, 1] <= CAMERA.height)
        if not seen.any():
            continue
        in_view += 1
        inside = [np.all((uv[seen] >= [x, y]) & (uv[seen] <= [x + w, y + h])) for x, y, w, h in boxes]
        assert any(inside)
    assert in_view >= 2 and len(boxes) == in_view
    assert 0 < sum(w * h for _, _, w, h in boxes) < 0.5 * CAMERA.width * CAMERA.height
    assert gl_none._painted_boxes(inv_T(looking_down(scene, -40.0, 20.0, 0.0, 4.0))) == []


def test_multisampling_only_near_edges_draws_what_multisampling_whole_boxes_draws(scene, monkeypatch):
    """Away from the painted edges every sample of a pixel sees the same triangle, so drawing
    the objects once per pixel there changes nothing: the same views rendered with the edge tiles
    and with the whole boxes multisampled agree but for a few pixels (where parts interpenetrate,
    along lines that are no triangle's edge)."""
    centres = [scene.sps_model.get(name).T[:2, 3] for name in ("manifold", "wellhead")]
    views = [looking_down(scene, *c, 25.0, 3.5) for c in centres]
    r = make_renderer(scene, CAMERA, water="coastal", backend="gl")
    near_edges = [r.render(T, k) for k, T in enumerate(views)]
    assert r._write_edge_tiles(inv_T(views[0]), r._painted_boxes(inv_T(views[0]))) > 0
    r.close()
    monkeypatch.setattr(render_gl, "edge_tiles", lambda uv, w, h: np.array([[0, 0, w, h]], np.float32))
    r = make_renderer(scene, CAMERA, water="coastal", backend="gl")
    whole_boxes = [r.render(T, k) for k, T in enumerate(views)]
    r.close()
    for a, b in zip(near_edges, whole_boxes, strict=True):
        for side in ("left", "right"):
            diff = np.abs(getattr(a, side).astype(int) - getattr(b, side).astype(int))
            assert diff.mean() < 0.001 and (diff > 2).mean() < 1e-5
        assert np.array_equal(np.isfinite(a.depth), np.isfinite(b.depth))
        assert np.nanmax(np.abs(a.depth - b.depth)[np.isfinite(a.depth)]) < 1e-4


def test_a_rotated_right_camera_shifts_its_image_by_f_tan_angle(scene, gl_none):
    """A rotation of 0.2 deg about the right camera's y axis moves its image content by
    ``fx * tan(0.2 deg)`` = 3 px to the left: the disparity bias of a calibration error. (Phase
    correlation of rendered texture is good to about 0.1 px, so a smaller angle cannot be checked.)"""
    angle = np.radians(0.2)
    T_left_right = make_T(exp_so3((0.0, angle, 0.0)), (CAMERA.baseline, 0.0, 0.0))
    rotated = make_renderer(scene, CAMERA, water="none", backend="gl", T_left_right=T_left_right)
    try:
        T = looking_down(scene, -25.0, 15.0, 20.0, 4.0)  # plain seafloor
        ideal = cv2.cvtColor(gl_none.render(T).right, cv2.COLOR_RGB2GRAY).astype(np.float64)
        moved = cv2.cvtColor(rotated.render(T).right, cv2.COLOR_RGB2GRAY).astype(np.float64)
    finally:
        rotated.close()
    centre = np.s_[350:550, 500:700]  # where a rotation is a shift (the edges move 1.5x as far)
    (dx, dy), _ = cv2.phaseCorrelate(ideal[centre], moved[centre])
    assert dx == pytest.approx(-CAMERA.fx * np.tan(angle), abs=0.15) and abs(dy) < 0.05
