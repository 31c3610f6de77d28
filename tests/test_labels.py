import numpy as np
import pytest

from semarflow_core import labels
from semarflow_core.errors import InputError


def test_nineteen_classes_with_ids_in_cityscapes_order():
    assert labels.NUM_CLASSES == 19 == len(labels.TRAIN_CLASSES) == len(labels.PALETTE)
    assert labels.TRAIN_CLASSES[0] == "road"
    assert labels.TRAIN_CLASSES[10] == "sky"
    assert labels.TRAIN_CLASSES[13] == "car"
    assert labels.TRAIN_CLASSES[18] == "bicycle"
    assert labels.trainid_by_name("traffic_sign") == 7
    assert labels.VEHICLES == (13, 14, 15, 16)
    assert labels.POLES == (5, 6, 7)
    assert labels.SKY == 10


def test_labelid_table_matches_cityscapes_scripts():
    table = labels.LABELID_TO_TRAINID
    assert table.shape == (256,)
    valid = {i: int(table[i]) for i in range(34) if table[i] != 255}
    assert valid == {7: 0, 8: 1, 11: 2, 12: 3, 13: 4, 17: 5, 19: 6, 20: 7, 21: 8, 22: 9,
                     23: 10, 24: 11, 25: 12, 26: 13, 27: 14, 28: 15, 31: 16, 32: 17, 33: 18}
    assert sorted(valid.values()) == list(range(19))
    # ego vehicle, rectification border, out of roi, static, dynamic, ground, parking, ...
    for ignored in (0, 1, 2, 3, 4, 5, 6, 9, 10, 14, 15, 16, 18, 29, 30):
        assert table[ignored] == 255
    converted = labels.labelid_to_trainid(np.array([[7, 26], [0, 33]], np.uint8))
    np.testing.assert_array_equal(converted, [[0, 13], [255, 18]])
    assert converted.dtype == np.uint8


def test_check_trainids_rejects_labelid_like_values():
    labels.check_trainids(np.array([0, 18, 255], np.uint8))
    with pytest.raises(InputError, match="labelId"):
        labels.check_trainids(np.array([0, 26], np.uint8))


def test_colorize_uses_palette_and_black_for_ignore():
    img = labels.colorize(np.array([[0, 13, 255]], np.uint8))
    np.testing.assert_array_equal(img[0, 0], (128, 64, 128))
    np.testing.assert_array_equal(img[0, 1], (0, 0, 142))
    np.testing.assert_array_equal(img[0, 2], (0, 0, 0))


def test_resolve_classes_expands_groups():
    assert labels.resolve_classes(["vehicles", "pole"]) == (5, 13, 14, 15, 16)
    with pytest.raises(InputError):
        labels.resolve_classes(["spaceship"])
