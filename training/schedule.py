"""The learning-rate schedule: piecewise constant / OneCycle phases by iteration."""

from __future__ import annotations

from typing import Any


def lr_at(iteration: int, phases: list[dict[str, Any]], total_iters: int) -> float:
    """Learning rate at `iteration` of a piecewise schedule (constant / OneCycle phases).

    A OneCycle phase reproduces torch's OneCycleLR(anneal_strategy="linear",
    cycle_momentum=False) over the phase length (warm-up `pct_start`, default 5 %).
    """
    phases = sorted(phases, key=lambda p: int(p.get("start", 0)))
    cur, end = phases[0], total_iters
    for i, ph in enumerate(phases):
        if iteration >= int(ph.get("start", 0)):
            cur = ph
            end = int(phases[i + 1]["start"]) if i + 1 < len(phases) else total_iters
    if cur["type"] == "constant":
        return float(cur["lr"])
    start = int(cur.get("start", 0))
    steps = max(end - start, 1)
    step = iteration - start
    max_lr = float(cur["max_lr"])
    initial = max_lr / float(cur.get("div_factor", 25.0))
    final = initial / float(cur.get("final_div_factor", 1e4))
    warm_end = float(cur.get("pct_start", 0.05)) * steps - 1
    if step <= warm_end:
        pct = step / warm_end if warm_end > 0 else 1.0
        return initial + pct * (max_lr - initial)
    pct = (step - warm_end) / max(steps - 1 - warm_end, 1e-12)
    return max_lr + min(pct, 1.0) * (final - max_lr)
