"""Cost and accuracy of referencing: ``vcrn.referencing.registration.register`` on 2000-feature frames.

Single thread (BLAS, OpenCV and small_gicp limited to one). Frames: the warped-texture plane
(640x480, the front end's 2000 ORB features), the reference straight down at 3 m, current views
up to 1.5 m away and 30 deg turned. Prints per pose the error against the ground truth and the
median CPU cost over repeats, without a prior (all-pairs matching, the start link or a first
reference after drift) and with a prior off by 15 cm and 3 deg (matching by projection, the
navigator's usual case). Then it compares the refinement register uses (weighted least squares on
the descriptor correspondences) with small_gicp's GICP and point-to-plane ICP between the two
triangulated clouds, started from the same answer.

    python benchmarks/bench_registration.py [--repeats 15]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402
from functools import partial  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import small_gicp  # noqa: E402

from vcrn.core.geometry import exp_so3, inv_T, make_T, rotation_angle_deg  # noqa: E402
from vcrn.odometry.frontend import StereoFrontend  # noqa: E402
from vcrn.referencing.registration import register  # noqa: E402
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence  # noqa: E402

POSES = [  # (x, y, yaw deg, altitude) of the current view; the reference is at (0, 0, 0, 3)
    (0.5, 0.2, 10.0, 3.0),
    (1.0, 0.3, 20.0, 3.2),
    (1.5, 0.0, 30.0, 2.8),
    (-1.4, -0.3, 20.0, 2.9),
    (-1.0, 0.8, -25.0, 3.0),
    (1.2, -0.6, -25.0, 3.3),
]


def pose(x: float, y: float, yaw_deg: float, altitude: float) -> np.ndarray:
    R_down = np.diag([1.0, -1.0, -1.0])
    return make_T(exp_so3([0.0, 0.0, np.radians(yaw_deg)]) @ R_down, [x, y, altitude])


def errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    return (
        float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])),
        rotation_angle_deg(T_est[:3, :3].T @ T_true[:3, :3]),
    )


def median_ms(fn, repeats: int) -> float:
    """Median CPU time of ``fn`` in ms (process time: the machine is shared)."""
    fn()  # the first call loads the compiled numba kernels
    times = []
    for _ in range(repeats):
        start = time.process_time()
        fn()
        times.append((time.process_time() - start) * 1000.0)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    seq = WarpedTextureSequence(WarpedTextureConfig(width=640, height=480, frames=2))
    camera = seq.camera
    frontend = StereoFrontend(camera)

    def features(T_world_cam: np.ndarray):
        right = T_world_cam @ make_T(t=[camera.baseline, 0.0, 0.0])
        return frontend.process(seq._view(T_world_cam), seq._view(right))

    T_world_ref = pose(0.0, 0.0, 0.0, 3.0)
    reference = features(T_world_ref)
    print(f"reference: {len(reference)} features, {int(reference.has_depth.sum())} with depth")
    print(
        f"{'pose (x, y, yaw, alt)':>26} {'inl':>5} {'err cm':>7} {'err deg':>7} {'sig cm':>6} "
        f"{'cond':>5} {'no prior ms':>11} {'prior ms':>8} {'gicp cm/deg':>12} {'p2plane cm/deg':>14}"
    )
    no_prior, with_prior, rows = [], [], []
    for p in POSES:
        T_world_cur = pose(*p)
        current = features(T_world_cur)
        T_true = inv_T(T_world_ref) @ T_world_cur
        result = register(current, reference, camera)
        prior = make_T(exp_so3([0.0, 0.0, np.radians(3.0)]), [0.15, -0.1, 0.05]) @ T_true
        ms = median_ms(partial(register, current, reference, camera), args.repeats)
        ms_prior = median_ms(partial(register, current, reference, camera, prior), args.repeats)
        no_prior.append(ms)
        with_prior.append(ms_prior)
        dt, dr = errors(result.T_ref_cur, T_true)
        icp = {}
        for kind in ("GICP", "PLANE_ICP"):
            aligned = small_gicp.align(
                reference.points_cam[reference.has_depth].astype(np.float64),
                current.points_cam[current.has_depth].astype(np.float64),
                result.T_ref_cur,
                registration_type=kind,
                downsampling_resolution=0.02,
                max_correspondence_distance=0.1,
                num_threads=1,
            )
            icp[kind] = errors(aligned.T_target_source, T_true)
        rows.append((dt, dr, icp))
        print(
            f"{str(p):>26} {result.inliers:>5} {dt * 100:>7.2f} {dr:>7.3f} "
            f"{result.sigma_position_m * 100:>6.2f} {result.condition_number:>5.0f} {ms:>11.1f} "
            f"{ms_prior:>8.1f} {icp['GICP'][0] * 100:>6.2f}/{icp['GICP'][1]:<5.3f} "
            f"{icp['PLANE_ICP'][0] * 100:>8.2f}/{icp['PLANE_ICP'][1]:<5.3f}"
        )
    print(
        f"median CPU ms per registration, no prior: {np.median(no_prior):.1f}; "
        f"with prior: {np.median(with_prior):.1f}"
    )
    for name, pick in (
        ("weighted LS on correspondences", lambda r: (r[0], r[1])),
        ("small_gicp GICP", lambda r: r[2]["GICP"]),
        ("small_gicp point-to-plane", lambda r: r[2]["PLANE_ICP"]),
    ):
        e = np.array([pick(r) for r in rows])
        print(f"{name:>32}: mean error {e[:, 0].mean() * 100:.2f} cm, {e[:, 1].mean():.3f} deg")


if __name__ == "__main__":
    main()
