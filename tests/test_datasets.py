"""Tests of training.datasets: every layout, label formats, cropping, errors, sampling."""

from pathlib import Path

import cv2
import numpy as np
import pytest
from _training_data import frame, make_benchmark, make_sequences

from semarflow_core.errors import DatasetError
from semarflow_core.flow_io import write_kitti_png
from semarflow_core.labels import CAR, SKY
from training.datasets import build_dataset, read_labels
from training.train_stream import CounterSampler, TrainView

SIZE = (64, 128)


def _img(path: Path, h=70, w=150, value=None, sem=False):
    path.parent.mkdir(parents=True, exist_ok=True)
    if sem:
        arr = np.full((h, w), 26 if value is None else value, np.uint8)  # labelId 26 = car
    else:
        arr = np.random.default_rng(0).integers(0, 255, (h, w, 3)).astype(np.uint8)
        if value is not None:
            arr[:] = value
    cv2.imwrite(str(path), arr)
    return path


def test_sequences_and_benchmark_layouts(tmp_path):
    make_sequences(tmp_path / "seq", n_seq=2, n_frames=3)
    ds = build_dataset({"type": "sequences", "root": str(tmp_path / "seq")}, SIZE, "required")
    assert len(ds) == 4 and ds.has_semantics
    item = ds[0]
    assert item["img1"].shape == (3, 64, 128) and item["sem1"].shape == (64, 128)
    assert int(item["sem1"][0, 0]) == SKY and int(item["sem1"][36, 30]) == CAR
    make_benchmark(tmp_path / "bench", n_pairs=2)
    val = build_dataset({"type": "benchmark", "root": str(tmp_path / "bench")}, SIZE,
                        validation=True)
    v = val[1]
    assert v["flow"].shape == (64, 128, 2) and v["valid_noc"].all() and v["obj_map"].sum() > 0
    assert v["flow"][30, 25, 0] == pytest.approx(3.0)


def test_kitti_raw_list_and_labelids_resized_nearest(tmp_path):
    root, sem = tmp_path / "raw", tmp_path / "raw_sem"
    names = [f"drive/image_02/data/{i:010d}.png" for i in range(4)]
    for n in names:
        _img(root / n)
        _img(sem / n, sem=True)
    lst = tmp_path / "list.txt"
    lst.write_text(" ".join(names) + "\n\n")
    ds = build_dataset({"type": "kitti_raw", "root": str(root), "list_file": str(lst),
                        "semantic_root": str(sem), "label_format": "labelid"}, SIZE, "required")
    assert len(ds) == 2
    assert ds.pairs[1][0].endswith("0000000002.png") and ds.pairs[1][1].endswith("03.png")
    item = ds[0]
    assert item["img1"].shape == (3, 64, 128) and set(item["sem1"].unique().tolist()) == {CAR}
    lst.write_text(" ".join(names[:3]) + "\n")
    with pytest.raises(DatasetError, match="even number"):
        build_dataset({"type": "kitti_raw", "root": str(root), "list_file": str(lst)}, SIZE)
    (sem / names[2]).unlink()
    lst.write_text(" ".join(names) + "\n")
    with pytest.raises(DatasetError, match="semantic map missing"):
        build_dataset({"type": "kitti_raw", "root": str(root), "list_file": str(lst),
                       "semantic_root": str(sem)}, SIZE, "required")


def test_kitti_multiview_excludes_frames_9_to_12(tmp_path):
    root = tmp_path / "mv"
    for cam in ("image_2", "image_3"):
        for k in range(21):
            _img(root / "training" / cam / f"000000_{k:02d}.png", h=20, w=40)
    ds = build_dataset({"type": "kitti_multiview", "year": 2015, "root": str(root),
                        "splits": ["training"]}, SIZE, "optional")
    firsts = sorted({int(Path(p[0]).stem[-2:]) for p in ds.pairs})
    assert firsts == [0, 1, 2, 3, 4, 5, 6, 7, 13, 14, 15, 16, 17, 18, 19]
    assert len(ds) == 30 and not ds.has_semantics
    assert int(ds[0]["sem1"].max()) == 255  # no semantic maps: all ignore
    with pytest.raises(DatasetError, match="colored_0"):
        build_dataset({"type": "kitti_multiview", "year": 2012, "root": str(root),
                       "splits": ["training"]}, SIZE)


def test_kitti_flow_gt_and_cityscapes_crop(tmp_path):
    root = tmp_path / "k15"
    for i in range(2):
        _img(root / "image_2" / f"{i:06d}_10.png")
        _img(root / "image_2" / f"{i:06d}_11.png")
        flow = np.full((70, 150, 2), 1.5, np.float32)
        write_kitti_png(root / "flow_occ" / f"{i:06d}_10.png", flow)
    ds = build_dataset({"type": "kitti_flow", "root": str(root)}, SIZE, validation=True)
    it = ds[0]
    assert it["flow"].shape == (70, 150, 2) and it["valid_noc"] is None and it["obj_map"] is None
    cs = tmp_path / "cs" / "leftImg8bit_sequence" / "train" / "aachen"
    for f in range(19, 23):
        img = np.zeros((100, 200, 3), np.uint8)
        img[75:] = 255  # the ego-car bottom quarter
        p = cs / f"aachen_000000_{f:06d}_leftImg8bit.png"
        p.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(p), img)
    ds = build_dataset({"type": "cityscapes", "root": str(tmp_path / "cs")}, SIZE)
    assert len(ds) == 2  # (19, 21), (20, 22): every other frame
    assert ds.pairs[0][0].endswith("000019_leftImg8bit.png")
    assert ds.pairs[0][1].endswith("000021_leftImg8bit.png")
    assert int(ds[0]["img1"].max()) == 0  # bottom 25 % cropped before resizing


def test_synthetic_pairs_cache_and_seed_rules(tmp_path):
    ds = build_dataset({"type": "synthetic", "num_pairs": 2, "cache_dir": str(tmp_path / "c")},
                       SIZE)
    a = ds[1]
    from training.synth import GENERATOR_VERSION

    assert [p.name for p in (tmp_path / "c").iterdir()] == [GENERATOR_VERSION]
    assert a["img1"].shape == (3, 64, 128) and len(list(ds.cache_dir.iterdir())) == 1
    b = ds[1]  # from the cache
    assert all((a[k] == b[k]).all() for k in a)
    with pytest.raises(DatasetError, match="reserved"):
        build_dataset({"type": "synthetic", "num_pairs": 5, "seed_offset": 1_000_000}, SIZE)
    val = build_dataset({"type": "synthetic", "num_pairs": 1, "seed_offset": 1_000_000}, SIZE,
                        validation=True)
    assert val[0]["flow"].shape == (64, 128, 2) and val[0]["valid_occ"].dtype == bool


def test_missing_and_malformed_inputs(tmp_path):
    with pytest.raises(DatasetError, match=r"meta\.json"):
        build_dataset({"type": "sequences", "root": str(tmp_path / "none")}, SIZE)
    with pytest.raises(DatasetError, match="unknown dataset type"):
        build_dataset({"type": "kitty"}, SIZE)
    with pytest.raises(DatasetError, match="missing option"):
        build_dataset({"type": "kitti_raw"}, SIZE)
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    with pytest.raises(DatasetError, match=r"bad\.png"):
        read_labels(bad)
    rgb = _img(tmp_path / "rgb.png")
    with pytest.raises(DatasetError, match="channels"):
        read_labels(rgb)


def test_train_view_is_a_pure_function_of_the_counter(tmp_path):
    make_sequences(tmp_path / "seq", n_seq=1, n_frames=5)
    ds = build_dataset({"type": "sequences", "root": str(tmp_path / "seq")}, SIZE)
    view = TrainView(ds, seed=5)
    other = TrainView(ds, seed=5)
    for n in (0, 3, 9, 4, 0):
        x, y = view[n], other[n]
        assert all((x[k] == y[k]).all() for k in x)
    seen = {tuple(view[n]["img1"][0, 0, :4].tolist()) for n in range(4)}
    assert len(seen) >= 3  # an epoch visits different pairs
    s = CounterSampler(start_batch=3, batch=2, rank=1, world=2)
    it = iter(s)
    assert [next(it) for _ in range(4)] == [14, 15, 18, 19]
    frame_img, _ = frame(np.zeros((80, 150, 3), np.uint8), 0)
    assert frame_img.shape == (64, 128, 3)


def test_each_dataset_kind_lives_in_its_module_and_is_importable_from_datasets():
    """training.datasets keeps every public name (configs, tools and tests import them
    from there) and re-exports the very objects of the module each kind lives in."""
    import training.dataset_mixtures as mixtures
    import training.datasets as ds
    import training.flow_gt_datasets as flow_gt
    import training.pair_datasets as pairs
    import training.synthetic_dataset as synthetic

    homes = {pairs: ("PairDataset", "read_rgb", "read_labels", "to_item", "kitti_raw",
                     "kitti_multiview", "cityscapes", "sequences", "EXCLUDED_FRAMES"),
             synthetic: ("SyntheticPairs", "CAMERA_KEYS", "LIGHT_KEYS"),
             flow_gt: ("FlowGTDataset", "kitti_flow", "benchmark"),
             mixtures: ("ConcatPairs", "MixedPairs", "Unlabelled")}
    for module, names in homes.items():
        for name in names:
            assert getattr(ds, name) is getattr(module, name), name
            assert name in ds.__all__, name
    assert ds.TRAIN_BUILDERS["sequences"] is pairs.sequences
    assert ds.VAL_BUILDERS["benchmark"] is flow_gt.benchmark
    path = Path(ds.__file__).parent
    for module in ("datasets", "pair_datasets", "synthetic_dataset", "flow_gt_datasets",
                   "dataset_mixtures"):
        assert len((path / f"{module}.py").read_text().splitlines()) < 500, module
