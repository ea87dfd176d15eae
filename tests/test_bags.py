"""ROS bags (ROS 1, ROS 2 sqlite3 and MCAP, written here with rosbags' writers) and Kalibr
camchains: the same trajectory as the ASL folder they came from, and one-line errors for bad ones."""

from __future__ import annotations

import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from vcrn.core.geometry import inv_T
from vcrn.datasets import open_dataset
from vcrn.datasets.asl import read_image_list, read_sensor_yaml
from vcrn.errors import InputError
from vcrn.network.store import NetworkStore
from vcrn.odometry.stereo_odometry import run_odometry, trajectory_of

from helpers.cli import run_vcrn

FRAMES = 20
KINDS = ("ros1", "sqlite3", "mcap")
LEFT, RIGHT = "/cam0/image_raw", "/cam1/image_raw"


class BagWriter:
    """One bag of any kind, with image and CameraInfo messages built from arrays."""

    def __init__(self, path: Path, kind: str) -> None:
        self.ros1 = kind == "ros1"
        self.store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        if self.ros1:
            self.writer = Writer1(path)
        else:
            plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
            self.writer = Writer2(path, version=9, storage_plugin=plugin)
        self.writer.open()
        self.connections: dict[str, object] = {}

    def _header(self, stamp_ns: int) -> object:
        T = self.store.types
        time = T["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        extra = {"seq": 0} if self.ros1 else {}
        return T["std_msgs/msg/Header"](stamp=time, frame_id="cam", **extra)

    def write(self, topic: str, msg: object, stamp_ns: int) -> None:
        msgtype = msg.__msgtype__
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store)
        serialize = self.store.serialize_ros1 if self.ros1 else self.store.serialize_cdr
        self.writer.write(self.connections[topic], stamp_ns, serialize(msg, msgtype))

    def image(self, topic: str, stamp_ns: int, gray: np.ndarray, encoding: str = "mono8") -> None:
        height, width = gray.shape
        msg = self.store.types["sensor_msgs/msg/Image"](
            header=self._header(stamp_ns),
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=0,
            step=width,
            data=np.ascontiguousarray(gray).reshape(-1),
        )
        self.write(topic, msg, stamp_ns)

    def jpeg(self, topic: str, stamp_ns: int, gray: np.ndarray) -> None:
        ok, data = cv2.imencode(".jpg", gray, [cv2.IMWRITE_JPEG_QUALITY, 95])
        assert ok
        msg = self.store.types["sensor_msgs/msg/CompressedImage"](
            header=self._header(stamp_ns), format="jpeg", data=data.reshape(-1)
        )
        self.write(topic, msg, stamp_ns)

    def camera_info(self, topic: str, stamp_ns: int, K: np.ndarray, baseline: float, size: tuple) -> None:
        P = np.hstack([K, [[-K[0, 0] * baseline], [0], [0]]])
        arrays = {"D": np.zeros(5), "K": K.reshape(-1), "R": np.eye(3).reshape(-1), "P": P.reshape(-1)}
        if not self.ros1:
            arrays = {k.lower(): v for k, v in arrays.items()}
        T = self.store.types
        roi = T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        msg = T["sensor_msgs/msg/CameraInfo"](
            header=self._header(stamp_ns),
            height=size[1],
            width=size[0],
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **arrays,
        )
        self.write(topic, msg, stamp_ns)

    def close(self) -> None:
        self.writer.close()


def bag_path(tmp_path: Path, kind: str, name: str = "run") -> Path:
    return tmp_path / (f"{name}.bag" if kind == "ros1" else name)


def euroc_pairs(euroc: Path, n: int = FRAMES) -> list[tuple[int, Path, Path]]:
    """The first n stamps with both images, as the ASL reader pairs them."""
    left = read_image_list(euroc / "mav0" / "cam0" / "data.csv")
    right = read_image_list(euroc / "mav0" / "cam1" / "data.csv")
    stamps = sorted(t for t in left if t in right and left[t].is_file() and right[t].is_file())
    return [(t, left[t], right[t]) for t in stamps[:n]]


def write_camchain(euroc: Path, path: Path) -> Path:
    """The excerpt's two sensor.yaml as a Kalibr camchain (T_cn_cnm1 = inv(T_BS1) @ T_BS0)."""
    cams = [read_sensor_yaml(euroc / "mav0" / c / "sensor.yaml") for c in ("cam0", "cam1")]
    chain = {}
    for i, cam in enumerate(cams):
        chain[f"cam{i}"] = {
            "camera_model": "pinhole",
            "intrinsics": [float(cam.K[0, 0]), float(cam.K[1, 1]), float(cam.K[0, 2]), float(cam.K[1, 2])],
            "distortion_model": "radtan",
            "distortion_coeffs": [float(v) for v in cam.distortion],
            "resolution": [cam.width, cam.height],
            "rostopic": [LEFT, RIGHT][i],
        }
    T = inv_T(cams[1].T_body_cam) @ cams[0].T_body_cam
    chain["cam1"]["T_cn_cnm1"] = T.tolist()
    path.write_text(yaml.safe_dump(chain))
    return path


def write_euroc_bag(euroc: Path, path: Path, kind: str, jpeg: bool = False) -> Path:
    writer = BagWriter(path, kind)
    for stamp, left, right in euroc_pairs(euroc):
        for topic, file in ((LEFT, left), (RIGHT, right)):
            gray = cv2.imread(str(file), cv2.IMREAD_GRAYSCALE)
            if jpeg:
                writer.jpeg(topic, stamp, gray)
            else:
                writer.image(topic, stamp, gray)
    writer.close()
    return path


def poses(dataset) -> np.ndarray:
    steps = list(run_odometry(dataset, max_frames=FRAMES))
    assert all(s.status != "failed" for s in steps)
    return trajectory_of(steps).poses


@pytest.fixture(scope="module")
def euroc_reference(euroc) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return poses(open_dataset(euroc))


@pytest.fixture(scope="module")
def camchain(euroc, tmp_path_factory) -> Path:
    return write_camchain(euroc, tmp_path_factory.mktemp("calib") / "camchain.yaml")


@pytest.fixture(scope="module")
def camchain_reference(euroc, camchain) -> np.ndarray:
    """The ASL folder's trajectory with the camchain: what a bag with it must give exactly."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return poses(open_dataset(euroc, calib=camchain))


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:.*dropped")
@pytest.mark.filterwarnings("ignore:.*ground truth left out")
def test_kalibr_camchain_gives_the_sensor_yaml_trajectory(
    euroc, camchain, euroc_reference, camchain_reference
):
    """The same calibration up to rounding (T_cn_cnm1 is a product of the two T_BS): the same
    rectified camera to 1e-9, and trajectories within 0.1 mm (the remap tables' fixed point
    turns a rounding difference into a sub-pixel one in a few pixels)."""
    a, b = open_dataset(euroc, calib=camchain).camera, open_dataset(euroc).camera
    assert np.allclose([a.fx, a.fy, a.cx, a.cy, a.baseline], [b.fx, b.fy, b.cx, b.cy, b.baseline], atol=1e-9)
    diff = np.abs(camchain_reference - euroc_reference).max()
    print(f"camchain vs sensor.yaml: max pose element difference {diff:.3g}")
    assert diff <= 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_raw_bag_gives_the_asl_trajectory(euroc, camchain, camchain_reference, tmp_path, kind):
    bag = write_euroc_bag(euroc, bag_path(tmp_path, kind), kind)
    ds = open_dataset(bag, calib=camchain)  # topics from the camchain's rostopic
    assert len(ds) == FRAMES
    stamps = np.array([t for t, _, _ in euroc_pairs(euroc)]) * 1e-9
    assert np.array_equal(ds.timestamps, stamps)
    diff = np.abs(poses(ds) - camchain_reference).max()
    print(f"{kind} bag vs ASL folder (same camchain): max pose element difference {diff:.3g}")
    assert diff <= 1e-9


@pytest.mark.slow
def test_jpeg_bag_runs(euroc, camchain, camchain_reference, tmp_path):
    bag = write_euroc_bag(euroc, bag_path(tmp_path, "mcap"), "mcap", jpeg=True)
    est = poses(open_dataset(bag, LEFT, RIGHT, camchain))
    diff = np.linalg.norm(est[:, :3, 3] - camchain_reference[:, :3, 3], axis=1).max()
    print(f"JPEG bag vs ASL folder: max position difference {diff * 1000:.2f} mm")


def synthetic_bag(
    tmp_path: Path,
    kind: str = "ros1",
    frames: int = 4,
    encoding: str = "mono8",
    info: bool = True,
    skip_right: tuple[int, ...] = (),
) -> Path:
    """A small bag of noise images with CameraInfo for an ideal 0.1 m rig."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = bag_path(tmp_path, kind)
    writer = BagWriter(path, kind)
    rng = np.random.default_rng(0)
    K = np.array([[400.0, 0, 320], [0, 400.0, 240], [0, 0, 1]])
    for i in range(frames):
        stamp = 10**9 + i * 50_000_000
        gray = rng.integers(0, 256, (480, 640), dtype=np.uint8)
        writer.image(LEFT, stamp, gray, encoding)
        if i not in skip_right:
            writer.image(RIGHT, stamp + 200_000, gray, encoding)  # 0.2 ms apart: paired
        if info and i == 0:
            writer.camera_info("/cam0/camera_info", stamp, K, 0.0, (640, 480))
            writer.camera_info("/cam1/camera_info", stamp, K, 0.1, (640, 480))
    writer.close()
    return path


@pytest.mark.parametrize("kind", KINDS)
def test_camera_info_calibration(tmp_path, kind):
    ds = open_dataset(synthetic_bag(tmp_path, kind))
    assert len(ds) == 4
    assert abs(ds.camera.baseline - 0.1) < 1e-9 and ds.camera.fx == 400.0
    frame = ds[2]
    assert frame.left.shape == (480, 640) and np.array_equal(frame.left, frame.right)


def test_bag_info(tmp_path):
    bag = synthetic_bag(tmp_path)
    result = run_vcrn("bag", "info", bag)
    assert result.returncode == 0, result.stderr
    assert f"{LEFT}\tsensor_msgs/msg/Image\t4" in result.stdout
    assert "/cam1/camera_info\tsensor_msgs/msg/CameraInfo\t1" in result.stdout


def test_missing_right_frames_are_dropped_with_a_count(tmp_path):
    bag = synthetic_bag(tmp_path, skip_right=(1, 2))
    with pytest.warns(UserWarning, match=r"dropped 2 frames .*\(2 left, 0 right\)") as caught:
        result = run_vcrn("odometry", bag, "--out", tmp_path / "t.tum")
    assert result.returncode == 0, result.stderr
    assert len([w for w in caught if "dropped" in str(w.message)]) == 1
    assert "positions 2" in result.stdout


def one_line_error(result, bag: Path) -> str:
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"vcrn: error: {bag}"), result.stderr
    return lines[0]


def test_bad_bags_are_one_line_errors(tmp_path):
    out = tmp_path / "t.tum"
    bag = synthetic_bag(tmp_path / "a")
    line = one_line_error(run_vcrn("odometry", bag, "--out", out, "--left", "/nope", "--right", RIGHT), bag)
    assert "no image topic /nope" in line
    bag = synthetic_bag(tmp_path / "b", encoding="yuv422")
    assert "encoding 'yuv422'" in one_line_error(run_vcrn("odometry", bag, "--out", out), bag)
    bag = synthetic_bag(tmp_path / "c", info=False)
    assert "no CameraInfo" in one_line_error(run_vcrn("odometry", bag, "--out", out), bag)


def test_camchain_errors(tmp_path):
    chain = tmp_path / "camchain.yaml"
    chain.write_text("cam0: {camera_model: pinhole}\n")
    with pytest.raises(InputError, match="camchain.yaml: not a Kalibr camchain"):
        open_dataset(synthetic_bag(tmp_path), calib=chain)  # an error names the camchain
    bag = synthetic_bag(tmp_path / "bag")
    cam = {"intrinsics": [400, 400, 320, 240], "resolution": [640, 480], "distortion_model": "fov"}
    for change, error in (
        ({}, "cam0.distortion_model 'fov' is not supported"),
        ({"distortion_model": "equidistant", "distortion_coeffs": [0.1] * 5}, "has 5 values"),
    ):
        entry = {**cam, **change}
        chain.write_text(yaml.safe_dump({"cam0": entry, "cam1": {**entry, "T_cn_cnm1": np.eye(4).tolist()}}))
        result = run_vcrn("odometry", bag, "--out", tmp_path / "t.tum", "--calib", chain)
        assert error in one_line_error(result, chain)


def test_decode_image_encodings():
    from types import SimpleNamespace

    from vcrn.datasets.bag import decode_image

    gray = np.arange(12, dtype=np.uint8).reshape(3, 4) * 20

    def msg(encoding: str, data: np.ndarray, step: int, bigendian: int = 0) -> SimpleNamespace:
        return SimpleNamespace(
            encoding=encoding, height=3, width=4, step=step, is_bigendian=bigendian, data=data.reshape(-1)
        )

    padded = np.hstack([gray, np.zeros((3, 2), np.uint8)])  # a row step wider than the image
    assert np.array_equal(decode_image(msg("mono8", padded, 6), "x"), gray)
    wide = (gray.astype(np.uint16) * 256).astype(">u2")
    assert np.array_equal(decode_image(msg("mono16", wide.view(np.uint8), 8, 1), "x"), gray)
    bgr = np.repeat(gray[:, :, None], 3, axis=2)
    assert np.array_equal(decode_image(msg("bgr8", bgr, 12), "x"), gray)
    assert decode_image(msg("bayer_rggb8", gray, 4), "x").shape == (3, 4)
    with pytest.raises(InputError, match="x: image data too short"):
        decode_image(msg("mono8", gray[:2], 4), "x")


def fisheye_view(image: np.ndarray, K_pin: np.ndarray, K_fish: np.ndarray, D: np.ndarray) -> np.ndarray:
    """What an equidistant camera (K_fish, D) at the same place sees of a pinhole image."""
    h, w = image.shape
    grid = np.stack(np.meshgrid(np.arange(w), np.arange(h)), axis=-1).reshape(-1, 1, 2).astype(float)
    xy = cv2.fisheye.undistortPoints(grid, K_fish, D).reshape(h, w, 2)
    map_x = (K_pin[0, 0] * xy[..., 0] + K_pin[0, 2]).astype(np.float32)
    map_y = (K_pin[1, 1] * xy[..., 1] + K_pin[1, 2]).astype(np.float32)
    return cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:.*dropped")
def test_equidistant_camchain_is_rectified(euroc, tmp_path):
    """EuRoC's rectified pair seen through fisheye lenses, rectified again from an equidistant
    camchain: mapped back to the pinhole camera, the images match the originals."""
    ds = open_dataset(euroc)
    cam = ds.camera
    K_pin = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1.0]])
    K_fish = np.array([[0.8 * cam.fx, 0, cam.cx], [0, 0.8 * cam.fy, cam.cy], [0, 0, 1.0]])
    D = np.array([0.05, -0.01, 0.002, 0.0])
    entry = {
        "camera_model": "pinhole",
        "intrinsics": [float(K_fish[0, 0]), float(K_fish[1, 1]), float(cam.cx), float(cam.cy)],
        "distortion_model": "equidistant",
        "distortion_coeffs": D.tolist(),
        "resolution": [cam.width, cam.height],
    }
    T = np.eye(4)
    T[0, 3] = -cam.baseline
    chain = tmp_path / "camchain.yaml"
    chain.write_text(yaml.safe_dump({"cam0": entry, "cam1": {**entry, "T_cn_cnm1": T.tolist()}}))
    frame = ds[0]
    writer = BagWriter(tmp_path / "fish.bag", "ros1")
    for topic, image in ((LEFT, frame.left), (RIGHT, frame.right)):
        writer.image(topic, 10**9, fisheye_view(image, K_pin, K_fish, D))
    writer.close()
    fish = open_dataset(tmp_path / "fish.bag", LEFT, RIGHT, chain)
    assert abs(fish.camera.baseline - cam.baseline) < 1e-9
    K_new = np.array([[fish.camera.fx, 0, fish.camera.cx], [0, fish.camera.fy, fish.camera.cy], [0, 0, 1]])
    back = fish[0]
    H = K_pin @ np.linalg.inv(K_new)
    for original, rectified in ((frame.left, back.left), (frame.right, back.right)):
        again = cv2.warpPerspective(rectified, H, (cam.width, cam.height))
        inner = (slice(120, 360), slice(190, 560))
        error = np.abs(again[inner].astype(float) - original[inner]).mean()
        print(f"fisheye round trip: mean absolute difference {error:.2f} grey levels")
        assert error < 4.0


def test_a_run_from_a_bag_is_stored_under_the_bags_name(tmp_path):
    bag = synthetic_bag(tmp_path / "data")
    network = tmp_path / "net.sqlite"
    result = run_vcrn("survey", bag, "--network", network, "--out", tmp_path / "res")
    assert result.returncode == 0, result.stderr
    with NetworkStore.open(network, readonly=True) as store:
        assert [r.name for r in store.runs()] == [bag.stem]
