"""The camera tone curve a scene carries (`Scene.tone_contrast`, `Scene.tone_gamma`): the
renderer applies it to every frame's linear colours; 1, 1 (every scene of generators 1
and 2) leaves them as they are. Generator 3 draws both per scene (camera_detail.py)."""

from __future__ import annotations

import numpy as np

F32 = np.float32
MID_GREY = 0.3  # the linear value the contrast power leaves unchanged


def tone(rgb: np.ndarray, contrast: float, gamma: float) -> np.ndarray:
    """Camera tone curve on linear colours: mid * (x / mid)^contrast, then x^(1/gamma)."""
    if contrast == 1.0 and gamma == 1.0:
        return rgb
    mid = F32(MID_GREY)
    x = np.maximum(rgb, F32(1e-4)) / mid
    x = mid * np.power(x, F32(contrast))
    return np.power(x, F32(1.0 / gamma)).astype(F32)
