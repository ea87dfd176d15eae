"""Harris corners on a rectified stereo pair, matched along rows and triangulated to a 3D cloud.

The recognition of SPS objects (paper section 3.1.2) starts from "characteristic points ...
highlighted with a Harris corner detector" and their 3D positions in the camera frame. This module
does that front end and nothing else:

1. Harris response on both images, by default at half resolution (four times fewer pixels: the
   response, the suppression and the patches all fit in cache, which makes this stage about ten
   times cheaper than at full size), non-maximum suppression, the strongest corners, a quadratic
   sub-pixel peak of the response;
2. each left corner is paired with right corners on the same rectified row (+-1 px) inside the
   disparity range, by normalised cross-correlation of small patches, best-unique and mutual;
3. triangulation with :class:`vcrn.core.camera.StereoCamera` and a per-point depth sigma
   ``z^2 sigma_d / (f B)``.

:func:`refine_cloud` re-localises a chosen subset with ``cv2.cornerSubPix`` in both images: the
caller prunes first (most corners of a gravel seabed are never needed precisely) and refines only
what it keeps, which keeps a whole attempt well inside 100 ms on a 1200x900 pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vcrn.core.camera import StereoCamera
from vcrn.core.image import to_gray
from vcrn.params import Count, Fraction, NonNegative, NonNegativeInt, Positive


@dataclass(frozen=True)
class CornerParams:
    """Tuning of the corner front end (defaults chosen for 2-10 m range; pixel sizes at ``detect_width``)."""

    detect_width: Count = 600  # image width (px) corners are detected and paired at, at most
    max_corners: Count = 2500  # strongest Harris peaks kept per image
    quality: Fraction = 0.002  # peak threshold relative to the strongest response
    min_response: NonNegative = 1e-7  # absolute threshold (image scaled to [0, 1]): flat images give none
    nms_radius: NonNegativeInt = 2  # a peak must be the maximum of its (2r+1)^2 neighbourhood
    harris_block: Count = 3  # Harris neighbourhood size, px
    harris_k: Positive = 0.04  # Harris detector free parameter k
    min_range: Positive = 1.0  # metres: largest disparity searched is bf / min_range
    max_range: Positive = 15.0  # metres: smallest disparity searched is bf / max_range
    row_tolerance: NonNegative = 1.0  # px: rectified rows of a left/right pair may differ this much
    patch_radius: Count = 4  # NCC patch radius r: (2r+1)^2 px
    min_ncc: Fraction = 0.5  # smallest NCC of an accepted left/right pair
    ambiguity_margin: NonNegative = 0.05  # best NCC must beat the second best by this much
    sigma_disparity: Positive = 0.25  # disparity noise (px), used for the depth sigma
    subpix_radius: Count = 3  # cornerSubPix half window, px


@dataclass(frozen=True)
class StereoCloud:
    """Triangulated corners in the left camera frame; all arrays share the first dimension."""

    uv_left: np.ndarray  # (N, 2) px
    uv_right: np.ndarray  # (N, 2) px
    points_cam: np.ndarray  # (N, 3) m, left camera frame (x right, y down, z forward)
    depth_sigma: np.ndarray  # (N,) m
    ncc: np.ndarray  # (N,) patch correlation of the left/right pair

    def __len__(self) -> int:
        return len(self.points_cam)

    def subset(self, index: np.ndarray) -> StereoCloud:
        """The points selected by a boolean mask or an index array."""
        return StereoCloud(
            self.uv_left[index],
            self.uv_right[index],
            self.points_cam[index],
            self.depth_sigma[index],
            self.ncc[index],
        )

    @staticmethod
    def empty() -> StereoCloud:
        """A cloud without points (featureless or empty images)."""
        z2 = np.zeros((0, 2))
        return StereoCloud(z2, z2.copy(), np.zeros((0, 3)), np.zeros(0), np.zeros(0))


def detect_corners(gray: np.ndarray, params: CornerParams = CornerParams()) -> np.ndarray:
    """Harris corners (K, 2) as (x, y) with a quadratic sub-pixel peak, strongest first."""
    if gray.size == 0 or min(gray.shape) < 2 * params.nms_radius + 3:
        return np.zeros((0, 2))
    # 8-bit input: OpenCV scales the gradients as if the image were in [0, 1]
    response = cv2.cornerHarris(gray, params.harris_block, 3, params.harris_k)
    size = 2 * params.nms_radius + 1
    local_max = cv2.dilate(response, np.ones((size, size), np.uint8))
    threshold = max(params.min_response, params.quality * float(response.max()))
    border = params.nms_radius + 1
    peaks = ((response >= local_max) & (response > threshold)).view(np.uint8)
    peaks[:border] = 0
    peaks[-border:] = 0
    peaks[:, :border] = 0
    peaks[:, -border:] = 0
    found = cv2.findNonZero(peaks)
    if found is None:
        return np.zeros((0, 2))
    found = found.reshape(-1, 2)
    xs, ys = found[:, 0], found[:, 1]
    strength = response[ys, xs]
    if len(xs) > params.max_corners:
        keep = np.argpartition(-strength, params.max_corners)[: params.max_corners]
        ys, xs, strength = ys[keep], xs[keep], strength[keep]
    order = np.argsort(-strength)
    ys, xs = ys[order], xs[order]
    return np.stack([xs + _peak_offset(response, ys, xs, 0), ys + _peak_offset(response, ys, xs, 1)], 1)


def _peak_offset(response: np.ndarray, ys: np.ndarray, xs: np.ndarray, axis: int) -> np.ndarray:
    """Sub-pixel offset of a 3-point parabola through the response along x (axis 0) or y (1)."""
    dy, dx = (0, 1) if axis == 0 else (1, 0)
    r0 = response[ys, xs]
    rm = response[ys - dy, xs - dx]
    rp = response[ys + dy, xs + dx]
    curvature = rm - 2.0 * r0 + rp
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = np.where(curvature < 0, 0.5 * (rm - rp) / curvature, 0.0)
    return np.clip(offset, -0.5, 0.5)


def _patches(gray: np.ndarray, xy: np.ndarray, radius: int) -> np.ndarray:
    """Zero-mean unit-norm patches (N, (2r+1)^2) around rounded positions (edges repeated)."""
    offsets = np.arange(-radius, radius + 1)
    xi = np.clip(np.rint(xy[:, 0]).astype(np.intp)[:, None] + offsets, 0, gray.shape[1] - 1)
    yi = np.clip(np.rint(xy[:, 1]).astype(np.intp)[:, None] + offsets, 0, gray.shape[0] - 1)
    patch = gray[yi[:, :, None], xi[:, None, :]].reshape(len(xy), -1).astype(np.float32)
    patch -= patch.mean(axis=1, keepdims=True)
    norm = np.sqrt(np.einsum("ij,ij->i", patch, patch))[:, None]
    return patch / np.maximum(norm, 1e-6)


def match_rows(
    gray_left: np.ndarray,
    gray_right: np.ndarray,
    corners_left: np.ndarray,
    corners_right: np.ndarray,
    camera: StereoCamera,
    params: CornerParams = CornerParams(),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pair left and right corners on the same rectified row by NCC.

    Returns ``(index_left, index_right, ncc)`` of accepted pairs: best candidate above
    ``min_ncc``, clearly better than the second best, and mutual (no right corner used twice).
    """
    none = np.zeros(0, int)
    if len(corners_left) == 0 or len(corners_right) == 0:
        return none, none, np.zeros(0)
    d_min = camera.bf / params.max_range
    d_max = camera.bf / params.min_range
    row_span = int(np.ceil(params.row_tolerance))
    # right corners sorted by (integer row, x): a key with rows far apart
    stride = 4.0 * (camera.width + d_max + 10.0)
    rows_right = np.rint(corners_right[:, 1]).astype(int)
    key_right = rows_right * stride + corners_right[:, 0]
    order = np.argsort(key_right)
    key_sorted = key_right[order]
    rows_left = np.rint(corners_left[:, 1]).astype(int)
    pair_left, pair_right = [], []
    for dy in range(-row_span, row_span + 1):
        base = (rows_left + dy) * stride + corners_left[:, 0]
        lo = np.searchsorted(key_sorted, base - d_max, side="left")
        hi = np.searchsorted(key_sorted, base - d_min, side="right")
        counts = hi - lo
        left_idx = np.repeat(np.arange(len(corners_left)), counts)
        starts = np.repeat(lo - np.cumsum(counts) + counts, counts)
        right_idx = order[np.arange(len(left_idx)) + starts]
        pair_left.append(left_idx)
        pair_right.append(right_idx)
    il = np.concatenate(pair_left)
    ir = np.concatenate(pair_right)
    close_row = np.abs(corners_left[il, 1] - corners_right[ir, 1]) <= params.row_tolerance
    il, ir = il[close_row], ir[close_row]
    if len(il) == 0:
        return none, none, np.zeros(0)
    patches_left = _patches(gray_left, corners_left, params.patch_radius)
    patches_right = _patches(gray_right, corners_right, params.patch_radius)
    score = np.einsum("ij,ij->i", patches_left[il], patches_right[ir])
    best_left, best_right, best_score = _best_unique(il, ir, score, params.ambiguity_margin)
    # mutual: a right corner claimed by several left corners goes to the best one only
    keep = best_score >= params.min_ncc
    best_left, best_right, best_score = best_left[keep], best_right[keep], best_score[keep]
    order_r = np.lexsort((-best_score, best_right))
    first = np.ones(len(order_r), bool)
    first[1:] = best_right[order_r][1:] != best_right[order_r][:-1]
    sel = order_r[first]
    return best_left[sel], best_right[sel], best_score[sel]


def _best_unique(
    il: np.ndarray, ir: np.ndarray, score: np.ndarray, margin: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per left index: the best right index, dropped when the runner-up is within ``margin``."""
    order = np.lexsort((-score, il))
    il, ir, score = il[order], ir[order], score[order]
    first = np.ones(len(il), bool)
    first[1:] = il[1:] != il[:-1]
    starts = np.nonzero(first)[0]
    second = starts + 1
    has_second = second < len(il)
    has_second[has_second] = ~first[second[has_second]]
    runner_up = np.full(len(starts), -np.inf)
    runner_up[has_second] = score[second[has_second]]
    unique = score[starts] - runner_up >= margin
    starts = starts[unique]
    return il[starts], ir[starts], score[starts]


def _cloud(
    uv_left: np.ndarray,
    uv_right: np.ndarray,
    ncc: np.ndarray,
    camera: StereoCamera,
    params: CornerParams,
) -> StereoCloud:
    disparity = uv_left[:, 0] - uv_right[:, 0]
    valid = (disparity > camera.bf / params.max_range * 0.5) & np.isfinite(disparity)
    uv_left, uv_right, ncc, disparity = (
        uv_left[valid],
        uv_right[valid],
        ncc[valid],
        disparity[valid],
    )
    if len(disparity) == 0:
        return StereoCloud.empty()
    points = camera.triangulate(uv_left, disparity)
    sigma = camera.depth_sigma(points[:, 2], params.sigma_disparity)
    return StereoCloud(uv_left, uv_right, points, sigma, ncc)


def stereo_cloud(
    left: np.ndarray, right: np.ndarray, camera: StereoCamera, params: CornerParams = CornerParams()
) -> StereoCloud:
    """Harris corners of the left image matched on the right image and triangulated.

    Detection runs on the images resized to ``detect_width`` (never enlarged), so that the
    pixel-sized parameters mean the same at every camera resolution. Positions use the quadratic
    peak of the Harris response there (about half a full-size pixel at 1200 px wide); call
    :func:`refine_cloud` on the points that matter for ``cornerSubPix`` accuracy. Empty or
    featureless images give an empty cloud.
    """
    gray_left, gray_right = to_gray(left), to_gray(right)
    if gray_left.shape != gray_right.shape:
        raise ValueError(f"left and right images differ in size: {gray_left.shape} vs {gray_right.shape}")
    scale = min(1.0, params.detect_width / max(gray_left.shape[1], 1))
    detect_camera = camera
    if scale != 1.0 and gray_left.size > 0:
        size = (max(1, round(gray_left.shape[1] * scale)), max(1, round(gray_left.shape[0] * scale)))
        gray_left = cv2.resize(gray_left, size, interpolation=cv2.INTER_AREA)
        gray_right = cv2.resize(gray_right, size, interpolation=cv2.INTER_AREA)
        detect_camera = _scaled_camera(camera, size[0] / camera.width, size[1] / camera.height)
    corners_left = detect_corners(gray_left, params)
    corners_right = detect_corners(gray_right, params)
    il, ir, ncc = match_rows(gray_left, gray_right, corners_left, corners_right, detect_camera, params)
    uv_left, uv_right = corners_left[il], corners_right[ir]
    if detect_camera is not camera:  # pixel centres: x_full = (x_small + 0.5) / s - 0.5
        to_full = np.array([camera.width / gray_left.shape[1], camera.height / gray_left.shape[0]])
        uv_left = (uv_left + 0.5) * to_full - 0.5
        uv_right = (uv_right + 0.5) * to_full - 0.5
    return _cloud(uv_left, uv_right, ncc, camera, params)


def _scaled_camera(camera: StereoCamera, sx: float, sy: float) -> StereoCamera:
    """The same pinhole pair seen on images resized by ``sx`` x ``sy`` (pixel-centre convention)."""
    return StereoCamera(
        camera.fx * sx,
        camera.fy * sy,
        (camera.cx + 0.5) * sx - 0.5,
        (camera.cy + 0.5) * sy - 0.5,
        camera.baseline,
        max(1, round(camera.width * sx)),
        max(1, round(camera.height * sy)),
    )


def refine_cloud(
    cloud: StereoCloud,
    left: np.ndarray,
    right: np.ndarray,
    camera: StereoCamera,
    params: CornerParams = CornerParams(),
) -> StereoCloud:
    """Re-localise the corners of ``cloud`` with ``cv2.cornerSubPix`` in both images; triangulate.

    A pair whose refined rows drift apart by more than the row tolerance is dropped.
    """
    if len(cloud) == 0:
        return cloud
    gray_left, gray_right = to_gray(left), to_gray(right)
    win = (params.subpix_radius, params.subpix_radius)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    uv_left = cv2.cornerSubPix(
        gray_left, cloud.uv_left.astype(np.float32).reshape(-1, 1, 2), win, (-1, -1), criteria
    ).reshape(-1, 2)
    uv_right = cv2.cornerSubPix(
        gray_right, cloud.uv_right.astype(np.float32).reshape(-1, 1, 2), win, (-1, -1), criteria
    ).reshape(-1, 2)
    uv_left, uv_right = uv_left.astype(float), uv_right.astype(float)
    moved = np.maximum(
        np.linalg.norm(uv_left - cloud.uv_left, axis=1),
        np.linalg.norm(uv_right - cloud.uv_right, axis=1),
    )
    same_row = np.abs(uv_left[:, 1] - uv_right[:, 1]) <= params.row_tolerance
    keep = same_row & (moved <= params.subpix_radius)
    return _cloud(uv_left[keep], uv_right[keep], cloud.ncc[keep], camera, params)
