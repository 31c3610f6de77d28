"""Cityscapes label conventions: the 19 training classes, labelId -> trainId, palette.

SemARFlow takes semantic maps in Cityscapes *trainId* space (19 classes, 255 = ignore).
Many segmenters publish the 34 Cityscapes *labelIds* instead; `labelid_to_trainid`
converts with the public table of cityscapesScripts. The class groups below are the
ones the method uses (semantic augmentation, motion boundaries, per-class metrics).
"""

from __future__ import annotations

import numpy as np

from semarflow_core.errors import InputError

NUM_CLASSES = 19
IGNORE = 255

TRAIN_CLASSES: tuple[str, ...] = (
    "road", "sidewalk", "building", "wall", "fence", "pole", "traffic light",
    "traffic sign", "vegetation", "terrain", "sky", "person", "rider", "car", "truck",
    "bus", "train", "motorcycle", "bicycle",
)

# Official Cityscapes colours of the 19 training classes (RGB).
PALETTE = np.array(
    [
        (128, 64, 128), (244, 35, 232), (70, 70, 70), (102, 102, 156), (190, 153, 153),
        (153, 153, 153), (250, 170, 30), (220, 220, 0), (107, 142, 35), (152, 251, 152),
        (70, 130, 180), (220, 20, 60), (255, 0, 0), (0, 0, 142), (0, 0, 70),
        (0, 60, 100), (0, 80, 100), (0, 0, 230), (119, 11, 32),
    ],
    dtype=np.uint8,
)
IGNORE_COLOR = np.array((0, 0, 0), dtype=np.uint8)

# labelId (0..33) -> trainId, from cityscapesScripts' labels.py; everything else ignored.
_LABELID_TO_TRAINID_PAIRS = {
    7: 0, 8: 1, 11: 2, 12: 3, 13: 4, 17: 5, 19: 6, 20: 7, 21: 8, 22: 9, 23: 10,
    24: 11, 25: 12, 26: 13, 27: 14, 28: 15, 31: 16, 32: 17, 33: 18,
}
NUM_LABEL_IDS = 34
LABELID_TO_TRAINID = np.full(256, IGNORE, dtype=np.uint8)
for _label_id, _train_id in _LABELID_TO_TRAINID_PAIRS.items():
    LABELID_TO_TRAINID[_label_id] = _train_id
LABELID_TO_TRAINID.setflags(write=False)

ROAD, SIDEWALK, BUILDING, WALL, FENCE, POLE, TRAFFIC_LIGHT, TRAFFIC_SIGN = range(8)
VEGETATION, TERRAIN, SKY, PERSON, RIDER, CAR, TRUCK, BUS, TRAIN = range(8, 17)
MOTORCYCLE, BICYCLE = 17, 18

VEHICLES: tuple[int, ...] = (CAR, TRUCK, BUS, TRAIN)
POLES: tuple[int, ...] = (POLE, TRAFFIC_LIGHT, TRAFFIC_SIGN)
PERSONS: tuple[int, ...] = (PERSON, RIDER)
TWO_WHEELERS: tuple[int, ...] = (MOTORCYCLE, BICYCLE)
# Classes whose pixels may move independently of the ego motion.
DYNAMIC: tuple[int, ...] = (PERSON, RIDER, CAR, TRUCK, BUS, TRAIN, MOTORCYCLE, BICYCLE)
# Default classes whose semantic edges gate motion boundaries (node parameter).
BOUNDARY_CLASSES: tuple[int, ...] = (*PERSONS, *VEHICLES, *TWO_WHEELERS, *POLES)

GROUPS: dict[str, tuple[int, ...]] = {
    "vehicles": VEHICLES,
    "poles": POLES,
    "persons": PERSONS,
    "two_wheelers": TWO_WHEELERS,
    "dynamic": DYNAMIC,
    "sky": (SKY,),
}


def trainid_by_name(name: str) -> int:
    """TrainId of a class given its Cityscapes name (e.g. 'traffic sign' or 'traffic_sign')."""
    key = name.strip().lower().replace("_", " ")
    try:
        return TRAIN_CLASSES.index(key)
    except ValueError:
        raise InputError(
            f"unknown Cityscapes class {name!r}; expected one of: {', '.join(TRAIN_CLASSES)}"
        ) from None


def resolve_classes(names_or_groups: list[str] | tuple[str, ...]) -> tuple[int, ...]:
    """Expand a list of class names, group names ('vehicles', 'poles', ...) or ids to trainIds."""
    ids: list[int] = []
    for item in names_or_groups:
        token = str(item).strip().lower()
        if token in GROUPS:
            ids.extend(GROUPS[token])
        elif token.isdigit() and int(token) < NUM_CLASSES:
            ids.append(int(token))
        else:
            ids.append(trainid_by_name(token))
    return tuple(sorted(set(ids)))


def labelid_to_trainid(label_ids: np.ndarray) -> np.ndarray:
    """Map a Cityscapes labelId map (any integer dtype) to a uint8 trainId map."""
    arr = np.asarray(label_ids)
    if not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"label map must have an integer dtype, got {arr.dtype}")
    if arr.size and (arr.min() < 0 or arr.max() > 255):
        raise InputError("labelId map has values outside 0..255")
    return LABELID_TO_TRAINID[arr.astype(np.intp, copy=False)]


# the label formats a semantic map may come in (every option list imports this one)
LABEL_FORMATS = ("trainid", "labelid")
LABEL_MAX = {"trainid": NUM_CLASSES - 1, "labelid": NUM_LABEL_IDS - 1}


def validate_label_map(labels: np.ndarray, label_format: str = "trainid", *,
                       source: str = "label map", hint: str = "the labelid label format",
                       single_channel: bool = True) -> np.ndarray:
    """The one check of a semantic label map, wherever one comes in (infer, eval, replay,
    bag2dataset, the node, training): a single-channel (H x W) integer map of Cityscapes
    trainIds 0..18 (`label_format` "trainid") or labelIds 0..33 ("labelid"), 255 = ignore.

    Returns the map as uint8 trainIds (labelIds converted). Raises `InputError` naming
    `source`; a trainId map whose values fit labelIds (a labelId map given as trainIds
    would train road as traffic light) says so and names `hint`, the option to pass.
    `single_channel=False` checks the values of an array of any shape.
    """
    if label_format not in LABEL_MAX:
        raise InputError(f"{source}: unknown label format {label_format!r} "
                         f"(expected {' or '.join(LABEL_FORMATS)})")
    arr = np.asarray(labels)
    if single_channel and arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[..., 0]
    if single_channel and arr.ndim != 2:
        shape = "x".join(str(n) for n in arr.shape)
        raise InputError(f"{source}: a label map must be single-channel (H x W), got shape "
                         f"{shape} (an RGB or colour-coded image?)")
    if not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"{source}: label map must have an integer dtype, got {arr.dtype}")
    top = LABEL_MAX[label_format]
    if arr.size:
        bad = ((arr > top) & (arr != IGNORE)) | (arr < 0)
        if bad.any():
            values = np.unique(arr[bad])[:5].tolist()
            msg = (f"{source}: values outside the {label_format} range 0..{top} (or {IGNORE}): "
                   f"{values} at {int(bad.sum())} pixels")
            if label_format == "trainid" and int(arr.min()) >= 0 and (
                    int(arr[arr != IGNORE].max(initial=0)) < NUM_LABEL_IDS):
                msg += f"; it looks like a Cityscapes labelId map: use {hint}"
            raise InputError(msg)
    if label_format == "labelid":
        return LABELID_TO_TRAINID[arr.astype(np.intp, copy=False)]
    return arr.astype(np.uint8, copy=False)


def check_trainids(train_ids: np.ndarray) -> np.ndarray:
    """Validate a trainId map (values 0..18 or 255) and return it as uint8
    (`validate_label_map` with the trainid format)."""
    return validate_label_map(train_ids, "trainid", source="trainId map", single_channel=False)


def colorize(train_ids: np.ndarray) -> np.ndarray:
    """Colour a trainId map with the Cityscapes palette (ignore = black); H x W x 3 uint8."""
    lut = np.zeros((256, 3), dtype=np.uint8)
    lut[:NUM_CLASSES] = PALETTE
    lut[IGNORE] = IGNORE_COLOR
    arr = np.asarray(train_ids)
    return lut[np.clip(arr, 0, 255).astype(np.intp)]
