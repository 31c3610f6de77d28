"""Semantic augmentation (SemARFlow's third pass) and its occluder cache.

1. Object finding on frame-1 semantic maps (trainIds, at network size):
   vehicles = connected components of {car, truck, bus, train} whose bounding box is
   50-300 px wide, 50-150 px high and filled > 60 %; poles = the pole pixels
   ({pole, traffic light, traffic sign}) inside the 200-px-wide full-height window with
   the most pole pixels, kept if that window holds > 10 % pole pixels. The pixel sizes are
   the paper's at 256 x 832 and scale with the network size.
2. `OccluderCache`: per class up to `capacity` cutouts (image crop, semantic crop, mask,
   position, mean first-pass flow over the mask); random replacement once full; a class
   is used only once its cache is full. The cache lives on the training device and is
   saved in the trainer state (`state_dict`) so a resumed run continues exactly.
3. `semantic_augment`: sample a cutout per image and class (classes in random order),
   scale its mean flow by U(0.8, 1.5) and reverse it with p = 0.5, paste it at its original
   location into frame 1 and translated by that motion into frame 2 (images and semantics);
   target flow inside the mask = that motion; loss mask = max(non-occluded, mask); sky:
   target flow halved and added to the loss mask. Options: vehicles only, no poles/sky,
   "loss on new occlusions only".
4. Every random choice of steps 2-3 goes through `SemAugDraws`
   (training/semantic_aug_draws.py): the trainer's generator by default, recorded
   choices (`ReplayDraws`) through the same code path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import torch

from semarflow_core.labels import NUM_CLASSES, POLES, SKY, VEHICLES
from semarflow_core.model import one_hot_labels
from semarflow_core.model.warp import pixel_grid, sample_at, warp
from training.semantic_aug_draws import SemAugDraws, as_draws

REFERENCE_SIZE = (256, 832)
CLASSES = ("vehicle", "pole")


@dataclass
class SemAugConfig:
    """Settings of the semantic augmentation (defaults = the paper's final model)."""

    vehicles: bool = True
    poles: bool = True
    sky: bool = True
    cache_size: int = 100
    scale_range: tuple[float, float] = (0.8, 1.5)
    reverse_prob: float = 0.5
    loss_on_new_occ_only: bool = False
    vehicle_width: tuple[float, float] = (50, 300)
    vehicle_height: tuple[float, float] = (50, 150)
    vehicle_fill: float = 0.6
    pole_window: float = 200
    pole_fraction: float = 0.1
    reference_size: tuple[int, int] = REFERENCE_SIZE
    # departures from the release (docs/method.md, "Semantic augmentation and the occluder
    # cache", "Release:"): this code's value first, the release's second
    background: str = "plain"            # (a) plain | jittered (the AR pass's jitter)
    vehicles_cached: str = "all"         # (b) all | one_random (one per image)
    entry_draw: str = "independent"      # (c) independent | distinct (B distinct entries)
    frame2_blend: str = "threshold"      # (d) threshold | soft
    sky_only_pass: bool = True           # (e) true | false (needs a full class cache)
    box_size: str = "count"              # (f) count (pixels, inclusive) | extent (max - min)
    new_occ_mask: str = "thresholded"    # (g) thresholded | soft (loss_on_new_occ_only)
    classes: tuple[str, ...] = field(init=False, default=())

    def __post_init__(self) -> None:
        self.classes = tuple(c for c, on in zip(CLASSES, (self.vehicles, self.poles)) if on)

    @classmethod
    def from_dict(cls, d: dict | None) -> SemAugConfig:
        d = dict(d or {})
        for key in ("scale_range", "vehicle_width", "vehicle_height", "reference_size"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)


Rng = torch.Generator | SemAugDraws


@dataclass
class Cutout:
    """One object found in a frame: crop box (y0, x0, h, w), mask crop (h x w bool)."""

    cls: str
    y0: int
    x0: int
    mask: np.ndarray


def _box_test(mode: str):
    """Box-size rule: `count` = pixels covered, bounds inclusive; `extent` = the release's
    max - min (one less), bounds strict."""
    if mode == "count":
        return lambda n, lo, hi: lo <= n <= hi
    if mode == "extent":
        return lambda n, lo, hi: lo < n - 1 < hi
    raise ValueError(f"sem_aug.box_size must be count or extent, got {mode!r}")


def find_vehicles(sem: np.ndarray, cfg: SemAugConfig) -> list[Cutout]:
    """Vehicle cutouts of one H x W trainId map (paper's box size and fill rules)."""
    h, w = sem.shape
    sy, sx = h / cfg.reference_size[0], w / cfg.reference_size[1]
    veh = np.isin(sem, VEHICLES).astype(np.uint8)
    if not veh.any():
        return []
    n, labels, stats, _ = cv2.connectedComponentsWithStats(veh, connectivity=8)
    out = []
    fits = _box_test(cfg.box_size)
    for i in range(1, n):
        x0, y0, bw, bh, area = (int(v) for v in stats[i])
        if not fits(bw, cfg.vehicle_width[0] * sx, cfg.vehicle_width[1] * sx):
            continue
        if not fits(bh, cfg.vehicle_height[0] * sy, cfg.vehicle_height[1] * sy):
            continue
        if area <= cfg.vehicle_fill * bw * bh:
            continue
        out.append(Cutout("vehicle", y0, x0, labels[y0:y0 + bh, x0:x0 + bw] == i))
    return out


def find_pole(sem: np.ndarray, cfg: SemAugConfig) -> list[Cutout]:
    """The pole-group cutout of one H x W trainId map (best 200-px window, > 10 % poles)."""
    h, w = sem.shape
    win = max(1, min(w, round(cfg.pole_window * w / cfg.reference_size[1])))
    pole = np.isin(sem, POLES)
    cols = pole.sum(0)
    csum = np.concatenate(([0], np.cumsum(cols)))
    sums = csum[win:] - csum[:-win]
    best = int(np.argmax(sums))
    if sums[best] <= cfg.pole_fraction * win * h:
        return []
    sub = pole[:, best:best + win]
    ys, xs = np.nonzero(sub)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    return [Cutout("pole", int(y0), int(best + x0), sub[y0:y1, x0:x1].copy())]


def find_objects(sem: np.ndarray, cfg: SemAugConfig) -> list[Cutout]:
    """All cutouts of the enabled classes in one H x W trainId map."""
    found: list[Cutout] = []
    if cfg.vehicles:
        found += find_vehicles(sem, cfg)
    if cfg.poles:
        found += find_pole(sem, cfg)
    return found


def make_entry(img: torch.Tensor, sem: torch.Tensor, flow: torch.Tensor, cut: Cutout,
               device: torch.device, soft: bool = False) -> dict[str, torch.Tensor]:
    """The cache entry of one cutout of a frame (img 3 x H x W [0, 1], sem H x W, first-pass
    flow 2 x H x W): uint8 image and label crops of the box, the mask, the box position and
    the mean flow over the mask. With `soft` (`frame2_blend: soft`) it also keeps the frame
    around the box, one pixel wider on each side, unmasked and in float ("img_margin",
    "sem_margin", "pos_margin"): the release blends frame 2 with the bilinearly shifted full
    frame, whose pixels next to the object enter at the mask's soft edge."""
    h, w = cut.mask.shape
    ys, xs = slice(cut.y0, cut.y0 + h), slice(cut.x0, cut.x0 + w)
    mask = torch.from_numpy(cut.mask).to(device)
    fcrop = flow[:, ys, xs].detach().float().to(device)
    entry = {
        "img": (img[:, ys, xs].detach().clamp(0, 1) * 255).round().to(device, torch.uint8),
        "sem": sem[ys, xs].detach().to(device, torch.uint8),
        "mask": mask,
        "pos": torch.tensor([cut.y0, cut.x0], dtype=torch.long),
        "flow": (fcrop * mask).sum((1, 2)) / mask.sum().clamp(min=1),
    }
    if soft:
        big_h, big_w = sem.shape[-2:]
        y0, x0 = max(cut.y0 - 1, 0), max(cut.x0 - 1, 0)
        y1, x1 = min(cut.y0 + h + 1, big_h), min(cut.x0 + w + 1, big_w)
        entry["img_margin"] = img[:, y0:y1, x0:x1].detach().float().to(device)
        entry["sem_margin"] = sem[y0:y1, x0:x1].detach().to(device, torch.uint8)
        entry["pos_margin"] = torch.tensor([y0, x0], dtype=torch.long)
    return entry


class OccluderCache:
    """Per-class cache of cutouts with random replacement, kept on one device."""

    KEYS = ("img", "sem", "mask", "pos", "flow")

    def __init__(self, classes: tuple[str, ...], capacity: int = 100,
                 device: torch.device | str = "cpu") -> None:
        self.classes = tuple(classes)
        self.capacity = int(capacity)
        self.device = torch.device(device)
        self.entries: dict[str, list[dict[str, torch.Tensor]]] = {c: [] for c in self.classes}

    def __len__(self) -> int:
        return sum(len(v) for v in self.entries.values())

    def size(self, cls: str) -> int:
        return len(self.entries[cls])

    def ready(self, cls: str) -> bool:
        """A class is used only once its cache is full."""
        return len(self.entries[cls]) >= self.capacity

    def push(self, cls: str, entry: dict[str, torch.Tensor], gen: Rng) -> None:
        """Add an entry; once full, replace a uniformly random one."""
        items = self.entries[cls]
        if len(items) < self.capacity:
            items.append(entry)
        else:
            items[as_draws(gen).replace_slot(cls, self.capacity)] = entry

    def push_batch(self, cls: str, batch: list[dict[str, torch.Tensor]], gen: Rng) -> None:
        """A batch's entries of one class pushed at once, as the release's cache does
        (`entry_draw: distinct`): appended while they fit; else the free slots take the
        first ones and the rest overwrite distinct random slots among those filled before;
        once full, the batch overwrites distinct random slots (no entry of the batch
        replaces another)."""
        items, n = self.entries[cls], len(batch)
        if not n:
            return
        count, draws = len(items), as_draws(gen)
        if count <= self.capacity - n:
            items.extend(batch)
            return
        space = max(self.capacity - count, 0)
        items.extend(batch[:space])
        pool = count if space else self.capacity
        for slot, entry in zip(draws.overwrite_slots(cls, pool, n - space), batch[space:]):
            items[slot] = entry

    def sample(self, cls: str, gen: Rng) -> dict[str, torch.Tensor]:
        """A uniformly random entry (kept in the cache)."""
        items = self.entries[cls]
        return items[as_draws(gen).entry(cls, len(items))]

    def add_batch(self, img1: torch.Tensor, sem1: torch.Tensor, flow: torch.Tensor,
                  cfg: SemAugConfig, gen: Rng) -> int:
        """Find objects in a batch (img B x 3 x H x W [0,1], sem B x H x W, first-pass flow)
        and push them; returns how many were added. With `entry_draw: independent` one by
        one in image order; with `distinct` per class as one batch (`push_batch`)."""
        draws = as_draws(gen)
        sem_np = sem1.detach().to("cpu", torch.uint8).numpy()
        per_class: dict[str, list[dict[str, torch.Tensor]]] = {c: [] for c in self.classes}
        added = 0
        for b in range(sem_np.shape[0]):
            for cut in self._cutouts(sem_np[b], cfg, draws):
                if cut.cls not in self.entries:
                    continue
                entry = make_entry(img1[b], sem1[b], flow[b], cut, self.device,
                                   soft=cfg.frame2_blend == "soft")
                if cfg.entry_draw == "distinct":
                    per_class[cut.cls].append(entry)
                else:
                    self.push(cut.cls, entry, draws)
                added += 1
        for cls, batch in per_class.items():
            self.push_batch(cls, batch, draws)
        return added

    @staticmethod
    def _cutouts(sem: np.ndarray, cfg: SemAugConfig, gen: Rng) -> list[Cutout]:
        """The objects of one map that are cached: every accepted one (`vehicles_cached:
        all`), or one random vehicle and the pole group (`one_random`, the release)."""
        found = find_objects(sem, cfg)
        if cfg.vehicles_cached == "all":
            return found
        if cfg.vehicles_cached != "one_random":
            raise ValueError("sem_aug.vehicles_cached must be all or one_random, got "
                             f"{cfg.vehicles_cached!r}")
        vehicles = [c for c in found if c.cls == "vehicle"]
        others = [c for c in found if c.cls != "vehicle"]
        if len(vehicles) > 1:
            vehicles = [vehicles[as_draws(gen).vehicle(len(vehicles))]]
        return vehicles + others

    def sample_batch(self, cls: str, b: int, mode: str, gen: Rng
                     ) -> list[dict[str, torch.Tensor]]:
        """One entry per image: drawn independently (repeats possible) or, as the release,
        b distinct entries (`entry_draw: distinct`)."""
        if mode == "independent":
            return [self.sample(cls, gen) for _ in range(b)]
        if mode != "distinct":
            raise ValueError(f"sem_aug.entry_draw must be independent or distinct, got {mode!r}")
        items = self.entries[cls]
        if b > len(items):
            raise ValueError(f"sem_aug.entry_draw distinct needs cache_size >= batch ({b})")
        return [items[i] for i in as_draws(gen).distinct_entries(cls, len(items), b)]

    def state_dict(self) -> dict[str, Any]:
        return {
            "capacity": self.capacity,
            "classes": list(self.classes),
            "entries": {c: [{k: v.cpu() for k, v in e.items()} for e in items]
                        for c, items in self.entries.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.capacity = int(state["capacity"])
        self.classes = tuple(state["classes"])
        self.entries = {c: [{k: v.to(self.device) if k != "pos" else v for k, v in e.items()}
                            for e in items] for c, items in state["entries"].items()}


def _paste_canvas(entries: list[dict[str, torch.Tensor] | None], h: int, w: int,
                  device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Place one cutout per image on empty canvases: img B x 3, sem B x 1, mask B x 1."""
    b = len(entries)
    img = torch.zeros(b, 3, h, w, device=device)
    sem = torch.zeros(b, 1, h, w, device=device)
    mask = torch.zeros(b, 1, h, w, device=device)
    for i, e in enumerate(entries):
        if e is None:
            continue
        y0, x0 = (int(v) for v in e["pos"])
        ch, cw = e["mask"].shape
        ch, cw = min(ch, h - y0), min(cw, w - x0)
        if ch <= 0 or cw <= 0:
            continue
        m = e["mask"][:ch, :cw].float()
        img[i, :, y0:y0 + ch, x0:x0 + cw] = e["img"][:, :ch, :cw].float() / 255.0 * m
        sem[i, 0, y0:y0 + ch, x0:x0 + cw] = e["sem"][:ch, :cw].float() * m
        mask[i, 0, y0:y0 + ch, x0:x0 + cw] = m
    return img, sem, mask


def _slot_entries(cache: OccluderCache, orders: list[list[str]], slot: int, mode: str,
                  gen: Rng) -> list[dict[str, torch.Tensor]]:
    """The entries pasted in one slot: image i gets class orders[i][slot]."""
    if mode == "independent":
        return [cache.sample(order[slot], gen) for order in orders]
    out: list[dict[str, torch.Tensor] | None] = [None] * len(orders)
    for cls in dict.fromkeys(order[slot] for order in orders):
        who = [i for i, order in enumerate(orders) if order[slot] == cls]
        for i, e in zip(who, cache.sample_batch(cls, len(who), mode, gen)):
            out[i] = e
    return out  # type: ignore[return-value]


def _margin_canvas(entries: list[dict[str, torch.Tensor]], h: int, w: int,
                   device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """The unmasked frame around each cutout on empty canvases: img B x 3, one-hot B x 19."""
    b = len(entries)
    img = torch.zeros(b, 3, h, w, device=device)
    sem = torch.zeros(b, NUM_CLASSES, h, w, device=device)
    for i, e in enumerate(entries):
        y0, x0 = (int(v) for v in e["pos_margin"])
        ch, cw = e["sem_margin"].shape
        img[i, :, y0:y0 + ch, x0:x0 + cw] = e["img_margin"].to(device)
        sem[i, :, y0:y0 + ch, x0:x0 + cw] = one_hot_labels(e["sem_margin"][None].to(device))[0]
    return img, sem


@dataclass
class PassSample:
    """The third pass's sample while objects are pasted into it (B x C x H x W tensors;
    sem2 is a trainId map, or soft one-hot B x 19 after a `frame2_blend: soft` paste)."""

    img1: torch.Tensor
    img2: torch.Tensor
    sem1: torch.Tensor
    sem2: torch.Tensor
    target: torch.Tensor
    objects: torch.Tensor
    objects2: torch.Tensor
    new_occ: torch.Tensor | None = None  # `new_occ_mask: soft`: the soft newly covered mask


def paste_slot(st: PassSample, entries: list[dict[str, torch.Tensor]], motion: torch.Tensor,
               cfg: SemAugConfig) -> None:
    """Paste one cache entry per image (`entries`) into `st`: at its place in frame 1, moved
    by `motion` (B x 2) in frame 2; the target flow inside the frame-1 object is the motion."""
    b, _, h, w = st.img1.shape
    dev = st.img1.device
    c_img, c_sem, c_mask = _paste_canvas(entries, h, w, dev)
    m1 = c_mask > 0.5
    # frame 2: the canvas translated by the motion: out(x) = canvas(x - motion)
    src = pixel_grid(b, h, w, dev, torch.float32) - motion.view(b, 2, 1, 1)
    w_mask = sample_at(c_mask, src, padding="zeros")
    m2 = w_mask >= 0.5
    if cfg.loss_on_new_occ_only and cfg.new_occ_mask == "soft":
        # the release: this paste's shifted mask warped back by the target before it
        covered = warp(w_mask, st.target, padding="zeros")
        st.new_occ = covered if st.new_occ is None else torch.maximum(st.new_occ, covered)
    if cfg.frame2_blend == "soft":  # the release: the shifted frame blended by the soft mask
        full_img, full_sem = _margin_canvas(entries, h, w, dev)
        st.img1 = torch.where(m1, full_img, st.img1)
        st.img2 = w_mask * sample_at(full_img, src) + (1 - w_mask) * st.img2
        s2 = one_hot_labels(st.sem2) if st.sem2.dim() == 3 else st.sem2
        st.sem2 = w_mask * sample_at(full_sem, src) + (1 - w_mask) * s2
    elif cfg.frame2_blend == "threshold":
        st.img1 = torch.where(m1, c_img, st.img1)
        w_img = sample_at(c_img, src, padding="zeros")  # premultiplied by the mask
        w_sem = sample_at(c_sem, src, mode="nearest", padding="zeros")
        st.img2 = torch.where(m2, w_img / w_mask.clamp(min=1e-6), st.img2).clamp(0, 1)
        st.sem2 = torch.where(m2[:, 0], w_sem[:, 0].round().to(st.sem2.dtype), st.sem2)
    else:
        raise ValueError(f"sem_aug.frame2_blend must be threshold or soft, got "
                         f"{cfg.frame2_blend!r}")
    st.sem1 = torch.where(m1[:, 0], c_sem[:, 0].round().to(st.sem1.dtype), st.sem1)
    st.target = torch.where(m1, motion.view(b, 2, 1, 1).expand(b, 2, h, w), st.target)
    st.objects = torch.maximum(st.objects, m1.float())
    st.objects2 = torch.maximum(st.objects2, m2.float())


def _draw_motion(entries: list[dict[str, torch.Tensor]], cfg: SemAugConfig,
                 gen: Rng, device: torch.device) -> torch.Tensor:
    """Each entry's mean flow x U(scale_range), negated with p = reverse_prob (B x 2)."""
    scale, sign = as_draws(gen).motion(len(entries), cfg)
    return torch.stack([e["flow"].to(device) for e in entries]) * (scale * sign).to(device)[:, None]


def sky_prior(sem1: torch.Tensor, target: torch.Tensor, cfg: SemAugConfig
              ) -> tuple[torch.Tensor, torch.Tensor]:
    """The sky rule: the target flow halved on frame-1 sky and those pixels always in the
    loss mask (returns the target and that mask, B x 1 x H x W)."""
    b, _, h, w = target.shape
    extra = torch.zeros(b, 1, h, w, device=target.device)  # always supervised (sky)
    if cfg.sky:
        sky = (sem1 == SKY).unsqueeze(1)
        target = torch.where(sky, target * 0.5, target)
        extra = torch.maximum(extra, sky.float())
    return target, extra


def semantic_augment(img1: torch.Tensor, img2: torch.Tensor, sem1: torch.Tensor,
                     sem2: torch.Tensor, flow: torch.Tensor, noc: torch.Tensor,
                     cache: OccluderCache, cfg: SemAugConfig,
                     gen: Rng) -> dict[str, torch.Tensor] | None:
    """Build the third-pass sample, or None when no class is enabled/ready and no sky (or,
    with `sky_only_pass: false`, no class is ready).

    img*: B x 3 x H x W [0, 1]; sem*: B x H x W trainIds; flow: first-pass forward flow
    B x 2 x H x W; noc: its non-occlusion mask B x 1 x H x W. Returns img1, img2, sem1,
    sem2 (augmented), flow (target), valid (loss mask) and objects (pasted mask, frame 1).
    """
    ready = [c for c in cfg.classes if cache.ready(c)]
    if not ready and (not cfg.sky or not cfg.sky_only_pass):
        return None
    b, _, h, w = img1.shape
    dev = img1.device
    target = flow.detach().float().clone()
    noc = noc.float()
    st = PassSample(img1.clone(), img2.clone(), sem1.clone(), sem2.clone(), target,
                    torch.zeros(b, 1, h, w, device=dev), torch.zeros(b, 1, h, w, device=dev))
    # per image a random order of the ready classes
    # (`entry_draw: distinct`, the release: one order for the whole batch)
    draws = as_draws(gen)
    one = cfg.entry_draw != "independent"
    orders = draws.class_orders(ready, 1 if one else b) * (b if one else 1)
    for slot in range(len(ready)):
        entries = _slot_entries(cache, orders, slot, cfg.entry_draw, draws)
        paste_slot(st, entries, _draw_motion(entries, cfg, draws, dev), cfg)
    # the sky rule on frame 1 after the pastes, as the release (objects keep their motion)
    st.target, extra = sky_prior(st.sem1, st.target, cfg)
    return finish_sample(st, noc, extra, cfg)


def finish_sample(st: PassSample, noc: torch.Tensor, extra: torch.Tensor,
                  cfg: SemAugConfig) -> dict[str, torch.Tensor]:
    """The third pass's inputs, target and loss mask once every object is pasted."""
    if cfg.new_occ_mask not in ("thresholded", "soft"):
        raise ValueError(f"sem_aug.new_occ_mask must be thresholded or soft, got "
                         f"{cfg.new_occ_mask!r}")
    if cfg.loss_on_new_occ_only and cfg.new_occ_mask == "soft":
        new_occ = st.new_occ if st.new_occ is not None else torch.zeros_like(st.objects)
        valid = torch.maximum(torch.maximum(st.objects, new_occ), extra)
    elif cfg.loss_on_new_occ_only:
        # frame-1 background pixels whose correspondence is now covered by a pasted object
        covered = warp(st.objects2, st.target, padding="zeros")
        new_occ = (covered > 0.5).float() * (1 - st.objects) * noc
        valid = torch.maximum(torch.maximum(st.objects, new_occ), extra)
    else:
        valid = torch.maximum(torch.maximum(noc, st.objects), extra)
    return {"img1": st.img1, "img2": st.img2, "sem1": st.sem1, "sem2": st.sem2,
            "flow": st.target, "valid": valid, "objects": st.objects}
