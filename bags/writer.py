"""Write rosbag2 bags (MCAP or sqlite3) with `rosbags`, atomically.

`BagWriter(path, storage="mcap")` is a context manager that writes into a temporary
directory next to `path` and renames it to `path` only when the block succeeds, so a
failed run never leaves a bag behind: `write(topic, msgtype, msg, log_time_ns)`,
`write_raw(...)`, `copy(...)` (a `bags.reader.CopySpec`), `write_image(...)` (fields from
`semarflow_core.image_msg`), `write_camera_info(...)`. `write_sequence_bag` writes a camera
sequence with ground truth in the topics of the sample bags. `check_bag_output` is the
guard every command runs before it writes a bag (docs/data_safety.md).

Every failure is a `BagError` with one line naming the file (and topic).
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from bags.errors import BAG_IO_ERRORS, BagError, one_line
from bags.reader import CopySpec
from bags.typesys import CAMERA_INFO_TYPE, IMAGE_TYPE, jazzy_typestore, make_header
from semarflow_core import image_msg
from semarflow_core.errors import InputError
from semarflow_core.fileutil import (
    check_outputs,
    check_replaceable,
    exclusive_output,
    replace_dir,
    report_kept,
)

STORAGES = ("mcap", "sqlite3")
ROSBAG2_VERSION = 8  # the version Jazzy's rosbag2 writes
SEQUENCE_TOPICS = {"image": "/camera/image_raw", "semantic": "/camera/semantic",
                   "camera_info": "/camera/camera_info", "gt_flow": "/ground_truth/flow"}


def _storage_plugin(storage: str) -> Any:
    from rosbags.rosbag2 import StoragePlugin

    if storage not in STORAGES:
        raise BagError(f"unknown bag storage {storage!r} (choose from {', '.join(STORAGES)})")
    return StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3


def is_semarflow_bag(path: Path) -> bool:
    """Is `path` a rosbag2 directory written by this project (replay, synth --bag)?

    Only such a bag is replaced by `--force`: its metadata.yaml carries our custom data
    (`semarflow.*` keys, or a `generator` of the synthetic scenes)."""
    import yaml

    if not path.is_dir() or path.is_symlink():
        return False
    try:
        meta = yaml.safe_load((path / "metadata.yaml").read_text())
        custom = meta["rosbag2_bagfile_information"].get("custom_data") or {}
    except (OSError, yaml.YAMLError, TypeError, KeyError, AttributeError):
        return False
    if not isinstance(custom, dict):
        return False
    return any(str(k).startswith("semarflow.") for k in custom) or str(
        custom.get("generator", "")).startswith("semarflow-")


def bag_file_names(path: Path) -> list[str]:
    """The names a rosbag2 bag in `path` consists of: metadata.yaml and its storage files
    (`--force` replaces these and keeps everything else in the folder)."""
    import yaml

    try:
        meta = yaml.safe_load((path / "metadata.yaml").read_text())
        files = meta["rosbag2_bagfile_information"].get("relative_file_paths") or []
    except (OSError, yaml.YAMLError, TypeError, KeyError, AttributeError):
        files = []
    names = [Path(str(f)).name for f in files if isinstance(f, str)]
    return ["metadata.yaml", *names]


def check_bag_output(inputs: list[Path], out_bag: Path, overwrite: bool) -> None:
    """Refuse an output bag that would destroy an input or a folder that is not ours."""
    check_outputs(inputs, [out_bag], kind="dir", error=BagError)
    check_replaceable(out_bag, overwrite, is_semarflow_bag, "a bag written by semarflow",
                      error=BagError)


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
        except BAG_IO_ERRORS as exc:
            self._cleanup()
            raise BagError(f"{self.path}: cannot create bag: {one_line(exc)}") from exc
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
            if self.path.exists() or self.path.is_symlink():
                if not self.overwrite:
                    raise BagError(f"{self.path}: output exists already (remove it or pass "
                                   "--force)")
                if self.path.is_symlink() or not self.path.is_dir():
                    self.path.unlink()
            own = [*bag_file_names(self.path), *self._files]
            report_kept(self.path, replace_dir(self.path, self._tmpdir / self.path.name, own))
        except BagError:
            self._cleanup()
            raise
        except BAG_IO_ERRORS as exc:
            self._cleanup()
            raise BagError(f"{self.path}: cannot finish bag: {one_line(exc)}") from exc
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
        except BAG_IO_ERRORS as exc:
            raise BagError(f"{self.path}: cannot add topic {topic}: {one_line(exc)}") from exc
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
        except BAG_IO_ERRORS as exc:
            raise BagError(f"{self.path}: cannot write {topic}: {one_line(exc)}") from exc
        self.counts[topic] += 1

    def write(self, topic: str, msgtype: str, msg: Any, log_time_ns: int) -> None:
        """Serialize a rosbags message object of type `msgtype` and write it."""
        conn = self.add_topic(topic, msgtype)
        try:
            data = self.typestore.serialize_cdr(msg, msgtype)
        except BAG_IO_ERRORS as exc:
            raise BagError(
                f"{self.path}: cannot serialize {msgtype} for {topic}: {one_line(exc)}"
            ) from exc
        try:
            self._w.write(conn, int(log_time_ns), data)
        except BAG_IO_ERRORS as exc:
            raise BagError(f"{self.path}: cannot write {topic}: {one_line(exc)}") from exc
        self.counts[topic] += 1

    def image_message(self, stamp_ns: int, frame_id: str, array: np.ndarray,
                      encoding: str | None = None) -> Any:
        """A rosbags sensor_msgs/Image for `array` (`semarflow_core.image_msg.to_fields`)."""
        try:
            fields = image_msg.to_fields(array, encoding)
        except InputError as exc:
            raise BagError(f"{self.path}: {exc}") from exc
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


def write_sequence_bag(
    path: str | Path,
    frames: Iterable[Mapping[str, Any]],
    camera_matrix: Any,
    *,
    metadata: Mapping[str, str] | None = None,
    overwrite: bool = False,
    frame_id: str = "camera",
    on_frame: Callable[[int], None] | None = None,
) -> dict[str, int]:
    """Write a camera sequence with ground truth into a rosbag2 MCAP bag at `path`.

    Each frame maps `stamp_ns`, `image` (H x W x 3 uint8 RGB), `semantic` (H x W uint8
    trainIds) and, from the second frame on, optionally `flow` (H x W x 2, previous ->
    current) with `valid_occ` (H x W bool; flow is written NaN where it is False). Topics
    (SEQUENCE_TOPICS): /camera/image_raw (rgb8), /camera/semantic (mono8),
    /camera/camera_info (pinhole `camera_matrix`), /ground_truth/flow (32FC2). `metadata`
    goes into custom_data; `overwrite` replaces only a bag written by semarflow
    (`check_bag_output`); `on_frame(k)` is called after frame k. Returns the message
    count per topic.
    """
    path = Path(path)
    check_bag_output([], path, overwrite)
    t = SEQUENCE_TOPICS
    with exclusive_output(path), BagWriter(path, "mcap", overwrite=overwrite) as bag:
        for key, value in (metadata or {}).items():
            bag.set_metadata(key, value)
        for k, item in enumerate(frames):
            stamp, image = item["stamp_ns"], item["image"]
            h, w = image.shape[:2]
            bag.write_image(t["image"], stamp, frame_id, image, "rgb8")
            bag.write_camera_info(t["camera_info"], stamp, frame_id, camera_matrix, w, h)
            bag.write_image(t["semantic"], stamp, frame_id, item["semantic"], "mono8")
            if item.get("flow") is not None:
                flow = np.asarray(item["flow"], np.float32)
                if item.get("valid_occ") is not None:
                    flow = np.where(item["valid_occ"][..., None], flow, np.float32(np.nan))
                bag.write_image(t["gt_flow"], stamp, frame_id, flow, "32FC2")
            if on_frame is not None:
                on_frame(k)
        counts = dict(bag.counts)
    return counts
