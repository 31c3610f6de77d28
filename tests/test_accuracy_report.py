"""`semarflow eval-synth`: benchmark runs, merged tables (--from-json), per class, paired
intervals, one-line errors; and the old script name that forwards to it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "accuracy_synth_val.py"
COLS = ("EPE_all", "EPE_noc", "EPE_occ", "Fl_all", "Fl_fg", "Fl_bg")


def _row(epe: list[float], per_class: dict[str, tuple[float, float, float]]) -> dict:
    row = {c: float(sum(epe) / len(epe)) for c in COLS}
    row["seconds_per_pair"] = 0.01
    row["per_pair"] = {f"{i:06d}": {"EPE_all": e, "Fl_all": 10 * e, "Fl_fg": None}
                       for i, e in enumerate(epe)}
    row["per_class"] = {c: {"EPE": e, "Fl": f, "share": s} for c, (e, f, s) in per_class.items()}
    row["by_magnitude"] = {"0-5": {"EPE": epe[0], "Fl": 1.0, "scale": 0.9, "share": 70.0},
                           "20-40": {"EPE": epe[-1], "Fl": 50.0, "scale": 1.05, "share": 30.0}}
    return row


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "semarflow_ros.cli", "eval-synth", *args],
                          capture_output=True, text=True, cwd=REPO)


def test_merged_reports_tables_and_paired_difference(tmp_path: Path) -> None:
    a = tmp_path / "a.json"
    b = tmp_path / "b.json"
    a.write_text(json.dumps({"results": {"A": _row([1.0, 2.0, 3.0, 4.0],
                                                   {"car": (5.0, 50.0, 10.0),
                                                    "road": (1.0, 5.0, 60.0)})}}))
    b.write_text(json.dumps({"results": {"B": _row([3.0, 4.0, 5.0, 6.0],
                                                   {"car": (7.0, 70.0, 10.0)})}}))
    proc = _run("--from-json", str(a), str(b), "--per-class", "--compare", "A:B",
                "--by-magnitude")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    # by magnitude: bands in order of size, EPE / Fl / scale per method
    assert out.index("| 0-5 | 70.0 | 1.00 / 1.0 / 0.900 | 3.00 / 1.0 / 0.900 |") < out.index(
        "| 20-40 | 30.0 | 4.00 / 50.0 / 1.050 | 6.00 / 50.0 / 1.050 |")
    assert "| A | 2.500 |" in out and "| B | 4.500 |" in out
    # classes ordered by share; a class a method lacks is "-"
    assert out.index("| road | 60.00 | 1.00 | - |") < out.index("| car | 10.00 | 5.00 | 7.00 |")
    # a constant difference of -2 px has a zero-width interval; Fl_fg (None) is left out
    assert "A - B: EPE_all -2.00 [-2.00, -2.00]; Fl_all -20.00 [-20.00, -20.00] (mean" in out


def test_bad_reports_and_compare_names_are_clear_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    proc = _run("--from-json", str(bad))
    assert proc.returncode == 2 and "not an accuracy report" in proc.stderr
    assert proc.stderr.startswith("semarflow eval-synth: error:")
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"results": {"A": _row([1.0], {})}}))
    proc = _run("--from-json", str(good), "--compare", "A:Z")
    assert proc.returncode == 2 and "want 'A:B'" in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = _run()
    assert proc.returncode == 2 and "BENCH_DIR" in proc.stderr
    for size, why in (("384x1248", "multiples of 64"), ("256by832", "want HxW")):
        proc = _run(str(tmp_path), "--input-sizes", f"256x832,{size}")
        assert proc.returncode == 2 and why in proc.stderr and "Traceback" not in proc.stderr
    for flag, value in (("--semantics", "true,wrong"), ("--methods", "zero,raft"),
                        ("--refine", "dis,sharp")):
        proc = _run(str(tmp_path), flag, value)
        assert proc.returncode == 2 and value.split(",")[1] in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1


def _expected_epe(bench: Path, ckpt: Path | None, semantics: str) -> dict[str, float]:
    """EPE-all per pair computed here, independently of the script: zero flow (ckpt None)
    or the model given the pair's own maps, the next pair's ("shuffled") or all-ignore."""
    import cv2
    import numpy as np
    import torch

    from semarflow_core import flow_io, metrics
    from semarflow_core.dataset_layout import FlowBenchmarkLayout
    from semarflow_core.estimator import FlowEstimator

    torch.set_num_threads(1)
    layout = FlowBenchmarkLayout(bench)
    ids = layout.pair_ids()
    est = (FlowEstimator(ckpt, device="cpu", precision="fp32", input_size=(64, 128),
                         engine="torch") if ckpt else None)
    out = {}
    for n, pid in enumerate(ids):
        img1, img2 = (cv2.imread(str(layout.image_path(pid, k)))[..., ::-1].copy()
                      for k in (10, 11))
        source = ids[(n + 1) % len(ids)] if semantics == "shuffled" else pid
        labels = [cv2.imread(str(layout.semantic_path(source, k)), cv2.IMREAD_UNCHANGED)
                  for k in (10, 11)]
        if semantics == "blank":
            labels = [np.full_like(lab, 255) for lab in labels]
        gt, valid = flow_io.read_flow(layout.flow_occ_path(pid))
        pred = (est.estimate(img1, img2, *labels).forward if est
                else np.zeros_like(gt))
        out[pid] = metrics.evaluate_pair(pred, gt, valid)["EPE_all"]
    return out


def test_benchmark_run_with_semantic_input_ablation(tmp_path: Path) -> None:
    """A real (tiny) benchmark: rows per method and semantic mode, per-pair numbers kept;
    each row's per-pair EPE equals the one computed here with the maps that mode means
    (own, the next pair's, all ignore), and the semantic model's flow depends on them."""
    import pytest
    from node_helpers import make_checkpoint

    from semarflow_ros.cli import main

    bench = tmp_path / "bench"
    assert main(["synth", str(bench), "--pairs", "2", "--size", "64x128", "--no-progress"]) == 0
    ckpt = make_checkpoint(tmp_path / "final.pt", "final")
    out = tmp_path / "report.json"
    proc = _run(str(bench), "--methods", "zero,model", "--checkpoint", f"m={ckpt}",
                "--precisions", "fp32", "--input-sizes", "64x128",
                "--semantics", "true,shuffled,blank", "--threads", "1", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(out.read_text())["results"]
    names = {"true": "m @64x128 fp32", "shuffled": "m @64x128 fp32 sem=shuffled",
             "blank": "m @64x128 fp32 sem=blank"}
    assert set(rows) == {"zero flow", *names.values()}
    zero = {pid: r["EPE_all"] for pid, r in rows["zero flow"]["per_pair"].items()}
    assert zero == pytest.approx(_expected_epe(bench, None, "true"), abs=1e-6)
    for mode, name in names.items():
        got = {pid: r["EPE_all"] for pid, r in rows[name]["per_pair"].items()}
        assert got == pytest.approx(_expected_epe(bench, ckpt, mode), rel=1e-4), mode
        assert rows[name]["EPE_all"] == pytest.approx(sum(got.values()) / len(got), rel=1e-6)
    true, shuffled, blank = (rows[names[m]]["EPE_all"] for m in ("true", "shuffled", "blank"))
    assert abs(true - shuffled) > 1e-4 and abs(true - blank) > 1e-4
    assert _run(str(bench), "--semantics", "wrong").returncode == 2
    # a --compare naming no method of the run fails before anything is evaluated
    late = tmp_path / "late.json"
    proc = _run(str(bench), "--methods", "zero", "--compare", "zero flow:m shuffled",
                "--out", str(late))
    assert proc.returncode == 2 and "want 'A:B'" in proc.stderr and "zero flow" in proc.stderr
    assert "EPE_all" not in proc.stdout and not late.exists()


def _kitti2012_like(root: Path) -> None:
    """Two pairs in KITTI 2012's layout: grey image_0 frames, colour for one pair only,
    flow_noc for both and flow_occ for one (as in the real training set's sample)."""
    import cv2
    import numpy as np

    from semarflow_core.flow_io import write_kitti_png

    rng = np.random.default_rng(0)
    for pid, with_occ in (("000001", True), ("000002", False)):
        tex = cv2.resize(rng.integers(0, 256, (20, 40), dtype=np.uint8), (168, 64))
        for k, shift in ((10, 0), (11, 2)):
            (root / "image_0").mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(root / "image_0" / f"{pid}_{k}.png"), tex[:, shift:shift + 160])
        flow = np.zeros((64, 160, 2), np.float32)
        flow[..., 0] = -2.0
        write_kitti_png(root / "flow_noc" / f"{pid}_10.png", flow)
        if with_occ:
            write_kitti_png(root / "flow_occ" / f"{pid}_10.png", flow)
    (root / "colored_0").mkdir()
    cv2.imwrite(str(root / "colored_0" / "000001_10.png"), np.zeros((64, 160, 3), np.uint8))


def test_kitti_folder_with_grey_frames_and_noc_only_pairs(tmp_path: Path) -> None:
    _kitti2012_like(tmp_path / "kitti")
    out = tmp_path / "r.json"
    proc = _run(str(tmp_path / "kitti"), "--kitti", "--methods", "zero,dis_medium",
                "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(out.read_text())
    # colored_0 lacks frames, so the grey camera is chosen; both pairs are scored
    assert report["camera"] == "image_0" and report["pairs"] == 2
    zero = report["results"]["zero flow"]
    assert abs(zero["EPE_all"] - 2.0) < 0.01 and zero["Fl_noc"] == 0.0
    assert report["results"]["OpenCV DIS (medium)"]["EPE_all"] < 1.0  # real motion found


def test_a_folder_that_is_not_a_benchmark_is_a_clear_error(tmp_path: Path) -> None:
    (tmp_path / "training" / "flow_occ").mkdir(parents=True)
    proc = _run(str(tmp_path), "--kitti", "--methods", "zero")
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    assert "flow_occ" in proc.stderr and f"did you mean {tmp_path / 'training'}" in proc.stderr
    proc = _run(str(tmp_path / "training"), "--methods", "zero")  # empty: no pairs
    assert proc.returncode != 0 and "Traceback" not in proc.stderr and "error:" in proc.stderr
    fast = subprocess.run([sys.executable, str(SCRIPT.with_name("accuracy_fast_paths.py")),
                           str(tmp_path), "--kitti", "--paths", "torch fp32"],
                          capture_output=True, text=True, cwd=REPO)
    assert fast.returncode != 0 and "Traceback" not in fast.stderr
    assert f"did you mean {tmp_path / 'training'}" in fast.stderr


def test_old_script_name_runs_the_command(tmp_path: Path) -> None:
    """benchmarks/accuracy_synth_val.py forwards to `semarflow eval-synth` (same tables)."""
    report = tmp_path / "r.json"
    report.write_text(json.dumps({"results": {"A": _row([1.0, 3.0], {})}}))
    old = subprocess.run([sys.executable, str(SCRIPT), "--from-json", str(report)],
                         capture_output=True, text=True, cwd=REPO)
    new = _run("--from-json", str(report))
    assert old.returncode == 0 and new.returncode == 0, old.stderr
    assert "| A | 2.000 |" in old.stdout and old.stdout == new.stdout


def test_report_output_never_replaces_an_input_or_an_existing_file(tmp_path: Path) -> None:
    """--out is checked before anything runs: not inside the benchmark, not over another
    file unless --force, and with --force only that file is replaced."""
    _kitti2012_like(tmp_path / "kitti")
    inside = tmp_path / "kitti" / "report.json"
    proc = _run(str(tmp_path / "kitti"), "--kitti", "--methods", "zero", "--out", str(inside))
    assert proc.returncode == 2 and "inside the input" in proc.stderr and not inside.exists()
    out = tmp_path / "r.json"
    out.write_text("someone's notes")
    proc = _run(str(tmp_path / "kitti"), "--kitti", "--methods", "zero", "--out", str(out))
    assert proc.returncode == 2 and "exists already" in proc.stderr
    assert out.read_text() == "someone's notes" and "EPE_all" not in proc.stdout
    proc = _run(str(tmp_path / "kitti"), "--kitti", "--methods", "zero", "--out", str(out),
                "--force")
    assert proc.returncode == 0, proc.stderr
    assert "zero flow" in json.loads(out.read_text())["results"]
