import numpy as np
import pytest

from vcrn.core.geometry import exp_so3, make_T
from vcrn.core.trajectory import Trajectory
from vcrn.datasets.formats import (
    read_asl_groundtruth,
    read_kitti_poses,
    read_trajectory,
    read_tum,
    write_kitti_poses,
    write_tum,
)
from vcrn.errors import InputError
from vcrn.evaluation import metrics


def sample_trajectory(n: int = 20) -> Trajectory:
    rng = np.random.default_rng(1)
    poses = [make_T(exp_so3(rng.normal(size=3) * 0.5), rng.normal(size=3) * 3) for _ in range(n)]
    return Trajectory(np.arange(n) * 0.1 + 1000.0, np.stack(poses))


def test_tum_round_trip(tmp_path):
    traj = sample_trajectory()
    write_tum(tmp_path / "t.tum", traj)
    back = read_tum(tmp_path / "t.tum")
    assert np.allclose(back.timestamps, traj.timestamps)
    assert np.allclose(back.poses, traj.poses, atol=1e-8)


def test_kitti_round_trip(tmp_path):
    traj = sample_trajectory()
    write_kitti_poses(tmp_path / "p.txt", traj)
    back = read_kitti_poses(tmp_path / "p.txt")
    assert np.allclose(back.poses, traj.poses, atol=1e-8)
    assert np.allclose(back.timestamps, np.arange(len(traj)) / 10.0)


def test_nan_in_poses_is_a_clear_error(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("0 0 0 0 0 0 0 1\n0.1 nan 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match=r"bad.txt: NaN .* row 2"):
        read_tum(path)


def test_wrong_column_count(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("1 2 3\n")
    with pytest.raises(InputError, match="bad.txt"):
        read_trajectory(path)


def test_ape_equals_evo_on_real_trajectories(evo_reference):
    evo_sync = pytest.importorskip("evo.core.sync", reason="evo is an optional dependency")
    from evo.core import metrics as evo_metrics
    from evo.tools import file_interface

    data = evo_reference
    cases = [
        (file_interface.read_kitti_poses_file, data / "KITTI_00_ORB.txt", data / "KITTI_00_gt.txt"),
        (
            file_interface.read_tum_trajectory_file,
            data / "freiburg1_xyz-rgbdslam.txt",
            data / "freiburg1_xyz-groundtruth.txt",
        ),
    ]
    for reader, est_path, gt_path in cases:
        est_evo, gt_evo = reader(str(est_path)), reader(str(gt_path))
        ours_est, ours_gt = read_trajectory(est_path), read_trajectory(gt_path)
        if hasattr(est_evo, "timestamps"):
            gt_evo, est_evo = evo_sync.associate_trajectories(gt_evo, est_evo, max_diff=0.01)
            ours_est, ours_gt = metrics.associate(ours_est, ours_gt, max_dt=0.01)
        est_evo.align(gt_evo, correct_scale=False)
        ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
        ape.process_data((gt_evo, est_evo))
        expected = ape.get_statistic(evo_metrics.StatisticsType.rmse)
        assert abs(metrics.ape(ours_est, ours_gt).rmse - expected) < 1e-6, est_path.name


def test_asl_groundtruth_reader_on_real_file(evo_reference):
    traj = read_asl_groundtruth(evo_reference / "V102_groundtruth.csv")
    assert len(traj) > 1000
    assert np.all(np.diff(traj.timestamps) > 0)
    assert np.allclose(np.linalg.det(traj.poses[:, :3, :3]), 1.0)
