"""report.json's environment block and the short report.md rendered from report.json."""

from __future__ import annotations

import os
import platform
import shutil
import sys
from typing import Any

import torch


def environment(device: torch.device) -> dict[str, Any]:
    """Device, versions and the settings that change numbers (TF32, threads, shm)."""
    import cv2
    import numpy as np

    env: dict[str, Any] = {
        "python": sys.version.split()[0], "platform": platform.platform(),
        "torch": torch.__version__, "numpy": np.__version__, "opencv": cv2.__version__,
        "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
        "device": str(device), "shm_free_bytes": shm_free_bytes(),
    }
    try:
        import yaml

        env["yaml"] = getattr(yaml, "__version__", "stand-in (device_kit.yaml_compat)")
    except ImportError:  # pragma: no cover - the stand-in is installed before this runs
        env["yaml"] = None
    if device.type == "cuda":
        props = torch.cuda.get_device_properties(device)
        env.update(gpu=props.name, gpu_memory_gib=props.total_memory / 2**30,
                   capability=f"{props.major}.{props.minor}",
                   multiprocessors=props.multi_processor_count, cuda=torch.version.cuda,
                   cudnn=torch.backends.cudnn.version(),
                   cudnn_allow_tf32=torch.backends.cudnn.allow_tf32,
                   matmul_allow_tf32=torch.backends.cuda.matmul.allow_tf32)
    return env


def shm_free_bytes() -> int | None:
    """Free space of /dev/shm, through which DataLoader workers hand over batches."""
    try:
        return shutil.disk_usage("/dev/shm").free
    except OSError:
        return None


def _fmt(v: Any, nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _speed_rows(rows: dict[str, Any]) -> list[str]:
    out = []
    for name, r in rows.items():
        par = r.get("parity_vs_cpu_fp32", {})
        out.append(f"| {name} | {_fmt(r['median_ms'])} | {_fmt(r['pairs_per_s'], 1)} | "
                   f"{_fmt(r.get('speedup_vs_eager_fp32'))} | {_fmt(r['first_call_s'])} | "
                   f"{_fmt(par.get('mean_px'), 4)} | {_fmt(par.get('max_px'), 3)} |")
    return out


def render_markdown(rep: dict[str, Any]) -> str:
    """A short human summary of report.json (every number is in report.json)."""
    env = rep.get("environment", {})
    lines = ["# device_run report", "",
             f"Device: {env.get('gpu', env.get('device'))}; torch {env.get('torch')}, CUDA "
             f"{env.get('cuda', '-')}, cuDNN {env.get('cudnn', '-')}; {env.get('cpu_count')} "
             f"CPU cores. Status: {rep.get('status')}; {_fmt(rep.get('elapsed_s'), 0)} s of "
             f"{_fmt(rep.get('budget_s'), 0)} s.", ""]
    for size, res in rep.get("inference", {}).items():
        if not isinstance(res, dict) or "variants" not in res:
            lines += [f"## Inference {size}: {res}", ""]
            continue
        lines += [f"## Inference at {size} (batch 1; parity: endpoint distance to the CPU "
                  "fp32 flow, px)", "",
                  "| variant | median ms | pairs/s | x eager fp32 | first call s | mean d | "
                  "max d |", "|---|---|---|---|---|---|---|"]
        lines += _speed_rows(res["variants"])
        graph = res.get("graph", {})
        if graph.get("rows"):
            lines += _speed_rows({k: v for k, v in graph["rows"].items()
                                  if k.startswith("cuda_graph")})
        elif graph.get("failed"):
            lines.append(f"| cuda_graph[{graph.get('of', '-')}] | {graph['failed']} | | | | | |")
        for name, why in {**res.get("skipped", {}), **res.get("failed", {})}.items():
            lines.append(f"| {name} | {why} | | | | | |")
        lines.append("")
    comp = rep.get("compile")
    if comp:
        lines += [f"torch.compile ({comp.get('variant', '-')}): {comp.get('status')}", ""]
        for size, rows in (comp.get("sizes") or {}).items():
            lines += [f"| compiled at {size} | median ms | pairs/s | x eager fp32 | first call s "
                      "| mean d | max d |", "|---|---|---|---|---|---|---|"]
            lines += _speed_rows(rows)
            lines.append("")
    tr = rep.get("training")
    if tr:
        lines += ["## Training stretch", "",
                  f"Iterations {tr.get('start_iteration')} -> {tr.get('end_iteration')} "
                  f"({tr.get('steps')} steps of batch {tr.get('batch')}, "
                  f"{tr.get('samples')} samples; lr x{_fmt(tr.get('lr_factor'), 3)} "
                  f"{tr.get('lr_rule')}); {_fmt(tr.get('median_s_per_step'), 3)} s per step, "
                  f"{_fmt(tr.get('samples_per_s'), 1)} samples/s, waiting for data "
                  f"{_fmt(100 * (tr.get('data_wait_share') or 0), 0)} % of the time.", ""]
        for v in tr.get("validation", []):
            vals = ", ".join(f"{k.split('/')[-1]} {val:.3f}" for k, val in v["validation"].items()
                             if k.endswith(("EPE_all", "Fl_all")))
            lines.append(f"- validation at {v['iteration']}: {vals}")
        lines.append("")
    for err in rep.get("errors", []):
        lines.append(f"- error: {err}")
    return "\n".join(lines) + "\n"
