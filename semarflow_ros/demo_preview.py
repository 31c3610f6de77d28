"""The demo's preview: image, semantics, flow, motion boundaries and error per pair, with a
legend that states the flow colour scale.

Flow is coloured on one scale for the whole drive, `flow_scale`: the 95th percentile of
the flow magnitudes of every pair (robust: the few fastest pixels, e.g. a car passing
close, do not wash out the rest; they are drawn darker, `flow_to_color`'s beyond-scale
rule). A per-frame maximum, what the node's `flow_color` uses, would change the meaning
of a colour from frame to frame. Motion boundaries are widened to 3 px before the
half-size tiles are made, so they stay visible on the image.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from semarflow_core.fileutil import atomic_write
from semarflow_core.flow_viz import error_image, flow_to_color
from semarflow_core.labels import colorize

PREVIEW_ROWS = 4
TILE_SCALE = 0.5
SCALE_PERCENTILE = 95.0
BOUNDARY_RGB = (255, 0, 255)
LEGEND_HEIGHT = 56


def flow_scale(flows: list[np.ndarray]) -> float:
    """The drive's flow colour scale (px): the SCALE_PERCENTILE-th percentile of the
    finite flow magnitudes of all pairs (at least 1 px)."""
    mags = [np.linalg.norm(f, axis=-1) for f in flows]
    values = np.concatenate([m[np.isfinite(m)].ravel() for m in mags]) if mags else []
    if len(values) == 0:
        return 1.0
    return max(1.0, float(np.percentile(values, SCALE_PERCENTILE)))


def _label(img: np.ndarray, text: str, org: tuple[int, int] = (6, 16),
           scale: float = 0.45) -> np.ndarray:
    for color, thick in (((0, 0, 0), 3), ((255, 255, 255), 1)):
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, thick,
                    cv2.LINE_AA)
    return img


def labeled_tile(img: np.ndarray, label: str) -> np.ndarray:
    """Half-size copy of `img` with `label` written in its top-left corner."""
    small = cv2.resize(np.ascontiguousarray(img), None, fx=TILE_SCALE, fy=TILE_SCALE,
                       interpolation=cv2.INTER_AREA)
    return _label(small, label)


def boundary_overlay(img: np.ndarray, boundary: np.ndarray) -> np.ndarray:
    """`img` dimmed, with the motion boundaries (widened to 3 px) drawn on it."""
    wide = cv2.dilate(boundary.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    out = (img.astype(np.float32) * 0.7).astype(np.uint8)
    out[wide] = BOUNDARY_RGB
    return out


def preview_row(result: Any, scale: float) -> np.ndarray:
    """One row: image | semantics | flow (drive scale) | motion boundaries | error map."""
    img = result.image1
    sem = colorize(result.labels1) if result.labels1 is not None else np.zeros_like(img)
    tiles = [labeled_tile(img, "image t"), labeled_tile(sem, "semantics"),
             labeled_tile(flow_to_color(result.flow, max_flow=scale), "flow"),
             labeled_tile(boundary_overlay(img, result.motion_boundary), "motion boundaries")]
    if result.gt_flow is not None:
        err = error_image(result.flow, result.gt_flow, result.gt_valid)
        epe = result.metrics["EPE_all"] if result.metrics else float("nan")
        tiles.append(labeled_tile(err, f"error (EPE {epe:.2f} px)"))
    return np.concatenate(tiles, axis=1)


def color_wheel(size: int, scale: float) -> np.ndarray:
    """A size x size disc: the flow colour of every vector up to `scale` px (the rim)."""
    r = (np.arange(size, dtype=np.float32) - (size - 1) / 2) / ((size - 1) / 2) * scale
    u, v = np.meshgrid(r, r)
    disc = flow_to_color(np.dstack([u, v]), max_flow=scale)
    disc[np.hypot(u, v) > scale] = 255
    return disc


def legend(width: int, scale: float) -> np.ndarray:
    """The legend strip: the colour wheel with its scale, and the boundary colour."""
    strip = np.full((LEGEND_HEIGHT, width, 3), 255, np.uint8)
    d = LEGEND_HEIGHT - 8
    strip[4:4 + d, 6:6 + d] = color_wheel(d, scale)
    text = (f"flow colour: hue = direction (right red, down yellow, left blue, up violet), "
            f"full colour at {scale:.1f} px = the 95th percentile of this drive's flow "
            "(beyond: darker)")
    cv2.putText(strip, text, (d + 16, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1,
                cv2.LINE_AA)
    x = d + 16
    strip[32:46, x:x + 14] = BOUNDARY_RGB
    cv2.putText(strip, "motion boundary (semantics-gated, docs/node.md); error: KITTI "
                "colours, blue = small, red = outlier", (x + 22, 44),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return strip


def write_previews(results: list[Any], png: Path, gif: Path) -> float:
    """Grid PNG of a few pairs with the legend and an animated GIF of all of them (atomic
    writes); returns the flow colour scale (px). GIF frames are quantised with Pillow's
    fast octree (0.2 s for 15 frames here, against 3.7 s for its default median cut)."""
    from PIL import Image

    scale = flow_scale([r.flow for r in results])
    rows = [preview_row(r, scale) for r in results]
    pick = np.linspace(0, len(rows) - 1, min(PREVIEW_ROWS, len(rows))).round().astype(int)
    grid = np.concatenate([rows[i] for i in sorted(set(pick))], axis=0)
    grid = np.concatenate([grid, legend(grid.shape[1], scale)], axis=0)
    with atomic_write(png) as tmp:
        cv2.imwrite(str(tmp), grid[..., ::-1])
    strip = legend(rows[0].shape[1], scale)
    frames = [Image.fromarray(np.concatenate([row, strip], axis=0)).quantize(
        colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
        for row in rows]
    with atomic_write(gif) as tmp:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:],
                       duration=200, loop=0)
    return scale
