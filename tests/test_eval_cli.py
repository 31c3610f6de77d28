"""`semarflow eval` on KITTI-format files: numbers, JSON keys, exit codes and messages."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from semarflow_core import flow_io
from semarflow_ros.cli import main

SEMARFLOW = [sys.executable, "-m", "semarflow_ros.cli"]


@pytest.fixture()
def kitti_dir(tmp_path):
    """A 2-pair KITTI-style set: gt (flow_occ), flow_noc, obj_map, semantic and predictions."""
    rng = np.random.default_rng(0)
    for sub in ("gt", "noc", "obj", "sem", "pred"):
        (tmp_path / sub).mkdir()
    for i in range(2):
        name = f"{i:06d}_10.png"
        gt = (rng.integers(-640, 640, size=(6, 8, 2)) / 64).astype(np.float32)
        valid = np.ones((6, 8), bool)
        valid[0] = False
        noc = valid.copy()
        noc[1] = False
        pred = gt.copy()
        pred[2:4, :4] += 20.0  # 8 outliers
        flow_io.write_kitti_png(tmp_path / "gt" / name, gt, valid)
        flow_io.write_kitti_png(tmp_path / "noc" / name, gt, noc)
        flow_io.write_kitti_png(tmp_path / "pred" / name, pred)
        obj = np.zeros((6, 8), np.uint8)
        obj[2:4, :4] = 1
        cv2.imwrite(str(tmp_path / "obj" / name), obj)
        sem = np.zeros((6, 8), np.uint8)
        sem[2:4, :4] = 13
        cv2.imwrite(str(tmp_path / "sem" / name), sem)
    return tmp_path


def test_eval_directory_json(kitti_dir, capsys):
    d = kitti_dir
    code = main(["eval", str(d / "pred"), str(d / "gt"), "--noc", str(d / "noc"), "--obj-map",
                 str(d / "obj"), "--semantic", str(d / "sem"), "--json",
                 "--error-image", str(d / "err")])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert res["pairs"] == 2
    assert res["Fl_all"] == pytest.approx(100 * 8 / 40)
    assert res["EPE_all"] == pytest.approx(8 * 20 * np.sqrt(2) / 40, rel=1e-5)
    assert res["Fl_noc"] == pytest.approx(100 * 8 / 32)
    assert res["Fl_occ"] == 0.0
    assert res["Fl_fg"] == 100.0 and res["Fl_bg"] == 0.0
    assert res["per_class"]["car"]["Fl"] == 100.0
    assert res["per_class"]["car"]["share"] == pytest.approx(20.0)
    assert sorted(p.name for p in (d / "err").iterdir()) == ["000000_10.png", "000001_10.png"]


def test_eval_single_file_table(kitti_dir, capsys):
    d = kitti_dir
    assert main(["eval", str(d / "pred" / "000000_10.png"), str(d / "gt" / "000000_10.png")]) == 0
    out = capsys.readouterr().out
    assert "all" in out and "20.00" in out
    # the table by |gt|: the 8 outliers (+20 px on both components) lie in the pairs' 0-5
    # and 5-10 px bands (random gt up to 14 px), so those rows show outliers and EPE
    rows = [line.split() for line in out.splitlines() if line.split()[:1] in (["0-5"], ["5-10"])]
    assert rows and sum(float(r[3]) for r in rows) > 0 and all(float(r[2]) > 0 for r in rows)


@pytest.mark.parametrize("case", ["missing", "size", "corrupt", "no_pred"])
def test_eval_bad_input_exits_2_with_one_line(kitti_dir, case):
    d = kitti_dir
    pred, gt = d / "pred", d / "gt"
    if case == "missing":
        gt = d / "nope"
    elif case == "size":
        flow_io.write_kitti_png(pred / "000001_10.png", np.zeros((5, 8, 2), np.float32))
    elif case == "corrupt":
        (pred / "000001_10.png").write_bytes(b"\x89PNG garbage")
    elif case == "no_pred":
        (pred / "000001_10.png").unlink()
    proc = subprocess.run([*SEMARFLOW, "eval", str(pred), str(gt)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    expected = {"missing": "nope", "size": "000001_10.png", "corrupt": "000001_10.png",
                "no_pred": "000001_10.png"}[case]
    assert expected in lines[0]
