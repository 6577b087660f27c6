"""MCAP logs with Foxglove schemas: a writer of the docking run's signals and a reader.

Visual data use Foxglove's protobuf schemas (``foxglove_schemas_protobuf``: CompressedImage,
RawImage, CameraCalibration, FrameTransforms, PosesInFrame, ImageAnnotations), so Foxglove's
Image, 3D and Plot panels show them as they are (``docs/foxglove_layout.json``). Scalar signals
(phase, weights, Lyapunov values and rates, thrust, solve times) are JSON messages with a JSON
schema, which Foxglove plots field by field. Chunks are zstd-compressed (LZ4 chunks made a
simulated dock of diagrams/sim.yaml no faster, 1.42-1.47 of real time against 1.43-1.47 in three
interleaved pairs, and its log 22.8 MB instead of 15.6).

The writer encodes and writes on a thread of its own (JPEG, 16-bit depth, zstd chunks: ~8 ms per
640x480 image pair that would otherwise hold up the simulation loop); messages keep their order
and nothing is dropped (the caller waits when MAX_PENDING messages are queued).

Times are nanoseconds: simulated time from 0 in simulated episodes, Unix time in hardware runs.
"""

import json
import queue
import threading
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.schema import register_schema

# Topic -> (schema kind, what it holds). Protobuf topics name their Foxglove schema.
TOPICS = {
    "/camera/color": ("foxglove.CompressedImage", "colour image (JPEG), optical frame"),
    "/camera/depth": ("foxglove.RawImage", "depth image, 16UC1 millimetres (0 = no return)"),
    "/camera/calibration": ("foxglove.CameraCalibration", "the camera's K and size"),
    "/camera/features": ("foxglove.ImageAnnotations", "fiducials detected and desired (s*)"),
    "/tf": ("foxglove.FrameTransforms", "map -> base_link, station_estimate, station; camera"),
    "/mpc/predicted_path": ("foxglove.PosesInFrame", "the MPC's predicted poses, map frame"),
    "/autonomy/phase": ("json", "supervisor phase and abort reason"),
    "/autonomy/weights": ("json", "hybrid weights w_p, w_s (5.15)-(5.17)"),
    "/autonomy/lyapunov": ("json", "V_p, V_s and their rates dV_p, dV_s"),
    "/control/thrust": ("json", "thrust command u (4)"),
    "/control/solve_time": ("json", "MPC solve time [ms]"),
}
_JSON_SCHEMAS = {
    "/autonomy/phase": {"phase": "integer", "name": "string", "abort_reason": "string"},
    "/autonomy/weights": {"w_p": "number", "w_s": "number"},
    "/autonomy/lyapunov": {"V_p": "number", "V_s": "number", "dV_p": "number", "dV_s": "number"},
    "/control/thrust": {"u": "array"},
    "/control/solve_time": {"ms": "number"},
}
_PROTOBUF = {
    "foxglove.CompressedImage": CompressedImage,
    "foxglove.RawImage": RawImage,
    "foxglove.CameraCalibration": CameraCalibration,
    "foxglove.ImageAnnotations": ImageAnnotations,
    "foxglove.FrameTransforms": FrameTransforms,
    "foxglove.PosesInFrame": PosesInFrame,
}


# Messages queued for the writer's thread at most (images: ~1.5 MB each).
MAX_PENDING = 32


def _set_time(timestamp, t_ns: int) -> None:
    timestamp.seconds, timestamp.nanos = divmod(int(t_ns), 1_000_000_000)


def _set_pose(pose, x: float, y: float, z: float, yaw: float) -> None:
    pose.position.x, pose.position.y, pose.position.z = float(x), float(y), float(z)
    pose.orientation.w, pose.orientation.z = float(np.cos(yaw / 2)), float(np.sin(yaw / 2))


class FoxgloveMcapWriter:
    """Writes one run's signals to an MCAP file (call :meth:`close` at the end).

    ``counts`` (messages per topic) count a message when it is handed over; an error of the
    writer's thread is raised by the next call (or :meth:`close`)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="drake_dock")
        self._channels: dict[str, int] = {}
        self.counts: Counter = Counter()
        self._closed = False
        self._error: BaseException | None = None
        self._pending: queue.Queue = queue.Queue(maxsize=MAX_PENDING)
        self._thread = threading.Thread(target=self._drain, name="mcap-writer", daemon=True)
        self._thread.start()

    def _channel(self, topic: str) -> int:
        if topic not in self._channels:
            kind = TOPICS[topic][0]
            if kind == "json":
                schema = {
                    "type": "object",
                    "properties": {k: {"type": v} for k, v in _JSON_SCHEMAS[topic].items()},
                }
                schema_id = self._writer.register_schema(
                    name=topic.strip("/").replace("/", "."),
                    encoding="jsonschema",
                    data=json.dumps(schema).encode(),
                )
                encoding = "json"
            else:
                schema_id = register_schema(self._writer, _PROTOBUF[kind])
                encoding = "protobuf"
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding=encoding, schema_id=schema_id
            )
        return self._channels[topic]

    def _drain(self) -> None:
        """The writer's thread: encode (``data`` may be a function that returns the bytes) and
        write each message in the order handed over, until the None that close() sends."""
        while (item := self._pending.get()) is not None:
            if self._error is not None:
                continue  # after a failure: drop the rest, close() raises it
            topic, t_ns, data, sequence = item
            try:
                self._writer.add_message(
                    channel_id=self._channel(topic),
                    log_time=int(t_ns),
                    publish_time=int(t_ns),
                    data=data() if callable(data) else data,
                    sequence=sequence,
                )
            except BaseException as error:  # noqa: BLE001 - re-raised in the caller's thread
                self._error = error

    def _raise_error(self) -> None:
        if self._error is not None:
            raise RuntimeError(f"MCAP writer of {self.path} failed: {self._error}") from self._error

    def _write(self, topic: str, t_ns: int, data: bytes | Callable[[], bytes]) -> None:
        self._raise_error()
        if self._closed:
            raise ValueError(f"MCAP writer of {self.path} is closed")
        self._pending.put((topic, int(t_ns), data, self.counts[topic]))
        self.counts[topic] += 1

    def write_json(self, topic: str, t_ns: int, values: dict) -> None:
        self._write(topic, t_ns, json.dumps(values, allow_nan=True).encode())

    def write_color(self, t_ns: int, rgb: np.ndarray, quality: int = 80) -> None:
        """A colour image (H, W, 3|4 uint8 RGB[A]) as JPEG (copied now, encoded on the
        writer's thread)."""
        image = np.array(rgb, dtype=np.uint8)  # a plain copy; the channels turn on the thread
        if image.ndim != 3 or image.shape[2] not in (3, 4):
            raise ValueError(f"colour image must be (H, W, 3|4), got {image.shape}")

        def encoded() -> bytes:
            code = cv2.COLOR_RGBA2BGR if image.shape[2] == 4 else cv2.COLOR_RGB2BGR
            bgr = cv2.cvtColor(image, code)
            ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
            if not ok:
                raise ValueError("JPEG encoding failed")
            message = CompressedImage(frame_id="camera_optical", format="jpeg", data=jpeg.tobytes())
            _set_time(message.timestamp, t_ns)
            return message.SerializeToString()

        self._write("/camera/color", t_ns, encoded)

    def write_depth(self, t_ns: int, depth_m: np.ndarray) -> None:
        """A depth image [m] as 16UC1 millimetres, rounded (no return, 0 or inf, as 0); copied
        now, converted on the writer's thread."""
        depth = np.array(depth_m, dtype=np.float32).squeeze()
        if depth.ndim != 2:
            raise ValueError(f"depth image must be (H, W) or (H, W, 1), got {depth.shape}")

        def encoded() -> bytes:
            millimetres = np.rint(np.clip(depth * 1000.0, 0, 65535))
            millimetres = np.where(np.isfinite(depth), millimetres, 0)
            height, width = depth.shape
            message = RawImage(
                frame_id="camera_optical",
                width=width,
                height=height,
                encoding="16UC1",
                step=2 * width,
                data=millimetres.astype("<u2").tobytes(),
            )
            _set_time(message.timestamp, t_ns)
            return message.SerializeToString()

        self._write("/camera/depth", t_ns, encoded)

    def write_calibration(self, t_ns: int, K: np.ndarray, width: int, height: int) -> None:
        K = np.asarray(K, dtype=float)
        message = CameraCalibration(frame_id="camera_optical", width=width, height=height)
        message.distortion_model = "plumb_bob"
        message.D.extend([0.0] * 5)
        message.K.extend(K.reshape(-1).tolist())
        message.R.extend(np.eye(3).reshape(-1).tolist())
        P = np.hstack([K, np.zeros((3, 1))])
        message.P.extend(P.reshape(-1).tolist())
        _set_time(message.timestamp, t_ns)
        self._write("/camera/calibration", t_ns, message.SerializeToString())

    def write_transforms(self, t_ns: int, transforms: list) -> None:
        """``transforms``: (parent, child, X_PC as a 4x4 matrix)."""
        message = FrameTransforms()
        for parent, child, X in transforms:
            X = np.asarray(X, dtype=float)
            transform = message.transforms.add(parent_frame_id=parent, child_frame_id=child)
            _set_time(transform.timestamp, t_ns)
            transform.translation.x, transform.translation.y, transform.translation.z = X[:3, 3]
            w, x, y, z = _quaternion_wxyz(X[:3, :3])
            transform.rotation.w, transform.rotation.x = w, x
            transform.rotation.y, transform.rotation.z = y, z
        self._write("/tf", t_ns, message.SerializeToString())

    def write_path(self, t_ns: int, poses_xy_yaw: np.ndarray, frame_id: str = "map") -> None:
        message = PosesInFrame(frame_id=frame_id)
        _set_time(message.timestamp, t_ns)
        for x, y, yaw in poses_xy_yaw:
            _set_pose(message.poses.add(), x, y, 0.05, yaw)
        self._write("/mpc/predicted_path", t_ns, message.SerializeToString())

    def write_features(self, t_ns: int, detected: np.ndarray, valid, desired: np.ndarray) -> None:
        """Detected fiducials (N, 2) [px] (those with ``valid``) as green points, the desired
        ones s* as red circles."""
        message = ImageAnnotations()
        for points, colour, kind in (
            ([p for p, ok in zip(detected, valid) if ok], (0.1, 0.9, 0.1), PointsAnnotation.POINTS),
            (list(desired), (0.9, 0.1, 0.1), PointsAnnotation.LINE_LOOP),
        ):
            annotation = message.points.add(type=kind, thickness=6.0)
            _set_time(annotation.timestamp, t_ns)
            annotation.outline_color.r, annotation.outline_color.g = colour[0], colour[1]
            annotation.outline_color.b, annotation.outline_color.a = colour[2], 1.0
            for u, v in points:
                annotation.points.add(x=float(u), y=float(v))
        self._write("/camera/features", t_ns, message.SerializeToString())

    def close(self) -> None:
        """Write what is queued, finish the file; raises the writer thread's error, if any."""
        if not self._closed:
            self._closed = True
            self._pending.put(None)
            self._thread.join()
            try:
                if self._error is None:
                    self._writer.finish()
            finally:
                self._file.close()
        self._raise_error()


def _quaternion_wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    # Imported here: the writer's only Drake use, for a robust rotation -> quaternion.
    from pydrake.math import RotationMatrix

    q = RotationMatrix(np.asarray(R, dtype=float)).ToQuaternion()
    return float(q.w()), float(q.x()), float(q.y()), float(q.z())


def read_summary(path: str | Path) -> dict:
    """Topics of an MCAP file with their schema name, encoding and message count, and the time
    span [s]."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            raise ValueError(f"{path}: no MCAP summary (not an MCAP file, or not closed)")
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        topics = {}
        for channel_id, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            topics[channel.topic] = {
                "schema": schema.name if schema else "",
                "encoding": channel.message_encoding,
                "messages": int(counts.get(channel_id, 0)),
            }
        statistics = summary.statistics
        span = (
            (statistics.message_end_time - statistics.message_start_time) / 1e9
            if statistics and statistics.message_count
            else 0.0
        )
    return {"log": str(path), "duration_s": span, "topics": dict(sorted(topics.items()))}


def read_messages(path: str | Path, topics: list[str] | None = None):
    """Yield (topic, log_time [ns], decoded message) of an MCAP file: protobuf messages as
    their Foxglove classes, JSON messages as dicts."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        factory, decoders = DecoderFactory(), {}
        for schema, channel, message in reader.iter_messages(topics=topics):
            if channel.message_encoding == "json":
                yield channel.topic, message.log_time, json.loads(message.data)
                continue
            if schema.id not in decoders:
                decoders[schema.id] = factory.decoder_for(channel.message_encoding, schema)
            yield channel.topic, message.log_time, decoders[schema.id](message.data)


def decode_color(message: CompressedImage) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a CompressedImage."""
    bgr = cv2.imdecode(np.frombuffer(message.data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("CompressedImage data do not decode")
    return bgr[..., ::-1]
