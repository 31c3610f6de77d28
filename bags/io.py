"""Read and write rosbag2 bags (MCAP or sqlite3; ROS 1 bags for reading) with `rosbags`.

No ROS installation is needed. Messages are typed with the ROS 2 Jazzy type store, so
bags written here open in `ros2 bag play`, Foxglove and the `mcap` tools.

- `BagReader(path)`: context manager; `topics`, `counts`, `image_topics()`, and
  `messages(...)`, which yields `BagMessage(topic, msgtype, log_time_ns, index, raw, msg)`.
  Messages that cannot be decoded are either fatal (`on_error="raise"`) or skipped and
  counted in `reader.skipped` (`on_error="skip"`).
- `BagWriter(path, storage="mcap")`: context manager that writes into a temporary
  directory next to `path` and renames it to `path` only when the block succeeds, so a
  failed run never leaves a bag behind. `write(topic, msgtype, msg, log_time_ns)`,
  `write_raw(...)`, `write_image(...)`, `write_camera_info(...)`.

Every failure is a `BagError` with one line naming the file (and topic / message index).
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np

from bags.errors import BagError

IMAGE_TYPE = "sensor_msgs/msg/Image"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
STORAGES = ("mcap", "sqlite3")
ROSBAG2_VERSION = 8  # the version Jazzy's rosbag2 writes

OnError = Literal["raise", "skip"]


@lru_cache(maxsize=1)
def jazzy_typestore() -> Any:
    """The ROS 2 Jazzy message type store (cached; rosbags builds it from source text)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time (rosbags or rclpy object) -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header_stamp_ns(msg: Any) -> int:
    """The header stamp of a stamped message in nanoseconds."""
    return stamp_to_ns(msg.header.stamp)


def make_header(stamp_ns: int, frame_id: str, typestore: Any = None) -> Any:
    """A rosbags std_msgs/Header for `stamp_ns` and `frame_id`."""
    ts = typestore or jazzy_typestore()
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise BagError(f"negative header stamp {stamp_ns} ns")
    time = ts.types["builtin_interfaces/msg/Time"](
        sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
    )
    return ts.types["std_msgs/msg/Header"](stamp=time, frame_id=str(frame_id))


@dataclass(frozen=True)
class BagMessage:
    """One message of a bag.

    `index` counts messages of the same topic from 0 in bag order (the number used in
    error messages); `msg` is the decoded message, or None when read with decode=False.
    """

    topic: str
    msgtype: str
    log_time_ns: int
    index: int
    raw: bytes
    msg: Any | None


@dataclass(frozen=True)
class CopySpec:
    """What a writer needs to copy one topic of a bag (see `BagReader.copy_spec`)."""

    msgtype: str
    msgdef: str
    digest: str
    qos: list[Any]
    to_cdr: Any  # None, or a function raw bytes -> CDR bytes (ROS 1 sources)


def _resolve_bag_path(path: str | Path) -> Path:
    """Accept a rosbag2 directory, its .mcap/.db3 file, a bare .mcap file, a ROS 1 .bag."""
    p = Path(path)
    if not p.exists():
        raise BagError(f"{p}: no such bag (file or directory not found)")
    if p.is_file():
        if p.suffix in (".mcap", ".db3") and (p.parent / "metadata.yaml").exists():
            return p.parent
        if p.suffix in (".bag", ".mcap"):  # ROS 1, or MCAP without metadata.yaml (docs/bags.md)
            return p
        raise BagError(
            f"{p}: not a bag (expected a rosbag2 directory with metadata.yaml, "
            "an .mcap file or a ROS 1 .bag file)"
        )
    if not (p / "metadata.yaml").exists():
        raise BagError(f"{p}: not a rosbag2 bag (directory has no metadata.yaml)")
    return p


class BagReader:
    """Read a rosbag2 (MCAP/sqlite3) or ROS 1 bag; use as a context manager."""

    def __init__(self, path: str | Path) -> None:
        self.path = _resolve_bag_path(path)
        self.skipped: Counter[str] = Counter()
        self.first_errors: list[str] = []
        self._reader: Any = None

    # -- open / close -------------------------------------------------------------
    def __enter__(self) -> BagReader:
        from rosbags.highlevel import AnyReader

        try:
            reader = AnyReader([self.path], default_typestore=jazzy_typestore())
            reader.open()
        except BagError:
            raise
        except Exception as exc:  # rosbags raises several types; all mean "unreadable"
            raise BagError(
                f"{self.path}: cannot open bag (truncated, corrupt or unsupported): "
                f"{_one_line(exc)}"
            ) from None
        self._reader = reader
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._reader is not None:
            with contextlib.suppress(Exception):
                self._reader.close()
            self._reader = None

    @property
    def _r(self) -> Any:
        if self._reader is None:
            raise BagError(f"{self.path}: bag reader is not open (use `with BagReader(...)`)")
        return self._reader

    # -- metadata -----------------------------------------------------------------
    @property
    def storage(self) -> str:
        """'mcap', 'sqlite3' or 'rosbag1'."""
        if self.path.is_file():
            return "rosbag1" if self.path.suffix == ".bag" else "mcap"
        names = [p.name for p in self.path.iterdir()]
        if any(".mcap" in n for n in names):
            return "mcap"
        return "sqlite3" if any(".db3" in n for n in names) else "unknown"

    @property
    def is_ros1(self) -> bool:
        return not self._r.is2

    @property
    def topics(self) -> dict[str, str]:
        """topic -> message type (sorted by topic)."""
        return {c.topic: c.msgtype for c in sorted(self._r.connections, key=lambda c: c.topic)}

    @property
    def counts(self) -> dict[str, int]:
        """topic -> number of messages (from the bag's index)."""
        out: Counter[str] = Counter()
        for c in self._r.connections:
            out[c.topic] += int(c.msgcount)
        return dict(out)

    @property
    def message_count(self) -> int:
        return int(self._r.message_count)

    @property
    def start_ns(self) -> int:
        return int(self._r.start_time)

    @property
    def end_ns(self) -> int:
        return int(self._r.end_time)

    def image_topics(self) -> list[str]:
        """Topics of type sensor_msgs/msg/Image (for error messages and defaults)."""
        return [t for t, ty in self.topics.items() if ty == IMAGE_TYPE]

    def require_topic(self, topic: str, msgtype: str | None = IMAGE_TYPE) -> None:
        """Raise BagError (listing the bag's image topics) unless `topic` is in the bag."""
        topics = self.topics
        if topic not in topics:
            images = ", ".join(self.image_topics()) or "none"
            raise BagError(
                f"{self.path}: topic {topic} not in bag (image topics in this bag: {images})"
            )
        if msgtype is not None and topics[topic] != msgtype:
            raise BagError(
                f"{self.path}: topic {topic} has type {topics[topic]}, expected {msgtype}"
            )

    def copy_spec(self, topic: str) -> CopySpec:
        """How to copy `topic` into a rosbag2 bag unchanged: its type, ROS 2 message
        definition and hash, QoS, and a converter of raw data to CDR (ROS 1 bags)."""
        for c in self._r.connections:
            if c.topic != topic:
                continue
            ts = self._r.typestore
            qos = list(getattr(c.ext, "offered_qos_profiles", None) or ())
            try:
                if self._r.is2 and c.msgdef.data and c.digest:
                    return CopySpec(c.msgtype, c.msgdef.data, c.digest, qos, None)
                jazzy = jazzy_typestore()
                if not self._r.is2 and c.msgtype in jazzy.types:
                    # ROS 1 message of a type ROS 2 also has: rebuild it as the Jazzy type
                    # (fields matched by name; ROS 1 only fields such as Header.seq dropped)
                    msgdef, _ = jazzy.generate_msgdef(c.msgtype, ros_version=2)
                    digest = jazzy.hash_rihs01(c.msgtype)
                    cls = jazzy.types[c.msgtype]

                    def convert(raw: bytes, t: str = c.msgtype, cls: Any = cls, src: Any = ts,
                                dst: Any = jazzy) -> bytes:
                        msg = _rebuild(src.deserialize_ros1(raw, t), cls, dst)
                        return bytes(dst.serialize_cdr(msg, t))

                    return CopySpec(c.msgtype, msgdef, digest, qos, convert)
                msgdef, _ = ts.generate_msgdef(c.msgtype, ros_version=2)
                digest = ts.hash_rihs01(c.msgtype)
            except Exception as exc:
                raise BagError(
                    f"{self.path}: topic {topic}: cannot copy type {c.msgtype}: {_one_line(exc)}"
                ) from None
            to_cdr = None
            if not self._r.is2:
                to_cdr = lambda raw, t=c.msgtype, s=ts: bytes(s.serialize_cdr(  # noqa: E731
                    s.deserialize_ros1(raw, t), t))
            return CopySpec(c.msgtype, msgdef, digest, qos, to_cdr)
        raise BagError(f"{self.path}: topic {topic} not in bag")

    # -- messages -----------------------------------------------------------------
    def decode(self, raw: bytes, msgtype: str) -> Any:
        """Decode one serialized message (CDR, or ROS 1 for ROS 1 bags)."""
        return self._r.deserialize(raw, msgtype)

    def messages(
        self,
        topics: Iterable[str] | None = None,
        *,
        start_ns: int | None = None,
        stop_ns: int | None = None,
        decode: bool = True,
        on_error: OnError = "raise",
    ) -> Iterator[BagMessage]:
        """Messages in log-time order, optionally only of `topics` and in [start, stop).

        A message that fails to decode raises BagError (`on_error="raise"`) or is
        skipped and counted in `self.skipped[topic]` (`on_error="skip"`). A bag whose
        storage breaks off (truncated, corrupt chunk) always raises BagError.
        """
        r = self._r
        wanted = set(topics) if topics is not None else None
        conns = [c for c in r.connections if wanted is None or c.topic in wanted]
        if wanted is not None and not conns:
            return
        index: Counter[str] = Counter()
        it = r.messages(connections=conns, start=start_ns, stop=stop_ns)
        last = "the first message"
        while True:
            try:
                conn, log_time, raw = next(it)
            except StopIteration:
                return
            except Exception as exc:
                raise BagError(
                    f"{self.path}: bag is truncated or corrupt (after {last}): {_one_line(exc)}"
                ) from None
            topic = conn.topic
            i = index[topic]
            index[topic] += 1
            last = f"message {i} of {topic}"
            msg = None
            if decode:
                try:
                    msg = r.deserialize(raw, conn.msgtype)
                except Exception as exc:
                    line = (
                        f"{self.path}: topic {topic} message {i}: cannot decode "
                        f"{conn.msgtype}: {_one_line(exc)}"
                    )
                    if on_error == "raise":
                        raise BagError(line) from None
                    self.note_skip(topic, line)
                    continue
            yield BagMessage(topic, conn.msgtype, int(log_time), i, bytes(raw), msg)

    def note_skip(self, topic: str, line: str) -> None:
        """Count a skipped message of `topic` and remember the first few reasons."""
        self.skipped[topic] += 1
        if len(self.first_errors) < 5:
            self.first_errors.append(line)


def _rebuild(src: Any, cls: Any, store: Any) -> Any:
    """Copy message `src` into the dataclass `cls` of `store`, field by field by name."""
    import dataclasses

    kwargs = {}
    for f in dataclasses.fields(cls):
        value = getattr(src, f.name)
        if dataclasses.is_dataclass(value):
            value = _rebuild(value, store.types[value.__msgtype__], store)
        elif isinstance(value, list) and value and dataclasses.is_dataclass(value[0]):
            value = [_rebuild(v, store.types[v.__msgtype__], store) for v in value]
        kwargs[f.name] = value
    return cls(**kwargs)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 300 else text[:297] + "..."


# ---------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------
def _storage_plugin(storage: str) -> Any:
    from rosbags.rosbag2 import StoragePlugin

    if storage not in STORAGES:
        raise BagError(f"unknown bag storage {storage!r} (choose from {', '.join(STORAGES)})")
    return StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3


def _raw_image_fields(arr: np.ndarray, encoding: str) -> dict[str, Any]:
    """Image fields for encodings semarflow_core.image_msg has no writer for (bgr8,
    mono16, 32FC1, ...): the array's bytes, row-major, little-endian."""
    a = np.ascontiguousarray(arr)
    if a.ndim not in (2, 3):
        raise BagError(f"image array must be HxW or HxWxC, got shape {a.shape}")
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    h, w = a.shape[:2]
    return {
        "height": h,
        "width": w,
        "encoding": encoding,
        "is_bigendian": 0,
        "step": a.strides[0],
        "data": a.reshape(-1).view(np.uint8).tobytes(),
    }


def image_fields(array: np.ndarray, encoding: str | None = None) -> dict[str, Any]:
    """sensor_msgs/Image fields for `array`: rgb8 (HxWx3 uint8), mono8 (HxW uint8) and
    32FC2 (HxWx2 float32) through semarflow_core.image_msg; others byte for byte.
    The encoding defaults from the array's shape and dtype."""
    from semarflow_core import image_msg

    arr = np.asarray(array)
    if encoding is None:
        if arr.dtype == np.uint8 and arr.ndim == 3 and arr.shape[2] == 3:
            encoding = "rgb8"
        elif arr.dtype == np.uint8 and arr.ndim == 2:
            encoding = "mono8"
        elif arr.dtype == np.float32 and arr.ndim == 3 and arr.shape[2] == 2:
            encoding = "32FC2"
        else:
            raise BagError(
                f"cannot infer an image encoding for an array of shape {arr.shape} "
                f"and dtype {arr.dtype}; pass encoding="
            )
    if encoding == "rgb8":
        return image_msg.rgb_to_fields(arr)
    if encoding == "mono8":
        return image_msg.mono8_to_fields(arr)
    if encoding == "32FC2":
        return image_msg.flow_to_fields(arr)
    return _raw_image_fields(arr, encoding)


class BagWriter:
    """Write a rosbag2 bag (MCAP by default) atomically; use as a context manager.

    The bag is written to a temporary directory beside `path` and renamed to `path`
    when the `with` block ends without an exception; on an exception (or Ctrl-C) the
    partial bag is deleted. `path` must not exist unless `overwrite=True`.
    """

    def __init__(
        self,
        path: str | Path,
        storage: str = "mcap",
        *,
        overwrite: bool = False,
        typestore: Any = None,
    ) -> None:
        self.path = Path(path)
        self.storage = storage
        self._plugin = _storage_plugin(storage)
        self.overwrite = overwrite
        self.typestore = typestore or jazzy_typestore()
        self.counts: Counter[str] = Counter()
        self._writer: Any = None
        self._tmpdir: Path | None = None
        self._conns: dict[str, Any] = {}
        self._custom: dict[str, str] = {}
        self._files: dict[str, str] = {}
        if self.path.exists() and not overwrite:
            raise BagError(f"{self.path}: output exists already (remove it or pass --force)")

    def __enter__(self) -> BagWriter:
        from rosbags.rosbag2 import Writer

        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self._tmpdir = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.partial-", dir=parent))
            self._writer = Writer(
                self._tmpdir / self.path.name, version=ROSBAG2_VERSION, storage_plugin=self._plugin
            )
            self._writer.open()
        except Exception as exc:
            self._cleanup()
            raise BagError(f"{self.path}: cannot create bag: {_one_line(exc)}") from None
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is not None:
            with contextlib.suppress(Exception):
                self._writer.abort()
            self._cleanup()
            return
        try:
            for key, value in self._custom.items():
                self._writer.set_custom_data(key, value)
            self._writer.close()
            assert self._tmpdir is not None
            for name, text in self._files.items():
                (self._tmpdir / self.path.name / name).write_text(text)
            if self.path.exists():
                if not self.overwrite:
                    raise BagError(f"{self.path}: output appeared while writing; not replacing")
                if self.path.is_dir():
                    shutil.rmtree(self.path)
                else:
                    self.path.unlink()
            (self._tmpdir / self.path.name).rename(self.path)
        except BagError:
            self._cleanup()
            raise
        except Exception as exc:
            self._cleanup()
            raise BagError(f"{self.path}: cannot finish bag: {_one_line(exc)}") from None
        self._cleanup()

    def _cleanup(self) -> None:
        if self._tmpdir is not None:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            self._tmpdir = None
        self._writer = None

    @property
    def _w(self) -> Any:
        if self._writer is None:
            raise BagError(f"{self.path}: bag writer is not open (use `with BagWriter(...)`)")
        return self._writer

    # -- topics ---------------------------------------------------------------------
    def add_topic(
        self,
        topic: str,
        msgtype: str,
        *,
        msgdef: str | None = None,
        digest: str | None = None,
        qos: Sequence[Any] = (),
    ) -> Any:
        """Register `topic` (done automatically by the write methods). With `msgdef` and
        `digest` the type need not be in the Jazzy type store (copying foreign types)."""
        if topic in self._conns:
            conn = self._conns[topic]
            if conn.msgtype != msgtype:
                raise BagError(
                    f"{self.path}: topic {topic} already has type {conn.msgtype}, not {msgtype}"
                )
            return conn
        try:
            if msgdef is not None and digest:
                conn = self._w.add_connection(
                    topic, msgtype, msgdef=msgdef, rihs01=digest, offered_qos_profiles=qos
                )
            else:
                if msgtype not in self.typestore.types:
                    raise BagError(f"{self.path}: unknown message type {msgtype} for {topic}")
                conn = self._w.add_connection(
                    topic, msgtype, typestore=self.typestore, offered_qos_profiles=qos
                )
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f"{self.path}: cannot add topic {topic}: {_one_line(exc)}") from None
        self._conns[topic] = conn
        return conn

    def copy(self, spec: CopySpec, topic: str, raw: bytes, log_time_ns: int) -> None:
        """Copy one raw message of a topic described by `spec` (from `copy_spec`)."""
        data = raw if spec.to_cdr is None else spec.to_cdr(raw)
        self.write_raw(topic, spec.msgtype, data, log_time_ns, msgdef=spec.msgdef,
                       digest=spec.digest, qos=spec.qos)

    def add_file(self, name: str, text: str) -> None:
        """Store a side file (e.g. metrics JSON) inside the bag directory; it appears
        together with the bag when the writer finishes."""
        if "/" in name or name in ("", ".", "..", "metadata.yaml"):
            raise BagError(f"bad side-file name {name!r}")
        self._files[name] = text

    def set_metadata(self, key: str, value: str) -> None:
        """A key/value pair stored in metadata.yaml's custom_data."""
        self._custom[str(key)] = str(value)

    # -- messages ---------------------------------------------------------------------
    def write_raw(self, topic: str, msgtype: str, data: bytes, log_time_ns: int, **topic_kw: Any
                  ) -> None:
        """Write an already serialized (CDR) message."""
        conn = self.add_topic(topic, msgtype, **topic_kw)
        try:
            self._w.write(conn, int(log_time_ns), data)
        except Exception as exc:
            raise BagError(f"{self.path}: cannot write {topic}: {_one_line(exc)}") from None
        self.counts[topic] += 1

    def write(self, topic: str, msgtype: str, msg: Any, log_time_ns: int) -> None:
        """Serialize a rosbags message object of type `msgtype` and write it."""
        conn = self.add_topic(topic, msgtype)
        try:
            data = self.typestore.serialize_cdr(msg, msgtype)
        except Exception as exc:
            raise BagError(
                f"{self.path}: cannot serialize {msgtype} for {topic}: {_one_line(exc)}"
            ) from None
        try:
            self._w.write(conn, int(log_time_ns), data)
        except Exception as exc:
            raise BagError(f"{self.path}: cannot write {topic}: {_one_line(exc)}") from None
        self.counts[topic] += 1

    def image_message(self, stamp_ns: int, frame_id: str, array: np.ndarray,
                      encoding: str | None = None) -> Any:
        """A rosbags sensor_msgs/Image for `array` (see `image_fields`)."""
        fields = image_fields(array, encoding)
        fields["data"] = np.frombuffer(fields["data"], dtype=np.uint8)
        return self.typestore.types[IMAGE_TYPE](
            header=make_header(stamp_ns, frame_id, self.typestore), **fields
        )

    def write_image(
        self,
        topic: str,
        stamp_ns: int,
        frame_id: str,
        array: np.ndarray,
        encoding: str | None = None,
        log_time_ns: int | None = None,
    ) -> None:
        """Write a sensor_msgs/Image; the bag time defaults to the header stamp."""
        msg = self.image_message(stamp_ns, frame_id, array, encoding)
        self.write(topic, IMAGE_TYPE, msg, stamp_ns if log_time_ns is None else log_time_ns)

    def write_camera_info(
        self,
        topic: str,
        stamp_ns: int,
        frame_id: str,
        K: Any,
        width: int,
        height: int,
        D: Any = None,
        distortion_model: str = "plumb_bob",
        R: Any = None,
        P: Any = None,
        log_time_ns: int | None = None,
    ) -> None:
        """Write a sensor_msgs/CameraInfo (pinhole: R = I and P = [K | 0] by default)."""
        k = np.asarray(K, dtype=np.float64).reshape(-1)
        if k.size != 9:
            raise BagError(f"camera matrix K must have 9 values, got {k.size}")
        d = np.zeros(5 if distortion_model == "plumb_bob" else 0) if D is None else D
        r = np.eye(3).reshape(-1) if R is None else np.asarray(R, dtype=np.float64).reshape(-1)
        if P is None:
            p = np.zeros((3, 4))
            p[:, :3] = k.reshape(3, 3)
            p = p.reshape(-1)
        else:
            p = np.asarray(P, dtype=np.float64).reshape(-1)
        if r.size != 9 or p.size != 12:
            raise BagError("CameraInfo needs R with 9 values and P with 12 values")
        ts = self.typestore
        roi = ts.types["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        msg = ts.types[CAMERA_INFO_TYPE](
            header=make_header(stamp_ns, frame_id, ts),
            height=int(height),
            width=int(width),
            distortion_model=distortion_model,
            d=np.asarray(d, dtype=np.float64).reshape(-1),
            k=k,
            r=r,
            p=p,
            binning_x=0,
            binning_y=0,
            roi=roi,
        )
        self.write(topic, CAMERA_INFO_TYPE, msg, stamp_ns if log_time_ns is None else log_time_ns)
