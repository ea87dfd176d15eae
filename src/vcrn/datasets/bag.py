"""ROS 1 bags (``.bag``) and ROS 2 bags (a folder with ``metadata.yaml``, sqlite3 or MCAP), read
through ``rosbags`` without a ROS installation.

The left and right image topics are paired by header stamp; the cameras come from a Kalibr
camchain or from the ``sensor_msgs/CameraInfo`` topics beside the images, and are rectified as
the ASL reader rectifies them. Frames are read lazily: each holds its two messages' connection and
bag time, and only the open dataset's reader is kept.
"""

from __future__ import annotations

import struct
import warnings
import weakref
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.typesys import Stores, get_typestore

from vcrn.datasets.asl import AslCamera, rectify
from vcrn.datasets.base import StereoDataset
from vcrn.datasets.kalibr import read_camchain
from vcrn.errors import InputError

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
NAV_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped")
BAYER = {
    "bayer_rggb8": cv2.COLOR_BayerRG2GRAY,
    "bayer_bggr8": cv2.COLOR_BayerBG2GRAY,
    "bayer_gbrg8": cv2.COLOR_BayerGB2GRAY,
    "bayer_grbg8": cv2.COLOR_BayerGR2GRAY,
}
COLOUR = {"bgr8": cv2.COLOR_BGR2GRAY, "rgb8": cv2.COLOR_RGB2GRAY}
ENCODINGS = ("mono8", "mono16", *COLOUR, *BAYER)


def is_bag(path: Path) -> bool:
    """A ROS 1 ``.bag`` file or a ROS 2 bag folder (``metadata.yaml``)."""
    return (path.is_file() and path.suffix == ".bag") or (
        path.is_dir() and (path / "metadata.yaml").is_file()
    )


def open_reader(path: Path) -> AnyReader:
    """An open ``AnyReader`` with the typestore of the bag's ROS version (for bags that do not
    embed their message definitions); a broken bag is an ``InputError`` naming it."""
    store = Stores.ROS1_NOETIC if path.suffix == ".bag" else Stores.LATEST
    try:
        reader = AnyReader([path], default_typestore=get_typestore(store))
        reader.open()
    except (AnyReaderError, ValueError, KeyError) as exc:
        raise InputError(f"{path}: cannot read the bag ({' '.join(str(exc).split())})") from exc
    return reader


def header_stamp_ns(raw: bytes | memoryview, ros2: bool) -> int:
    """The header stamp (ns) from the start of a serialized message with a ``std_msgs/Header``
    first: read from the bytes, so that a scan need not deserialize every image."""
    if ros2:  # CDR: 4-byte encapsulation header (byte 1: 1 little endian), then sec, nanosec
        order = "<" if raw[1] == 1 else ">"
        sec, nsec = struct.unpack_from(f"{order}iI", raw, 4)
    else:  # ROS 1: seq, then sec, nsec
        sec, nsec = struct.unpack_from("<II", raw, 4)
    return sec * 1_000_000_000 + nsec


@dataclass(frozen=True)
class _Message:
    """Where one image message lies: its topic, connection id, bag time and header stamp (the
    connection id, not the connection, so that another reader of the bag finds it)."""

    topic: str
    connection_id: int
    bag_time: int
    stamp: int


class BagDataset(StereoDataset):
    """A stereo pair of image topics in a ROS bag; frames paired by header stamp, rectified on load."""

    def __init__(
        self,
        path: str | Path,
        left_topic: str | None = None,
        right_topic: str | None = None,
        calib: Path | None = None,
        pair_tolerance_s: float = 1e-3,
    ) -> None:
        path = Path(path)
        self.path = path
        cams = read_camchain(Path(calib)) if calib is not None else None
        reader = open_reader(path)
        self._reader: AnyReader | None = None
        try:
            images: dict[str, list[Connection]] = {}  # a ROS 1 topic may have several connections
            for c in reader.connections:
                if c.msgtype in IMAGE_TYPES:
                    images.setdefault(c.topic, []).append(c)
            left_topic = left_topic or (cams[2][0] if cams else None)
            right_topic = right_topic or (cams[2][1] if cams else None)
            left_topic, right_topic = _choose_topics(path, images, left_topic, right_topic)
            left = self._scan(path, reader, images[left_topic])
            right = self._scan(path, reader, images[right_topic])
            if cams is not None:
                left_cam, right_cam, calib_path = cams[0], cams[1], Path(calib)
            else:
                left_cam, right_cam = _cameras_from_info(path, reader, left_topic, right_topic)
                calib_path = path
        finally:
            reader.close()
        self._frames = _pair(path, left, right, round(pair_tolerance_s * 1e9))
        self.timestamps = np.array([m.stamp for m, _ in self._frames], dtype=np.int64) * 1e-9
        self.camera, self.T_cam0_rect, self._maps = rectify(left_cam, right_cam, calib_path)

    @staticmethod
    def _scan(path: Path, reader: AnyReader, connections: list[Connection]) -> list[_Message]:
        """Every message of one image topic, sorted by header stamp; stamps out of bag order or
        repeated are a warning with their count (a repeated stamp keeps its first message)."""
        messages: list[_Message] = []
        topic = connections[0].topic
        for connection, bag_time, raw in reader.messages(connections):
            try:
                stamp = header_stamp_ns(raw, reader.is2)
            except (struct.error, IndexError) as exc:
                raise InputError(f"{path}: {topic}: truncated message at {bag_time} ns") from exc
            messages.append(_Message(connection.topic, connection.id, bag_time, stamp))
        if not messages:
            raise InputError(f"{path}: topic {topic} has no messages")
        stamps = np.array([m.stamp for m in messages])
        backwards = int(np.sum(np.diff(stamps) < 0))
        if backwards:
            warnings.warn(f"{path}: {topic}: {backwards} header stamps out of order; sorted", stacklevel=3)
        unique: dict[int, _Message] = {}
        for m in messages:
            unique.setdefault(m.stamp, m)
        if len(unique) < len(messages):
            warnings.warn(
                f"{path}: {topic}: dropped {len(messages) - len(unique)} messages with a "
                "repeated header stamp",
                stacklevel=3,
            )
        return [unique[s] for s in sorted(unique)]

    def _load_pair(self, index: int) -> tuple[np.ndarray, np.ndarray, Path]:
        if self._reader is None:
            self._reader = open_reader(self.path)
            self._connections = {c.id: c for c in self._reader.connections}
            weakref.finalize(self, self._reader.close)
        left, right = (self._image(m) for m in self._frames[index])
        if self._maps is not None and left.shape == right.shape == (self.camera.height, self.camera.width):
            (l1, l2), (r1, r2) = self._maps
            left = cv2.remap(left, l1, l2, cv2.INTER_LINEAR)
            right = cv2.remap(right, r1, r2, cv2.INTER_LINEAR)
        return left, right, self.path

    def _image(self, message: _Message) -> np.ndarray:
        """One image message as grayscale uint8."""
        reader = self._reader
        assert reader is not None
        connection = self._connections[message.connection_id]
        found = (
            raw
            for _, _, raw in reader.messages([connection], message.bag_time, message.bag_time + 1)
            if header_stamp_ns(raw, reader.is2) == message.stamp
        )
        raw = next(found, None)
        where = f"{self.path}: {message.topic} at {message.stamp} ns"
        if raw is None:
            raise InputError(f"{where}: message not found")
        try:
            msg = reader.deserialize(raw, connection.msgtype)
        except AnyReaderError as exc:
            raise InputError(f"{where}: cannot deserialize ({exc})") from exc
        return decode_image(msg, where)


def decode_image(msg: object, where: str) -> np.ndarray:
    """A ``sensor_msgs/Image`` or ``CompressedImage`` as grayscale uint8 (mono16 divided by 256,
    colour converted, Bayer debayered)."""
    data = np.asarray(msg.data, dtype=np.uint8)
    if not hasattr(msg, "encoding"):  # CompressedImage
        image = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
        if image is None:
            raise InputError(f"{where}: cannot decode the compressed image ({msg.format})")
        return image
    encoding, height, width, step = msg.encoding.lower(), msg.height, msg.width, msg.step
    if encoding not in ENCODINGS:
        raise InputError(f"{where}: image encoding {msg.encoding!r} is not supported: {', '.join(ENCODINGS)}")
    channels = 3 if encoding in COLOUR else 1
    size = 2 if encoding == "mono16" else 1
    if step < width * channels * size or data.size < step * height:
        raise InputError(f"{where}: image data too short for {width}x{height} {encoding} (step {step})")
    rows = data[: step * height].reshape(height, step)[:, : width * channels * size]
    if encoding == "mono16":
        dtype = ">u2" if msg.is_bigendian else "<u2"
        return (rows.copy().view(dtype).reshape(height, width) >> 8).astype(np.uint8)
    if encoding in COLOUR:
        return cv2.cvtColor(np.ascontiguousarray(rows.reshape(height, width, 3)), COLOUR[encoding])
    if encoding in BAYER:
        return cv2.cvtColor(np.ascontiguousarray(rows), BAYER[encoding])
    return np.ascontiguousarray(rows)


def _choose_topics(
    path: Path, images: dict[str, list[Connection]], left: str | None, right: str | None
) -> tuple[str, str]:
    """The given topics, checked; without them, the bag's only two image topics (left first by
    name: ``left`` or ``cam0``)."""
    listing = ", ".join(sorted(images)) or "none"
    if left is None or right is None:
        if len(images) != 2:
            raise InputError(f"{path}: give --left and --right (image topics: {listing})")
        a, b = sorted(images)
        left, right = (b, a) if ("left" in b or "cam0" in b) and not ("left" in a or "cam0" in a) else (a, b)
    for topic in (left, right):
        if topic not in images:
            raise InputError(f"{path}: no image topic {topic} (image topics: {listing})")
    if left == right:
        raise InputError(f"{path}: the left and right topics are the same ({left})")
    return left, right


def _pair(path: Path, left: list[_Message], right: list[_Message], tolerance_ns: int) -> list[tuple]:
    """Left and right messages whose stamps differ by at most the tolerance, one to one; the
    unpaired ones dropped with one warning."""
    right_stamps = np.array([m.stamp for m in right], dtype=np.int64)
    pairs, used = [], set()
    for m in left:
        j = int(np.searchsorted(right_stamps, m.stamp))
        near = [k for k in (j - 1, j) if 0 <= k < len(right) and k not in used]
        best = min(near, key=lambda k: abs(right_stamps[k] - m.stamp), default=None)
        if best is not None and abs(right_stamps[best] - m.stamp) <= tolerance_ns:
            used.add(best)
            pairs.append((m, right[best]))
    dropped = len(left) + len(right) - 2 * len(pairs)
    if dropped:
        warnings.warn(
            f"{path}: dropped {dropped} frames without a partner within {tolerance_ns / 1e6:g} ms "
            f"({len(left) - len(pairs)} left, {len(right) - len(pairs)} right)",
            stacklevel=3,
        )
    if not pairs:
        raise InputError(f"{path}: no left and right stamps within {tolerance_ns / 1e6:g} ms of each other")
    return pairs


def camera_info_topic(image_topic: str) -> str:
    """``/ns/image_raw`` -> ``/ns/camera_info``."""
    return f"{image_topic.rsplit('/', 1)[0]}/camera_info"


def _field(msg: object, name: str) -> np.ndarray:
    """A CameraInfo array under its ROS 2 (``k``) or ROS 1 (``K``) name."""
    return np.asarray(
        getattr(msg, name.lower(), None) if hasattr(msg, name.lower()) else getattr(msg, name), float
    )


def _cameras_from_info(path: Path, reader: AnyReader, left: str, right: str) -> tuple[AslCamera, AslCamera]:
    """The raw cameras from the first CameraInfo beside each image topic; the right camera's
    pose from the P matrices' baseline (``P[0, 3] = -fx * B``), which needs R = identity."""
    infos = []
    for topic in (camera_info_topic(left), camera_info_topic(right)):
        conns = [c for c in reader.connections if c.topic == topic and c.msgtype == CAMERA_INFO_TYPE]
        first = next(reader.messages(conns), None) if conns else None
        if first is None:
            raise InputError(f"{path}: no CameraInfo on {topic} and no --calib camchain.yaml")
        infos.append((topic, reader.deserialize(first[2], first[0].msgtype)))
    cameras = []
    for topic, info in infos:
        model = info.distortion_model or "plumb_bob"
        D = _field(info, "D")
        if model not in ("plumb_bob", "none", "") and np.any(D):
            raise InputError(f"{path}: {topic}: distortion model {model!r} is not supported (plumb_bob)")
        if not np.allclose(_field(info, "R").reshape(3, 3), np.eye(3), atol=1e-9):
            raise InputError(
                f"{path}: {topic}: R is not the identity (a rectifying rotation), so the pair's "
                "extrinsics are unknown: give --calib camchain.yaml"
            )
        K = _field(info, "K").reshape(3, 3)
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError(f"{path}: {topic}: K has no positive focal lengths (camera not calibrated?)")
        cameras.append((K, D[:5], _field(info, "P").reshape(3, 4), int(info.width), int(info.height)))
    (_, _, P0, _, _), (_, _, P1, _, _) = cameras
    baseline = float((P0[0, 3] - P1[0, 3]) / P1[0, 0])
    if baseline <= 0:
        raise InputError(
            f"{path}: {infos[1][0]}: P[0, 3] gives no positive baseline ({baseline:.4g} m): "
            "give --calib camchain.yaml"
        )
    T_cam0_cam1 = np.eye(4)
    T_cam0_cam1[0, 3] = baseline
    (K0, D0, _, w0, h0), (K1, D1, _, w1, h1) = cameras
    return AslCamera(K0, D0, np.eye(4), w0, h0), AslCamera(K1, D1, T_cam0_cam1, w1, h1)


@dataclass(frozen=True)
class TopicSummary:
    """One topic of ``vcrn bag info``: type, messages, rate and (images) encoding."""

    topic: str
    msgtype: str
    count: int
    rate_hz: float | None
    encoding: str | None


def summarize_bag(path: Path) -> Iterator[TopicSummary]:
    """The image, camera-info and navigation topics of a bag, with counts, rates and encodings."""
    reader = open_reader(path)
    try:
        wanted = (*IMAGE_TYPES, CAMERA_INFO_TYPE, *NAV_TYPES)
        for topic, info in sorted(reader.topics.items()):
            if info.msgtype not in wanted:
                continue
            conns = list(info.connections)
            times = [t for _, t, _ in reader.messages(conns)] if info.msgcount else []
            rate = (
                (len(times) - 1) / ((times[-1] - times[0]) * 1e-9)
                if len(times) > 1 and times[-1] > times[0]
                else None
            )
            encoding = None
            if info.msgtype == "sensor_msgs/msg/Image" and times:
                conn, _, raw = next(reader.messages(conns))
                encoding = reader.deserialize(raw, conn.msgtype).encoding
            elif info.msgtype == "sensor_msgs/msg/CompressedImage" and times:
                conn, _, raw = next(reader.messages(conns))
                encoding = reader.deserialize(raw, conn.msgtype).format
            yield TopicSummary(topic, info.msgtype, len(times), rate, encoding)
    finally:
        reader.close()
