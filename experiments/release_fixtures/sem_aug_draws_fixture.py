"""The release-draws fixture (sem_aug_draws.npz) of make_fixtures.py: the semantic
augmentation's random switches computed by the release's own loader, cache and training-loop
statements, with every random choice recorded where the release draws it."""

from __future__ import annotations

import sys
import types
from pathlib import Path

import numpy as np
import torch
from release_common import Cfg, one_hot19, smooth_field


# ------------------------------------------- semantic augmentation: the release's draws
# The four switches whose release behaviour is a random choice (docs/method.md, "Semantic
# augmentation and the occluder cache", "Release:" (a), (b), (c), (e)). The release's own
# statements run on seeded inputs with fixed, pre-filled caches; every random choice they
# make is recorded where it is drawn (the module-level `np`, `torch` and `random` of the
# release's modules are replaced by recording proxies), and the test feeds those choices
# to this code (training.semantic_aug_draws.ReplayDraws, training.augment.release_jitter).
class Recorder:
    """The random results of the release's calls, by name, in call order."""

    def __init__(self) -> None:
        self.log: dict[str, list] = {}

    def wrap(self, name: str, fn):
        def call(*args, **kwargs):
            out = fn(*args, **kwargs)
            self.log.setdefault(name, []).append(out)
            return out
        return call

    def take(self, name: str) -> list:
        return self.log.pop(name, [])


class Proxy:
    """A module seen through a proxy whose listed attributes are replaced."""

    def __init__(self, module: types.ModuleType, **over) -> None:
        self._module, self._over = module, over

    def __getattr__(self, name: str):
        return self._over[name] if name in self._over else getattr(self._module, name)


def _stub(name: str, package: bool = False) -> types.ModuleType:
    """An empty module with a spec (torch's lazy imports look modules up by spec)."""
    import importlib.machinery

    mod = types.ModuleType(name)
    mod.__spec__ = importlib.machinery.ModuleSpec(name, None, is_package=package)
    return mod


def import_torchvision(path: Path) -> types.ModuleType:
    """The real torchvision package (e.g. `pip download --no-deps torchvision==0.28.0`,
    unzipped) without running its __init__, whose C operators need the matching CUDA
    build of libtorch; the release's loader uses only its pure-Python transforms."""
    pkg = _stub("torchvision", package=True)
    pkg.__path__ = [str(path / "torchvision")]
    pkg.__spec__.submodule_search_locations = pkg.__path__
    sys.modules["torchvision"] = pkg
    from torchvision import transforms as tf  # noqa: F401  (imports the real code)

    return pkg


def old_color_jitter_params(rec: Recorder):
    """ColorJitter.get_params of the torchvision the release pins (0.3.0): it returns a
    transform applying the drawn factors in a random order (random.uniform, random.shuffle).
    Today's get_params returns the factors instead, so the release's `ColorJitter` subclass
    needs the old one; its statements, with the factors and the order recorded."""
    import random

    from torchvision.transforms import Compose, Lambda
    from torchvision.transforms import functional as TF

    def get_params(brightness, contrast, saturation, hue):
        transforms = []
        if brightness is not None:
            brightness_factor = random.uniform(brightness[0], brightness[1])
            rec.log.setdefault("brightness", []).append(brightness_factor)
            transforms.append(("brightness", Lambda(
                lambda img: TF.adjust_brightness(img, brightness_factor))))
        if contrast is not None:
            contrast_factor = random.uniform(contrast[0], contrast[1])
            transforms.append(("contrast", Lambda(
                lambda img: TF.adjust_contrast(img, contrast_factor))))
        if saturation is not None:
            saturation_factor = random.uniform(saturation[0], saturation[1])
            transforms.append(("saturation", Lambda(
                lambda img: TF.adjust_saturation(img, saturation_factor))))
        if hue is not None:
            hue_factor = random.uniform(hue[0], hue[1])
            transforms.append(("hue", Lambda(lambda img: TF.adjust_hue(img, hue_factor))))
        random.shuffle(transforms)
        rec.log.setdefault("jitter_order", []).append(",".join(n for n, _ in transforms))
        return Compose([t for _, t in transforms])

    return staticmethod(get_params)


def release_loader_modules(root: Path, tv: Path, rec: Recorder) -> dict[str, types.ModuleType]:
    """The release's loader, appearance transform and object cache, their random calls
    recorded. Stubs: `path` (path.py; pathlib's Path does what the loader asks of it) and
    `sklearn` (its OneHotEncoder is built by get_dataset's input transform, which this
    script replaces by the same one-hot + the release's ArrayToTensor)."""
    import importlib
    import random

    import_torchvision(tv)
    from torchvision import transforms as tf

    tf.ColorJitter.get_params = old_color_jitter_params(rec)
    path_mod = _stub("path")
    path_mod.Path = Path
    sys.modules.setdefault("path", path_mod)
    skl = _stub("sklearn", package=True)
    skl.preprocessing = _stub("sklearn.preprocessing")
    skl.preprocessing.OneHotEncoder = object
    sys.modules.setdefault("sklearn", skl)
    sys.modules.setdefault("sklearn.preprocessing", skl.preprocessing)
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    ap = importlib.import_module("transforms.ar_transforms.ap_transforms")
    # utils/semantics_utils.py builds a uint8 table holding -1, which numpy < 2 wrapped to
    # 255 and numpy 2 refuses: imported with that one conversion done as numpy 1 did
    array = np.array

    def wrapping_array(obj, *args, **kwargs):
        try:
            return array(obj, *args, **kwargs)
        except OverflowError:
            dtype = kwargs.pop("dtype")
            return array(obj, *args, **kwargs).astype(dtype)

    np.array = wrapping_array
    try:
        importlib.import_module("utils.semantics_utils")
    finally:
        np.array = array
    cache = importlib.import_module("trainer.obj_cache")
    ds = importlib.import_module("datasets.flow_datasets")
    sep = importlib.import_module("transforms.sep_transforms")
    ap.np = Proxy(np, random=Proxy(np.random, random=rec.wrap("blur", np.random.random),
                                   uniform=rec.wrap("radius", np.random.uniform)))
    cache.np = Proxy(np, random=Proxy(np.random, choice=rec.wrap("choice", np.random.choice)))
    cache.torch = Proxy(torch, rand=rec.wrap("rand", torch.rand))

    def choice(seq):  # random.choice, its pick recorded as an index into seq
        picked = random.choice(seq)
        rec.log.setdefault("vehicle", []).append(next(i for i, o in enumerate(seq)
                                                      if o is picked))
        return picked

    ds.random = Proxy(random, choice=choice)
    return {"ap": ap, "cache": cache, "ds": ds, "sep": sep}


AT_CFG = Cfg(cj=True, cj_bri=0.5, cj_con=0.0, cj_hue=0.0, cj_sat=0.0, gamma=False, gblur=True)
# kitti_base.json's at_cfg (the release's KITTI and Cityscapes configs alike)


def _u8_frames(rng: np.random.Generator, n: int, h: int, w: int, block: int) -> np.ndarray:
    """n smooth-ish uint8 frames H x W x 3 (block-constant noise on a smooth field)."""
    base = np.clip(smooth_field(rng, n, 3, h, w, 0.25) + 0.5, 0, 1)
    noise = rng.normal(0, 0.08, (n, 3, h // block, w // block)).repeat(block, 2).repeat(block, 3)
    return (np.clip(base + noise, 0, 1) * 255).round().astype(np.uint8).transpose(0, 2, 3, 1)


def jitter_fixture(rel_l: dict, rec: Recorder) -> dict[str, np.ndarray]:
    """get_ap_transforms(at_cfg) on 8 pairs of 8-bit frames (16 x 40): the recorded
    brightness factors, op orders, blur flags and radii, and the transformed frames."""
    import random

    random.seed(21)
    np.random.seed(21)
    rng = np.random.default_rng(21)
    frames = _u8_frames(rng, 16, 16, 40, 1)
    ap = rel_l["ap"].get_ap_transforms(AT_CFG)
    outs = []
    for i in range(8):
        pair = [torch.from_numpy(frames[2 * i + k].astype(np.float32) / 255.0).permute(2, 0, 1)
                for k in range(2)]
        outs.append(torch.stack(ap(pair)))
    out = _jitter_record(rec, 8, "jit/")
    out.update({"jit/frames": frames, "jit/out": _as_u8(torch.stack(outs))})
    return out


def _as_u8(x: torch.Tensor) -> np.ndarray:
    """Frames that are k / 255 (ToTensor of 8-bit images) as their uint8 k, checked."""
    u8 = (x * 255).round()
    assert torch.equal(u8 / 255, x), "not 8-bit frames"
    return u8.numpy().astype(np.uint8)


def _jitter_record(rec: Recorder, n: int, prefix: str = "jitter/") -> dict[str, np.ndarray]:
    """The recorded draws of n appearance transforms (RandomGaussianBlur draws a radius
    only when it blurs; the others get NaN)."""
    bright, order = rec.take("brightness"), rec.take("jitter_order")
    blur, drawn = np.array(rec.take("blur")) < 0.5, iter(rec.take("radius"))
    radius = [next(drawn) if on else np.nan for on in blur]
    assert len(bright) == len(order) == len(blur) == n and next(drawn, None) is None
    return {f"{prefix}brightness": np.array(bright, np.float64),
            f"{prefix}order": np.array(order), f"{prefix}blur": blur,
            f"{prefix}radius": np.array(radius, np.float64)}


SKY_ROWS = 4
LOOP_SIZE, LOOP_CACHE = (20, 40), 4
# this code's object sizes scale with the frame (docs/method.md): at 20 x 40 the release's
# bounds (50-300 x 50-150 px, a 200-px pole window at 256 x 832) become these, which the
# loop passes to the release's own finders
LOOP_SCALE = (LOOP_SIZE[0] / 256, LOOP_SIZE[1] / 832)
LOOP_WIDTH = (50 * LOOP_SCALE[1], 300 * LOOP_SCALE[1])
LOOP_HEIGHT = (50 * LOOP_SCALE[0], 150 * LOOP_SCALE[0])
LOOP_WINDOW = round(200 * LOOP_SCALE[1])
LOOP_CLASSES = (0, 5, 6, 7, 10, 13)  # road, pole, traffic light, sign, sky, car


def _loop_labels() -> np.ndarray:
    """Label maps of two batches of two (trainIds): sky on top, road below, cars (one
    image with two) and pole groups (one image without)."""
    h, w = LOOP_SIZE
    sem = np.zeros((2, 2, h, w), np.uint8)
    sem[:, :, :SKY_ROWS] = 10
    cars = {(0, 0): [(8, 5, 6, 8)], (0, 1): [(9, 2, 6, 7), (10, 25, 7, 9)],
            (1, 0): [(11, 14, 7, 10)], (1, 1): [(7, 1, 8, 6), (12, 20, 6, 12)]}
    for (bt, i), boxes in cars.items():
        for y0, x0, bh, bw in boxes:
            sem[bt, i, y0:y0 + bh, x0:x0 + bw] = 13
        y0, x0, bh, bw = boxes[0]
        sem[bt, i, y0, x0] = 0  # not a full rectangle
    sem[0, 0, 3:17, 30:33] = 5
    sem[1, 0, 2:16, 34:37] = 5
    sem[1, 1, 5:19, 8:11] = 7
    return sem


def _release_find(rel_l: dict, onehot: torch.Tensor, obj: str) -> np.ndarray:
    """The loader's find_obj_mask statements (datasets/flow_datasets.py) for one sample,
    with the bounds scaled to the loop's frames (LOOP_WIDTH, LOOP_HEIGHT, LOOP_WINDOW)."""
    oc = rel_l["ds"].oc_transforms
    placeholder = np.ones(onehot.shape[-2:], dtype=np.float32)[None] * np.nan
    if obj == "car":
        obj_list = oc.semantic_connected_components(
            onehot, class_indices=[13, 14, 15, 16], width_range=LOOP_WIDTH,
            height_range=LOOP_HEIGHT)
        if len(obj_list) > 0:
            return rel_l["ds"].random.choice(obj_list)[None].astype(np.float32)
        return placeholder
    obj_mask = oc.find_semantic_group(onehot, class_indices=[5, 6, 7], win_width=LOOP_WINDOW)
    return placeholder if obj_mask is None else obj_mask[None]


def _cache_arrays(cache, prefix: str) -> dict[str, np.ndarray]:
    """An ObjectCache's contents: masks, 8-bit images (zero beyond one pixel around the
    object's box, where a paste never reads them), label maps, motions, count."""
    n = cache.count
    if cache._obj_mask_cache is None:
        return {f"{prefix}count": np.int64(0)}
    masks = cache._obj_mask_cache[:n, 0].numpy()
    img = _as_u8(cache._img_cache[:n])
    for j in range(n):
        ys, xs = np.nonzero(masks[j])
        keep = np.zeros(masks[j].shape, bool)
        keep[max(ys.min() - 1, 0):ys.max() + 2, max(xs.min() - 1, 0):xs.max() + 2] = True
        img[j][:, ~keep] = 0
    return {f"{prefix}mask": masks.astype(np.uint8), f"{prefix}img": img,
            f"{prefix}sem": cache._sem_cache[:n].argmax(1).numpy().astype(np.uint8),
            f"{prefix}motion": cache._motion_cache[:n].numpy().copy(),
            f"{prefix}count": np.int64(n)}


def sem_aug_loop(rel, rel_l: dict, rec: Recorder) -> dict[str, np.ndarray]:
    """Three iterations of the release's semantic augmentation on batches of two at
    20 x 40 with caches of 4 per class ("car", "pole"; ot_classes also "sky"):
    step 0: the car cache 3/4, the pole cache full (one class pops; the car push half
    fits), step 1: both full (both pop, distinct entries, one class order; full pushes),
    step 2: new caches 1/4 and 0/4 (no class ready: no third pass although there is sky).
    Each step: the loader's find_obj_mask and appearance transform (recorded draws), the
    training loop's statements (trainer/kitti_trainer_ar.py) with its pops, pastes, the
    sky rule and the pushes (recorded draws), the outputs and the caches after the push.
    One long function on purpose: its loop restates the release's statements in the
    release's order, so that it reads side by side with trainer/kitti_trainer_ar.py."""
    import random

    random.seed(5)
    np.random.seed(5)
    torch.manual_seed(5)
    rng = np.random.default_rng(5)
    h, w = LOOP_SIZE
    b = 2
    labels = _loop_labels()
    frames = _u8_frames(rng, 8, h, w, 2).reshape(2, 2, 2, h, w, 3)  # batch, frame, image
    flows = np.stack([smooth_field(rng, b, 2, h, w, 1.5) for _ in range(2)]).astype(np.float16)
    nocs = (rng.uniform(size=(2, b, 1, h, w)) > 0.25).astype(np.float32)
    # the pre-filled caches: their own frames, labels with one object each, motions
    pre_frames = _u8_frames(rng, 2 * LOOP_CACHE, h, w, 2)
    pre_sem = np.zeros((2 * LOOP_CACHE, h, w), np.uint8)
    pre_sem[:, :SKY_ROWS] = 10
    pre_mask = np.zeros((2 * LOOP_CACHE, h, w), np.float32)
    for j in range(LOOP_CACHE):
        y0, x0 = int(rng.integers(5, 12)), int(rng.integers(0, 28))
        bh, bw = int(rng.integers(5, 9)), int(rng.integers(6, 12))
        pre_mask[j, y0:y0 + bh, x0:x0 + bw] = 1
        pre_mask[j, y0 + bh - 1, x0] = 0
        pre_sem[j][pre_mask[j] > 0] = 13
        k, x0 = LOOP_CACHE + j, int(rng.integers(0, 37))
        y0, bh = int(rng.integers(0, 5)), int(rng.integers(10, 16))
        pre_mask[k, y0:y0 + bh, x0:x0 + 3] = 1
        pre_sem[k][pre_mask[k] > 0] = (5, 6, 7, 5)[j]
    pre_motion = rng.normal(0, 2.0, (2 * LOOP_CACHE, 2)).astype(np.float16).astype(np.float32)
    out = {"loop/labels": labels, "loop/frames": frames, "loop/flow": flows, "loop/noc": nocs,
           "loop/pre_frames": pre_frames, "loop/pre_sem": pre_sem,
           "loop/pre_mask": pre_mask.astype(np.uint8), "loop/pre_motion": pre_motion,
           "loop/bounds": np.array([*LOOP_HEIGHT, *LOOP_WIDTH, LOOP_WINDOW], np.float64)}

    def prefilled(cls: int, n: int):
        cache = rel_l["cache"].ObjectCache(class_name=("car", "pole")[cls],
                                           cache_size=LOOP_CACHE)
        if n:
            sl = slice(cls * LOOP_CACHE, cls * LOOP_CACHE + n)
            imgs = torch.from_numpy(pre_frames[sl].astype(np.float32) / 255.0)
            cache.push(torch.from_numpy(pre_mask[sl, None]), imgs.permute(0, 3, 1, 2),
                       one_hot19(pre_sem[sl]), torch.from_numpy(pre_motion[sl]))
        return cache

    ap = rel_l["ap"].get_ap_transforms(AT_CFG)
    caches = {"car": prefilled(0, 3), "pole": prefilled(1, 4)}
    ot_classes = ["car", "pole", "sky"]
    for step, bt in enumerate((0, 1, 1)):
        if step == 2:
            caches = {"car": prefilled(0, 1), "pole": prefilled(1, 0)}
        rec.log.clear()
        # the loader, per sample (datasets/flow_datasets.py, __getitem__)
        samples = []
        for i in range(b):
            data = {"img1": torch.from_numpy(frames[bt, 0, i].astype(np.float32) / 255.0),
                    "img2": torch.from_numpy(frames[bt, 1, i].astype(np.float32) / 255.0)}
            data = {k: v.permute(2, 0, 1) for k, v in data.items()}
            data["sem1"] = one_hot19(labels[bt, i][None])[0]
            data["sem2"] = data["sem1"].clone()
            for obj in ("car", "pole"):
                data[obj + "_mask"] = torch.from_numpy(_release_find(rel_l, data["sem1"], obj))
            data["img1_ph"], data["img2_ph"] = ap([data["img1"].clone(), data["img2"].clone()])
            samples.append(data)
        data = {k: torch.stack([s[k] for s in samples]) for k in samples[0]}
        picks = rec.take("vehicle")
        out.update(_jitter_record(rec, b, f"s{step}/jitter/"))
        out[f"s{step}/img_ph"] = _as_u8(torch.stack([data["img1_ph"], data["img2_ph"]]))
        out[f"s{step}/vehicle_picks"] = np.array(picks, np.int64)
        out[f"s{step}/n_vehicles"] = np.array(
            [len(rel["oc"].semantic_connected_components(
                data["sem1"][i], class_indices=[13, 14, 15, 16], width_range=LOOP_WIDTH,
                height_range=LOOP_HEIGHT)) for i in range(b)], np.int64)
        img1 = data["img1"]
        sem1, sem2 = data["sem1"], data["sem2"]
        flow_ori = torch.from_numpy(flows[bt]).float()
        noc = torch.from_numpy(nocs[bt])
        # trainer/kitti_trainer_ar.py, _run_one_epoch: "Our semantic augmentation"
        obj_aug_list = [("car", caches["car"]), ("pole", caches["pole"])]
        np.random.shuffle(obj_aug_list)
        out[f"s{step}/class_order"] = np.array([o for o, _ in obj_aug_list])
        img1_ot = data["img1_ph"]
        img2_ot = data["img2_ph"]
        sem1_ot = sem1.clone()
        sem2_ot = sem2.clone()
        flow_ot = flow_ori.clone()
        noc_ot = noc.clone()
        changes = 0
        popped = []
        for obj, cache in obj_aug_list:
            if obj in ot_classes:
                n_rand = len(rec.log.get("rand", []))
                out_pop = cache.pop(img1.shape[0], with_aug=True)
                if out_pop is not None:
                    obj_mask, img_src, sem_src, mean_flow = out_pop
                    r1, r2 = rec.log["rand"][n_rand:n_rand + 2]
                    rand_scale = r1 * 0.7 + 0.8  # ObjectCache.pop's two statements
                    sign = (-1) ** (r2 > 0.5).float()
                    popped.append((obj, rec.log["choice"][-1], rand_scale, sign))
                    input_dict = {
                        "img1_tgt": img1_ot, "img2_tgt": img2_ot, "sem1_tgt": sem1_ot,
                        "sem2_tgt": sem2_ot, "flow_tgt": flow_ot, "noc_tgt": noc_ot,
                        "img_src": img_src, "sem_src": sem_src, "obj_mask": obj_mask,
                        "motion": mean_flow}
                    (img1_ot, img2_ot, sem1_ot, sem2_ot, flow_ot, noc_ot,
                     _) = rel["oc"].add_fake_object(input_dict, return_new_occ=False)
                    changes += 1
        out[f"s{step}/changes"] = np.int64(changes)
        out[f"s{step}/popped_classes"] = np.array([p[0] for p in popped])
        out[f"s{step}/popped_idx"] = np.array([p[1] for p in popped], np.int64).reshape(-1, b)
        out[f"s{step}/motion_scale"] = np.array(
            [p[2].numpy() for p in popped], np.float32).reshape(-1, b)
        out[f"s{step}/motion_sign"] = np.array(
            [p[3].numpy() for p in popped], np.float32).reshape(-1, b)
        if changes > 0:
            if "sky" in ot_classes:  # shrink sky flow
                sky_mask = sem1_ot[:, 10:11]
                flow_ot = sky_mask * (flow_ot / 2) + (1 - sky_mask) * flow_ot
                noc_ot = torch.max(noc_ot, sky_mask)
            others = [c for c in range(19) if c not in LOOP_CLASSES]
            out.update({f"s{step}/out_img1": _as_u8(img1_ot),
                        f"s{step}/out_img2": img2_ot.numpy(),
                        f"s{step}/out_sem1": sem1_ot.argmax(1).numpy().astype(np.uint8),
                        f"s{step}/out_sem2": sem2_ot[:, list(LOOP_CLASSES)].numpy(),
                        f"s{step}/out_sem2_others": np.float64(sem2_ot[:, others].abs().max()),
                        f"s{step}/out_flow": flow_ot.numpy(),
                        f"s{step}/out_valid": noc_ot.numpy().astype(np.uint8)})
            assert torch.equal(noc_ot, noc_ot.round())
        # push current object mask into cache for future use
        n_choice = len(rec.log.get("choice", []))
        pushed = {}
        for obj, cache in [("car", caches["car"]), ("pole", caches["pole"])]:
            if obj in ot_classes:
                valid_idx = ~torch.isnan(data[obj + "_mask"][:, 0, 0, 0])  # 1 - isnan, bool
                pushed[obj] = valid_idx
                if valid_idx.sum() > 0:  # at least one valid object
                    obj_mask = data[obj + "_mask"][valid_idx]
                    img = data["img1_ph"][valid_idx]
                    sem = data["sem1"][valid_idx]
                    mean_flow = ((flow_ori[valid_idx].cpu() * obj_mask).mean(dim=[2, 3])
                                 / obj_mask.mean(dim=[2, 3]))
                    n_before = len(rec.log.get("choice", []))
                    cache.push(obj_mask, img, sem, mean_flow)
                    slots = rec.log.get("choice", [])[n_before:]
                    out[f"s{step}/{obj}_overwrite"] = (np.asarray(slots[0], np.int64) if slots
                                                       else np.zeros(0, np.int64))
            out.update(_cache_arrays(cache, f"s{step}/cache_{obj}/"))
        assert len(rec.log.get("choice", [])) >= n_choice
        rec.log.clear()
    return out
