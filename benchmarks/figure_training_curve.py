"""Training curves of a chain of runs (each started from the previous one with `model.init`)
and a projection of the validation EPE from them.

    python benchmarks/figure_training_curve.py RUN [RUN ...] --out docs/training_curve.png \
        [--json runs/curve.json] [--dis]

Reads every run's config.yaml and metrics.jsonl; iterations are counted across the chain.
The projection fits EPE(n) = e_inf + b * n^(-c) to the validation points taken after the
switch to the census loss (n = iterations since that switch; the L1+SSIM stage is left
out: its curve is flat and follows another law) and also reports the EPE gained per
doubling of n (a straight line in log n). Both are extrapolations from few points of a
short run with warm restarts between phases: read them as an order of magnitude.
With --dis, OpenCV DIS (medium) is scored on the same validation pairs at the same size as
a reference line (what the model has to beat).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from semarflow_core.fileutil import atomic_write

EPE_KEY = "EPE_all"


def read_chain(runs: list[Path]) -> dict[str, Any]:
    """Train-loss and validation points of `runs` on one iteration axis, plus the phases.

    `census_start` is where the last unbroken census stretch of the chain began."""
    train, val, phases = [], [], []
    offset, census_start = 0, None
    for run in runs:
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        iters = int(cfg["optim"]["iters"])
        stage1 = int(cfg["loss"]["stage1"])
        if stage1 > 0:  # this run starts with L1+SSIM again: the census stretch restarts
            census_start = offset + stage1 if stage1 < iters else None
        elif census_start is None:
            census_start = offset
        last = 0
        for line in (run / "metrics.jsonl").read_text().splitlines():
            rec = json.loads(line)
            it = int(rec["iteration"])
            last = max(last, it)
            if "validation" in rec:
                v = rec["validation"]
                key = next(k for k in v if k.endswith("/" + EPE_KEY))
                fl = v.get(key.replace(EPE_KEY, "Fl_all"), math.nan)
                val.append((offset + it, float(v[key]), float(fl)))
            elif "loss/total" in rec:
                train.append((offset + it, float(rec["loss/total"]), int(rec.get("stage", 0)),
                              float(rec.get("time/iteration", math.nan))))
        phases.append({"run": str(run), "start": offset, "iters": last, "config_iters": iters,
                       "census_from": offset + stage1 if stage1 < iters else None,
                       "val": cfg["data"]["val"][0] if cfg["data"].get("val") else None,
                       "size": cfg["data"]["size"]})
        offset += last
    return {"train": train, "val": val, "phases": phases, "census_start": census_start}


def fit_projection(val: list[tuple[int, float, float]], census_start: int | None,
                   horizons: tuple[int, ...] = (2000, 5000, 20000)) -> dict[str, Any]:
    """Power-law and log-linear fits of validation EPE against iterations since census."""
    from scipy.optimize import curve_fit

    if census_start is None:
        return {"error": "no census stage in these runs"}
    pts = [(it - census_start, epe) for it, epe, _ in val if it > census_start]
    if len(pts) < 3:
        return {"error": f"{len(pts)} validation points after the census switch (need 3)"}
    n = np.array([p[0] for p in pts], float)
    e = np.array([p[1] for p in pts], float)
    slope, icpt = np.polyfit(np.log2(n), e, 1)
    out: dict[str, Any] = {
        "points": [[int(a), float(b)] for a, b in pts],
        "log_fit": {"epe_per_doubling": float(slope), "intercept": float(icpt)},
        "projection": {},
    }
    try:
        def law(x, e_inf, b, c):
            return e_inf + b * np.power(x, -c)

        (e_inf, b, c), _ = curve_fit(law, n, e, p0=(e.min() * 0.5, e.max(), 0.5),
                                     bounds=([0.0, 0.0, 0.01], [e.min(), np.inf, 3.0]),
                                     maxfev=20000)
        out["power_fit"] = {"e_inf": float(e_inf), "b": float(b), "c": float(c),
                            "rms_residual": float(np.sqrt(np.mean((law(n, e_inf, b, c) - e)
                                                                  ** 2)))}
    except (RuntimeError, ValueError) as exc:
        out["power_fit"] = {"error": str(exc)}
    for h in horizons:
        proj = {"log_fit": float(icpt + slope * math.log2(h))}
        if "e_inf" in out["power_fit"]:
            pf = out["power_fit"]
            proj["power_fit"] = float(pf["e_inf"] + pf["b"] * h ** (-pf["c"]))
        out["projection"][str(h)] = proj
    return out


def dis_reference(phase: dict[str, Any]) -> float | None:
    """EPE-all of OpenCV DIS (medium) on the chain's validation set at its training size."""
    import cv2
    from accuracy_synth_val import dis_method  # the same DIS set-up as the accuracy report

    from semarflow_core.metrics import aggregate, evaluate_pair
    from training.datasets import build_dataset

    spec = phase["val"]
    if spec is None:
        return None
    ds = build_dataset(spec, phase["size"], validation=True)
    dis = dis_method(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    per_pair = []
    for i in range(len(ds)):
        item = ds[i]
        img1, img2 = (item[k].permute(1, 2, 0).numpy() for k in ("img1", "img2"))
        flow = dis(img1, img2, None, None)
        gh, gw = item["flow"].shape[:2]
        if flow.shape[:2] != (gh, gw):
            sx, sy = gw / flow.shape[1], gh / flow.shape[0]
            flow = cv2.resize(flow, (gw, gh), interpolation=cv2.INTER_LINEAR) * [sx, sy]
        per_pair.append(evaluate_pair(flow.astype(np.float32), item["flow"], item["valid_occ"]))
    return float(aggregate(per_pair)["EPE_all"])


def plot(chain: dict[str, Any], fit: dict[str, Any], dis: float | None, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.2))
    tr = np.array([t[:2] for t in chain["train"]], float)
    if len(tr):
        k = max(1, len(tr) // 60)
        smooth = np.convolve(tr[:, 1], np.ones(k) / k, mode="valid")
        ax1.plot(tr[:, 0], tr[:, 1], color="0.8", lw=0.8, label="train loss (logged)")
        ax1.plot(tr[k - 1:, 0], smooth, color="C0", lw=1.5, label=f"mean of {k}")
    for ph in chain["phases"][1:]:
        ax1.axvline(ph["start"], color="0.5", ls=":", lw=1)
    if chain["census_start"] is not None:
        ax1.axvline(chain["census_start"], color="C3", ls="--", lw=1, label="census + AR on")
    ax1.set(xlabel="iteration (all phases)", ylabel="total loss",
            title="training loss (L1+SSIM, then census; phases dotted)")
    ax1.legend(fontsize=8)
    va = np.array(chain["val"], float)
    ax2.plot(va[:, 0], va[:, 1], "o-", color="C1", label="SemARFlow, val EPE-all")
    if "e_inf" in fit.get("power_fit", {}):
        pf, c0 = fit["power_fit"], chain["census_start"]
        x = np.linspace(c0 + 20, c0 + 20000, 400)
        ax2.plot(x, pf["e_inf"] + pf["b"] * (x - c0) ** (-pf["c"]), "--", color="C1", lw=1,
                 label=f"fit {pf['e_inf']:.1f} + {pf['b']:.0f} n^-{pf['c']:.2f}")
    if dis is not None:
        ax2.axhline(dis, color="C2", lw=1.2, label=f"OpenCV DIS medium ({dis:.2f})")
    ax2.set_xscale("log")
    ax2.set_xlim(left=max(1.0, float(va[:, 0].min()) * 0.8))
    ax2.set(xlabel="iteration", ylabel="EPE-all (px, validation size)",
            title="validation (16 synth-val pairs) and projection")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    with atomic_write(out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories, in chain order")
    parser.add_argument("--out", type=Path, required=True, help="output PNG")
    parser.add_argument("--json", type=Path, help="write points, fits and projections here")
    parser.add_argument("--dis", action="store_true",
                        help="score OpenCV DIS (medium) on the same validation pairs")
    args = parser.parse_args()
    for run in args.runs:
        for name in ("config.yaml", "metrics.jsonl"):
            if not (run / name).is_file():
                parser.error(f"{run}: no {name} (not a `semarflow train` run directory)")
    chain = read_chain(args.runs)
    if not chain["val"]:
        parser.error("no validation points in these runs")
    fit = fit_projection(chain["val"], chain["census_start"])
    dis = dis_reference(chain["phases"][-1]) if args.dis else None
    plot(chain, fit, dis, args.out)
    times = [t[3] for t in chain["train"] if math.isfinite(t[3])]
    report = {"phases": chain["phases"], "census_start": chain["census_start"],
              "val": chain["val"], "fit": fit, "dis_medium_epe": dis,
              "median_s_per_iteration": float(np.median(times)) if times else None}
    print(json.dumps({k: report[k] for k in ("census_start", "fit", "dis_medium_epe",
                                             "median_s_per_iteration")}, indent=1))
    if args.json:
        with atomic_write(args.json) as tmp:
            Path(tmp).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
