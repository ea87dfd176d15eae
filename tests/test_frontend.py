import numpy as np
from skimage import data as skdata

from vcrn.camera import StereoCamera
from vcrn.frontend import StereoFrontend, pairs_in_windows


def test_stereo_matching_accuracy_on_middlebury_motorcycle():
    left, right, disp = skdata.stereo_motorcycle()
    camera = StereoCamera(994.978, 994.978, 311.193, 254.877, 0.193001, left.shape[1], left.shape[0])
    feats = StereoFrontend(camera).process(left, right)
    ok = feats.has_depth
    xy = np.rint(feats.keypoints[ok]).astype(int)
    truth = disp[xy[:, 1], xy[:, 0]]  # indexed by the left image, x_right = x_left - d
    finite = np.isfinite(truth)
    err = np.abs(feats.disparity[ok][finite] - truth[finite])
    assert finite.sum() >= 500
    assert np.median(err) <= 0.3
    assert np.mean(err > 2.0) <= 0.02
    # triangulation is consistent with the disparity
    z = feats.points_cam[ok][:, 2]
    assert np.allclose(z, camera.bf / feats.disparity[ok], rtol=1e-5)


def test_pairs_in_windows_matches_brute_force():
    rng = np.random.default_rng(3)
    q = rng.uniform(0, 100, (200, 2))
    t = rng.uniform(0, 100, (300, 2))
    rx = rng.uniform(1, 8, 200)
    qi, ti = pairs_in_windows(q, t, rx, 3.0)
    got = set(zip(qi.tolist(), ti.tolist(), strict=True))
    dx = np.abs(q[:, None, 0] - t[None, :, 0]) <= rx[:, None]
    dy = np.abs(q[:, None, 1] - t[None, :, 1]) <= 3.0
    want = {(int(i), int(j)) for i, j in np.argwhere(dx & dy)}
    assert got == want and len(want) > 100


def test_best_per_query_when_the_ratio_test_rejects_everything():
    from vcrn.frontend import best_per_query

    q = np.array([0, 0])
    t = np.array([0, 1])
    cost = np.array([10, 10])
    xy = np.array([[0.0, 0.0], [50.0, 0.0]])
    bq, bt, bc = best_per_query(q, t, cost, xy, ratio=0.8, distinct_px=3.0)
    assert len(bq) == len(bt) == len(bc) == 0
    bq, bt, _ = best_per_query(q, t, cost)
    assert bq.tolist() == [0] and bt.tolist() == [0]
