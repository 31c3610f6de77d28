"""benchmarks/figure_training_curve.py: chained runs on one axis, the census stretch, the fit."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "benchmarks" / "figure_training_curve.py"


def _run_dir(path: Path, iters: int, stage1: int, val: dict[int, float]) -> Path:
    path.mkdir()
    cfg = {"optim": {"iters": iters}, "loss": {"stage1": stage1},
           "data": {"size": [64, 128], "val": [{"type": "synthetic"}]}}
    (path / "config.yaml").write_text(yaml.safe_dump(cfg))
    lines = []
    for it in range(10, iters + 1, 10):
        lines.append({"iteration": it, "loss/total": 1.0, "stage": int(it >= stage1),
                      "time/iteration": 2.0})
        if it in val:
            lines.append({"iteration": it, "validation": {"v/EPE_all": val[it],
                                                          "v/Fl_all": 50.0}})
    (path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    return path


def law(n: float) -> float:
    return 2.0 + 30.0 * n ** -0.5


def test_chain_census_stretch_and_power_law_fit(tmp_path: Path) -> None:
    # run a: census from 100 of 200, run b: back to L1+SSIM until 100 (the stretch restarts
    # at 200 + 100 = 300), run c: census throughout
    a = _run_dir(tmp_path / "a", 200, 100, {100: 14.0, 200: 13.0})
    b = _run_dir(tmp_path / "b", 300, 100, {100: 14.0, 200: law(100), 300: law(200)})
    c = _run_dir(tmp_path / "c", 400, 0, {k: law(200 + k) for k in (100, 200, 300, 400)})
    out, rep = tmp_path / "curve.png", tmp_path / "curve.json"
    proc = subprocess.run([sys.executable, str(SCRIPT), str(a), str(b), str(c), "--out",
                           str(out), "--json", str(rep)], capture_output=True, text=True,
                          cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = json.loads(rep.read_text())
    assert report["census_start"] == 300
    fit = report["fit"]
    assert [p[0] for p in fit["points"]] == [100, 200, 300, 400, 500, 600]
    pf = fit["power_fit"]
    assert abs(pf["e_inf"] - 2.0) < 0.05 and abs(pf["c"] - 0.5) < 0.01
    assert abs(fit["projection"]["20000"]["power_fit"] - law(20000)) < 0.05
    assert fit["log_fit"]["epe_per_doubling"] < 0
    assert report["median_s_per_iteration"] == 2.0


def test_not_a_run_directory_is_a_clear_error(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path), "--out",
                           str(tmp_path / "x.png")], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 2 and "not a `semarflow train` run directory" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "x.png").exists()
