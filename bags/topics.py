"""Camera, semantic and ground-truth topics of a bag: checks and error lines naming the fix.

Shared by `semarflow replay` and `semarflow bag2dataset` (docs/bags.md), so both accept
the same topics and say the same thing when one is missing: the camera may be a
sensor_msgs/Image or a sensor_msgs/CompressedImage (`.../image_raw/compressed`, JPEG or
PNG); semantic maps may be raw or PNG-compressed. Decoding goes through
`semarflow_core.compressed_image.to_rgb` / `to_labels`, as in the node.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from bags.errors import BagError
from semarflow_core.compressed_image import CAMERA_TYPES, COMPRESSED_TYPE, IMAGE_TYPE

SHORT_TYPE = {IMAGE_TYPE: "Image", COMPRESSED_TYPE: "CompressedImage"}


def image_topics(reader: Any) -> dict[str, str]:
    """topic -> type of every Image or CompressedImage topic of an open `BagReader`."""
    return {t: ty for t, ty in reader.topics.items() if ty in CAMERA_TYPES}


def listing(reader: Any) -> str:
    """'/a (Image), /a/compressed (CompressedImage)' or 'none'."""
    found = image_topics(reader)
    return ", ".join(f"{t} ({SHORT_TYPE[ty]})" for t, ty in found.items()) or "none"


def require_camera_topic(reader: Any, topic: str, option: str = "--image-topic") -> str:
    """Check the camera topic; returns its type. BagError lists the bag's image topics."""
    found = reader.topics
    if topic not in found:
        raise BagError(f"{reader.path}: image topic {topic} not in bag (image topics in this "
                       f"bag: {listing(reader)}; pick one with {option})")
    if found[topic] not in CAMERA_TYPES:
        raise BagError(f"{reader.path}: topic {topic} has type {found[topic]}, expected "
                       f"sensor_msgs/msg/Image or CompressedImage (image topics in this bag: "
                       f"{listing(reader)}; pick one with {option})")
    return found[topic]


def semantic_missing_line(reader: Any, topic: str, *, model_optional: bool) -> str:
    """The one line for a bag without the semantic topic (e.g. a KITTI-style bag)."""
    alternative = (", or use a --checkpoint of a model without semantic input (baseline or "
                   "ARFlow variant)" if model_optional else "")
    need = " and the model needs semantic maps" if model_optional else ""
    return (f"{reader.path}: semantic topic {topic} not in bag{need} (image topics in this "
            f"bag: {listing(reader)}); pass --semantic-topic T{alternative}")


def require_semantic_topic(reader: Any, topic: str, *, model_optional: bool = False) -> str:
    """Check the semantic topic; returns its type (Image or CompressedImage)."""
    found = reader.topics
    if topic not in found:
        raise BagError(semantic_missing_line(reader, topic, model_optional=model_optional))
    if found[topic] not in CAMERA_TYPES:
        raise BagError(f"{reader.path}: topic {topic} has type {found[topic]}, expected "
                       f"sensor_msgs/msg/Image (label map) or a PNG CompressedImage (image "
                       f"topics in this bag: {listing(reader)}; pick one with --semantic-topic)")
    return found[topic]


def require_gt_topic(reader: Any, topic: str, *, given: bool) -> bool:
    """Is the ground-truth flow topic in the bag? A topic the user named (`given`) must
    be there as a 32FC2 Image; the default one is optional."""
    found = reader.topics
    if topic not in found:
        if given:
            raise BagError(f"{reader.path}: --gt-topic {topic} not in bag (image topics in "
                           f"this bag: {listing(reader)})")
        return False
    if found[topic] != IMAGE_TYPE:
        if given:
            raise BagError(f"{reader.path}: --gt-topic {topic} has type {found[topic]}, "
                           "expected sensor_msgs/msg/Image (32FC2 flow)")
        return False
    return True


def check_lossless_semantic(reader: Any, topic: str) -> None:
    """A CompressedImage semantic topic must hold PNG: read its first message and raise
    BagError naming the fix when it is JPEG (lossy codecs corrupt label ids)."""
    from semarflow_core.compressed_image import compressed_to_labels
    from semarflow_core.errors import InputError

    if reader.topics.get(topic) != COMPRESSED_TYPE:
        return
    for m in reader.messages([topic], on_error="skip"):
        try:
            compressed_to_labels(m.msg)
        except InputError as exc:
            if "lossy" in str(exc):
                raise BagError(f"{reader.path}: topic {topic}: {exc}") from exc
        return


def skip_reason(kind: str, exc: BaseException, seen: Mapping[str, int] | None = None) -> str:
    """A summary key for a dropped message that says why, the same for every message with
    the same problem: `bad image: unsupported encoding 'yuv422'`, `bad semantic map:
    values outside the trainid range 0..18 - labelIds? pass --semantic-format labelid`.

    The details after the first `(`, `;` or `: ` are cut (pixel counts differ per
    message); numbers before them are kept, so the key states the facts (`data has 100
    bytes, expected step x height = 200`). Where `seen` (the summary so far) already
    holds `MAX_VARIANTS` keys that differ only in their numbers, the numbers become `N`,
    so messages of many sizes still fold into one line."""
    import re

    text = str(exc)
    for prefix in ("image: ", "semantic map: ", "flow: "):
        text = text.removeprefix(prefix)
    parts = text.split("'")
    head = []
    for i, part in enumerate(parts):  # cut at the first detail outside quotes
        if i % 2 == 0:
            cut = min((j for j in (part.find(" ("), part.find(";"), part.find(": "))
                       if j >= 0), default=-1)
            if cut >= 0:
                head.append(part[:cut])
                break
        head.append(part)
    reason = "'".join(head).strip()
    if "labelId map" in text:
        reason += " - labelIds? pass --semantic-format labelid"
    key = f"bad {kind}: {reason}"
    if seen:
        pattern = re.sub(r"\d+", "N", key)
        if pattern in seen:
            return pattern
        variants = [k for k in seen if k != key and re.sub(r"\d+", "N", k) == pattern]
        if key not in seen and len(variants) >= MAX_VARIANTS:
            return pattern
    return key


MAX_VARIANTS = 3
