import subprocess
import sys
import warnings

import cv2
import numpy as np
import pytest

from vcrn.core.geometry import exp_so3, inv_T, make_T
from vcrn.datasets import open_dataset
from vcrn.odometry.stereo_odometry import run_odometry, trajectory_of
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence, write_kitti_folder

from helpers.asl_writer import write_asl

pytestmark = pytest.mark.slow  # the inner loop (-m 'not slow') leaves these out


def test_kitti_excerpt_reader(kitti06):
    ds = open_dataset(kitti06)
    assert len(ds) == 51
    assert np.isclose(ds.camera.baseline, 0.5372, atol=1e-4)
    assert (ds.camera.width, ds.camera.height) == (1226, 370)
    assert np.allclose(ds.timestamps[:3], [0.0, 0.1, 0.2])
    gt = ds.ground_truth_in_first_camera()
    assert len(gt) == 51 and np.allclose(gt.poses[0], np.eye(4))
    assert 59.0 < gt.path_length() < 61.0
    frame = ds[10]
    assert frame.left.shape == (370, 1226) and frame.left.dtype == np.uint8


def test_euroc_excerpt_reader_pairs_by_timestamp_and_rectifies(euroc):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = open_dataset(euroc)
    assert any("dropped 4 frames" in str(w.message) for w in caught)
    assert len(ds) == 95
    assert abs(ds.camera.baseline - 0.1101) <= 0.001
    assert ds.ground_truth is not None and len(ds.ground_truth) == 95
    gt = ds.ground_truth_in_first_camera()
    assert np.linalg.norm(gt.poses[-1][:3, 3]) < 0.01


def test_euroc_rectified_rows_align(euroc):
    ds = open_dataset(euroc)
    from vcrn.odometry.frontend import StereoFrontend

    fe = StereoFrontend(ds.camera)
    dy = []
    for i in (0, 40, 80):
        f = ds[i]
        feats = fe.process(f.left, f.right)
        ok = feats.has_depth
        dy.append(feats.right_y[ok] - feats.keypoints[ok, 1])
    dy = np.concatenate(dy)
    assert len(dy) > 300
    assert np.median(np.abs(dy)) <= 0.5


def raw_stereo_folder(tmp_path, n: int = 16):
    """An ASL folder with non-identity T_BS, a right camera rotated 1.5 deg and offset off the
    x axis (so rectification must rotate the left frame too) and body ground truth at twice the
    image rate, starting before the first image."""
    seq = WarpedTextureSequence(WarpedTextureConfig(width=640, height=480, frames=n, altitude=2.5))
    K = seq.camera.K
    T_c0_c1 = make_T(exp_so3([0.0, np.radians(1.5), np.radians(0.5)]), [0.25, 0.02, 0.012])
    T_B_c0 = make_T(exp_so3([0.0, 0.0, np.pi / 2]), [0.05, -0.02, 0.1])
    T_B_c1 = T_B_c0 @ T_c0_c1
    left, right = [], []
    for T_w_c0 in seq.ground_truth.poses:
        left.append(seq._view(T_w_c0))
        right.append(seq._view(T_w_c0 @ T_c0_c1))
    stamps = (1_000_000_000 + np.arange(n) * 100_000_000).astype(np.int64)
    gt_t = seq.ground_truth.timestamps
    fine_t = np.arange(-0.05, gt_t[-1] + 0.051, 0.05)
    from vcrn.core.trajectory import Trajectory

    fine = Trajectory(gt_t, seq.ground_truth.poses).interpolate(np.clip(fine_t, 0, gt_t[-1]), max_gap=1.0)
    T_w_body = fine.poses @ inv_T(T_B_c0)
    gt_stamps = (1_000_000_000 + np.round(fine_t * 1e9)).astype(np.int64)
    write_asl(tmp_path, stamps, left, right, T_B_c0, T_B_c1, K, gt_stamps, T_w_body)
    return tmp_path, seq


def test_asl_ground_truth_goes_through_T_BS_and_rectification(tmp_path):
    folder, seq = raw_stereo_folder(tmp_path)
    ds = open_dataset(folder)
    assert not np.allclose(ds.T_cam0_rect, np.eye(4)), "rectification should rotate the left frame"
    gt = ds.ground_truth_in_first_camera()
    est = trajectory_of(list(run_odometry(ds)))
    # VO lives in the rectified left frame: the chain must put the ground truth there too
    err = np.linalg.norm(est.positions - gt.positions, axis=1).max()
    assert err < 0.01, f"rectified-frame ground truth disagrees with VO by {err:.3f} m"
    # without the rectifying rotation the same motion would be off by centimetres
    wrong = seq.ground_truth.relative_to_first()
    assert np.linalg.norm(est.positions - wrong.positions, axis=1).max() > 2 * err


def test_synthetic_sequence_round_trips_through_kitti_folder(tmp_path):
    seq = WarpedTextureSequence(WarpedTextureConfig(width=320, height=240, frames=3))
    write_kitti_folder(seq, tmp_path / "seq")
    ds = open_dataset(tmp_path / "seq")
    assert len(ds) == 3 and np.isclose(ds.camera.baseline, 0.25)
    assert np.allclose(ds.ground_truth.poses, seq.ground_truth.relative_to_first().poses, atol=1e-8)
    assert np.array_equal(ds[1].left, seq[1].left)


@pytest.fixture()
def kitti_folder(tmp_path):
    seq = WarpedTextureSequence(WarpedTextureConfig(width=320, height=240, frames=3))
    return write_kitti_folder(seq, tmp_path / "seq")


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vcrn", *args], capture_output=True, text=True)


def expect_error(folder, message: str, tmp_path):
    result = run_cli("odometry", str(folder), "--out", str(tmp_path / "out.tum"))
    assert result.returncode != 0
    lines = [line for line in result.stderr.strip().splitlines() if line.startswith("vcrn: error")]
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert not (tmp_path / "out.tum").exists()


def test_missing_calibration(kitti_folder, tmp_path):
    (kitti_folder / "calib.txt").unlink()
    expect_error(kitti_folder, "calib.txt: calibration file not found", tmp_path)


def test_truncated_png(kitti_folder, tmp_path):
    img = kitti_folder / "image_1" / "000001.png"
    img.write_bytes(img.read_bytes()[:200])
    expect_error(kitti_folder, "000001.png: cannot decode image", tmp_path)


def test_left_right_size_differ(kitti_folder, tmp_path):
    img = kitti_folder / "image_1" / "000000.png"
    cv2.imwrite(str(img), np.zeros((100, 100), np.uint8))
    expect_error(kitti_folder, "differ in size", tmp_path)


def test_calibration_size_mismatch(tmp_path):
    folder, _ = raw_stereo_folder(tmp_path / "mission", n=3)  # the output goes beside it, not inside
    yaml_path = folder / "mav0" / "cam0" / "sensor.yaml"
    yaml_path.write_text(yaml_path.read_text().replace("resolution: [640, 480]", "resolution: [752, 480]"))
    (folder / "mav0" / "cam1" / "sensor.yaml").write_text(
        (folder / "mav0" / "cam1" / "sensor.yaml")
        .read_text()
        .replace("resolution: [640, 480]", "resolution: [752, 480]")
    )
    expect_error(folder, "but the calibration says 752x480", tmp_path)


def test_empty_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    expect_error(tmp_path / "empty", "not a KITTI", tmp_path)


def test_nan_in_poses(kitti_folder, tmp_path):
    poses = kitti_folder / "poses.txt"
    poses.write_text(
        poses.read_text().replace("e+00", "e+00", 1).replace(poses.read_text().split()[3], "nan", 1)
    )
    expect_error(kitti_folder, "poses.txt: NaN", tmp_path)


def test_missing_image_file_in_kitti(kitti_folder, tmp_path):
    (kitti_folder / "image_1" / "000002.png").unlink()
    expect_error(kitti_folder, "no right image", tmp_path)
