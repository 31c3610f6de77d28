"""Compute the release-equivalence fixtures with the release's own code.

    python experiments/release_fixtures/make_fixtures.py --release /path/to/release-checkout

reads a checkout of the public release (duke-vision/semantic-unsup-flow-release, MIT), runs
its loss, occlusion, transform, semantic-augmentation, optimiser and evaluation code on
seeded inputs on the CPU, and writes small compressed .npz files (inputs and results) to
tests/data/release_fixtures/, which tests/test_release_equivalence.py compares this code
against (docs/method.md, the "Release:" paragraphs). Nothing of the release is copied
into this repository; only its numbers are.

    python experiments/release_fixtures/make_fixtures.py --release CHECKOUT \
        --torchvision DIR --only sem_aug_draws

makes only the semantic augmentation's draws fixture (sem_aug_draws.npz, checked by
tests/test_release_sem_aug_fixtures.py): the release's loader jitters with torchvision on
PIL images, so it needs a real torchvision: DIR holds the package, e.g. an unzipped wheel of
`pip download --no-deps torchvision==0.28.0` (never installed into the project's
environment; only its pure-Python transforms are imported). Without --torchvision the
script looks for an installed one and otherwise skips that fixture. Every fixture seeds its
own draws, so a subset gives the same numbers as a full run.

What is stubbed: `torchvision` (imported by the release's losses/flow_loss.py, unused by the
functions called; the real one when given) and `tensorboardX` (imported by
trainer/base_trainer.py for its writer); for sem_aug_draws also `path` (path.py; pathlib's
Path does what the loader asks of it) and `sklearn` (get_dataset's one-hot encoder, which
the script replaces by the same one-hot). For today's libraries: torchvision's
ColorJitter.get_params returns factors where the release's pinned 0.3.0 returned a
transform with a random op order, so the old function is restated (its factors and order
recorded); numpy 2 refuses the -1 that utils/semantics_utils.py puts in a uint8 table
(numpy 1 wrapped it to 255), so that conversion is done as numpy 1 did; the loop's
`1 - torch.isnan(...)` is `~torch.isnan(...)` (torch < 1.2 gave uint8, now bool).
The CUDA correlation package and the network are not needed. The release was written for
torch < 1.2, whose comparisons returned uint8: RandomAffineFlow.find_invalid's result is cast
to uint8 so that its `1 - invalid` runs on today's torch (the values are the same). Three
pieces of the release are statements inside its training loop (trainer/kitti_trainer_ar.py)
rather than functions: the AR / augmentation loss, the mean flow of a cached object and the
sky rule; the script states them as there, line for line, next to the functions it calls.
"""

from __future__ import annotations

import argparse
import types
import warnings
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from release_common import Cfg, import_release, one_hot19, smooth_field
from sem_aug_draws_fixture import (
    Recorder,
    jitter_fixture,
    release_loader_modules,
    sem_aug_loop,
)

OUT = Path(__file__).resolve().parents[2] / "tests" / "data" / "release_fixtures"


# ------------------------------------------------------------------------------ inputs
def pyramid_inputs(seed: int, b: int, h: int, w: int, mag: float) -> dict[str, np.ndarray]:
    """Two images (uint8) and 5-level forward / backward flow pyramids (float16-exact)."""
    rng = np.random.default_rng(seed)
    img = (np.clip(smooth_field(rng, b * 2, 3, h, w, 0.3) + 0.5
                   + rng.normal(0, 0.05, (b * 2, 3, h, w)), 0, 1) * 255).round().astype(np.uint8)
    out = {"img1": img[:b], "img2": img[b:]}
    for lvl in range(5):
        lh, lw = h >> lvl, w >> lvl
        fw = smooth_field(rng, b, 2, lh, lw, mag / 2**lvl)
        bw = -fw + smooth_field(rng, b, 2, lh, lw, mag / 2**lvl * 0.4)
        out[f"fw{lvl}"] = fw.astype(np.float16)
        out[f"bw{lvl}"] = bw.astype(np.float16)
    return out


def as_torch(inp: dict[str, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor, list]:
    img1 = torch.from_numpy(inp["img1"]).float() / 255.0
    img2 = torch.from_numpy(inp["img2"]).float() / 255.0
    flows = [torch.cat([torch.from_numpy(inp[f"fw{i}"]).float(),
                        torch.from_numpy(inp[f"bw{i}"]).float()], 1) for i in range(5)]
    return img1, img2, flows


# ------------------------------------------------------------------------- photometric
PHOTO_CONFIGS = {
    # the release's stage A (kitti_base.json, SemARFlow rows: no smoothness)
    "before": dict(w_l1=0.15, w_ssim=0.85, w_ternary=0.0, occ_from_back=True, w_smooth=0.0),
    # its stage 1 loss: census with the forward-backward test
    "after": dict(w_l1=0.0, w_ssim=0.0, w_ternary=1.0, occ_from_back=False, w_smooth=0.0),
    # the ARFlow rows: 2nd-order smoothness, weight 75, on output 0
    "smooth": dict(w_l1=0.15, w_ssim=0.85, w_ternary=0.0, occ_from_back=True, w_smooth=75.0),
}


def photometric(rel, inp: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """unFlowLoss.forward of each config on the pyramid; its visibility masks per level."""
    img1, img2, flows = as_torch(inp)
    b, _, h, w = img1.shape
    sem = torch.zeros(b, 19, h, w)
    out = {}
    for name, over in PHOTO_CONFIGS.items():
        cfg = Cfg(edge_aware_alpha=10, smooth_2nd=True, w_ph_scales=[1.0, 1.0, 1.0, 1.0, 0.0],
                  w_sm_scales=[1.0, 0.0, 0.0, 0.0, 0.0], warp_pad="border", with_bk=True,
                  **over)
        loss_fn = rel["flow_loss"].unFlowLoss(cfg)
        total, l_ph, l_sm, _ = loss_fn(flows, img1, img2, sem, sem)
        out[f"{name}_total"] = np.float64(total.item())
        out[f"{name}_ph"] = np.float64(l_ph.item())
        out[f"{name}_sm"] = np.float64(float(l_sm))
        for lvl in range(4):
            v1, v2 = loss_fn.get_vis_masks(lvl, flows)
            out[f"{name}_vis1_{lvl}"] = v1.numpy().astype(np.uint8)
            out[f"{name}_vis2_{lvl}"] = v2.numpy().astype(np.uint8)
    return out


def ar_term(seed: int) -> dict[str, np.ndarray]:
    """The AR / augmentation loss as trainer/kitti_trainer_ar.py states it (ar_eps 0, ar_q 1,
    the configs' values), on a random prediction, target and soft mask."""
    rng = np.random.default_rng(seed)
    pred = rng.normal(0, 3, (2, 2, 16, 24)).astype(np.float16).astype(np.float32)
    target = rng.normal(0, 3, (2, 2, 16, 24)).astype(np.float16).astype(np.float32)
    noc = np.clip(rng.uniform(-0.5, 1.5, (2, 1, 16, 24)), 0, 1).astype(np.float16)
    noc = noc.astype(np.float32)
    p, t, m = (torch.from_numpy(a) for a in (pred, target, noc))
    ar_eps, ar_q = 0.0, 1.0
    l_atst = ((p - t).abs() + ar_eps) ** ar_q
    l_atst = (l_atst * m).mean() / (m.mean() + 1e-7)
    return {"ar_pred": pred, "ar_target": target, "ar_noc": noc,
            "ar_loss": np.float64(l_atst.item())}


# ------------------------------------------------------------------------- AR transform
ST_CFG = Cfg(add_noise=True, hflip=True, rotate=[-0.01, 0.01, -0.01, 0.01],
             squeeze=[1.0, 1.0, 1.0, 1.0], trans=[0.04, 0.005], vflip=False,
             zoom=[1.0, 1.4, 0.99, 1.01])  # kitti_base.json's st_cfg
QUANTILES = np.linspace(0.01, 0.99, 99)


def _affine_flow(rel):
    """RandomAffineFlow with find_invalid's mask as uint8: the release was written for torch
    < 1.2, where comparisons gave uint8 (its `1 - invalid` fails on today's bool)."""
    st = rel["sp"].RandomAffineFlow(ST_CFG, addnoise=False)
    find = st.find_invalid
    st.find_invalid = lambda **kw: find(**kw).to(torch.uint8)
    return st


def release_thetas(rel, n: int, h: int, w: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The two frames' parameters exactly as RandomAffineFlow.forward draws them (N x 6)."""
    st = _affine_flow(rel)
    theta0 = st._identity(n)
    cfg = st.cfg
    t1 = st.apply_random_transforms_to_params(
        theta0, max_translate=cfg.trans[0], min_zoom=cfg.zoom[0], max_zoom=cfg.zoom[1],
        min_squeeze=cfg.squeeze[0], max_squeeze=cfg.squeeze[1], min_rotate=cfg.rotate[0],
        max_rotate=cfg.rotate[1], validate_size=[h, w])
    t2 = st.apply_random_transforms_to_params(
        t1, max_translate=cfg.trans[1], min_zoom=cfg.zoom[2], max_zoom=cfg.zoom[3],
        min_squeeze=cfg.squeeze[2], max_squeeze=cfg.squeeze[3], min_rotate=cfg.rotate[2],
        max_rotate=cfg.rotate[2], validate_size=[h, w])
    t1, t2 = st._random_mirror([t1, t2])
    return t1, t2


def ar_transform(rel) -> dict[str, np.ndarray]:
    """Quantiles of the drawn parameters at 256 x 832 (20000 draws), and the release's
    warps of a flow, its mask and one-hot labels by fixed drawn maps at 24 x 48."""
    torch.manual_seed(0)
    n, h, w = 20000, 256, 832
    t1, t2 = release_thetas(rel, n, h, w)
    out = {"draw_size": np.array([h, w]), "quantiles": QUANTILES,
           "theta1_q": np.quantile(t1.numpy(), QUANTILES, axis=0),
           "theta2_q": np.quantile(t2.numpy(), QUANTILES, axis=0)}
    torch.manual_seed(1)
    h, w = 24, 48
    t1, t2 = release_thetas(rel, 2, h, w)
    rng = np.random.default_rng(5)
    flow = smooth_field(rng, 2, 2, h, w, 3.0).astype(np.float16).astype(np.float32)
    mask = (rng.uniform(size=(2, 1, h, w)) > 0.3).astype(np.float32)
    labels = rng.integers(0, 19, (2, h // 4, w // 4)).repeat(4, 1).repeat(4, 2).astype(np.uint8)
    onehot = F.one_hot(torch.from_numpy(labels).long(), 19).permute(0, 3, 1, 2).float()
    st = _affine_flow(rel)
    out.update({"tr_theta1": t1.numpy(), "tr_theta2": t2.numpy(), "tr_flow": flow,
                "tr_mask": mask, "tr_labels": labels,
                "tr_flow_out": st.transform_flow(torch.from_numpy(flow), t1, t2).numpy(),
                "tr_mask_out": st.transform_image(torch.from_numpy(mask), t1).numpy(),
                "tr_onehot_out": st.transform_image(onehot, t1).numpy().astype(np.float16)})
    return out


def ar_noise(rel) -> dict[str, np.ndarray]:
    """The per-image std of the noise RandomAffineFlow.forward adds (add_noise: true) to a
    flat grey frame, over 400 single-image batches (its std is U(0, 0.04) per batch)."""
    np.random.seed(0)
    torch.manual_seed(0)
    st = rel["sp"].RandomAffineFlow(ST_CFG, addnoise=True)
    find = st.find_invalid
    st.find_invalid = lambda **kw: find(**kw).to(torch.uint8)
    h, w = 24, 48
    stds = []
    for _ in range(400):
        data = {"imgs": [torch.full((1, 3, h, w), 0.5), torch.full((1, 3, h, w), 0.5)],
                "sems": [torch.zeros(1, 19, h, w)] * 2, "flows_f": [torch.zeros(1, 2, h, w)],
                "masks_f": [torch.ones(1, 1, h, w)]}
        img = st(data)["imgs"][0]
        stds.append(float((img - 0.5).std()))
    return {"noise_std_q": np.quantile(stds, QUANTILES), "noise_size": np.array([h, w])}


# ------------------------------------------------------------------ semantic augmentation
SEM_CLASSES = (0, 5, 10, 13)  # road, pole, sky, car: the only classes of the fixture


def sem_aug(rel) -> dict[str, np.ndarray]:
    """Two add_fake_object calls (a car, then a pole group) on a batch of two, the sky rule
    and the cached objects' mean flow, as the release's training loop runs them."""
    rng = np.random.default_rng(11)
    b, h, w = 2, 24, 48
    imgs = np.clip(smooth_field(rng, 3 * b, 3, h, w, 0.3) + 0.5, 0, 1).astype(np.float16)
    imgs = imgs.astype(np.float32)
    tgt1, tgt2, src = imgs[:b], imgs[b:2 * b], imgs[2 * b:]
    sem_t = np.zeros((b, h, w), np.uint8)
    sem_t[:, : h // 4] = 10
    sem_s = sem_t.copy()
    car = np.zeros((b, 1, h, w), np.float32)
    car[0, 0, 8:16, 6:18] = 1
    car[1, 0, 10:20, 30:48] = 1  # touches the right border
    pole = np.zeros((b, 1, h, w), np.float32)
    pole[0, 0, 2:22, 38:41] = 1
    pole[1, 0, 0:15, 15:17] = 1  # touches the top border
    sem_s[car[:, 0] > 0] = 13
    sem_s[pole[:, 0] > 0] = 5
    flow = smooth_field(rng, b, 2, h, w, 2.0).astype(np.float16).astype(np.float32)
    noc = (rng.uniform(size=(b, 1, h, w)) > 0.2).astype(np.float32)
    motions = {"car": np.array([[2.3, -0.6], [-3.7, 1.2]], np.float32),
               "pole": np.array([[-1.4, 0.0], [0.55, 2.25]], np.float32)}
    flow_t = torch.from_numpy(flow)
    out = {"img1": tgt1, "img2": tgt2, "img_src": src, "sem_tgt": sem_t, "sem_src": sem_s,
           "flow": flow, "noc": noc, "car_mask": car, "pole_mask": pole,
           "car_motion": motions["car"], "pole_motion": motions["pole"]}
    state = {"img1_tgt": torch.from_numpy(tgt1), "img2_tgt": torch.from_numpy(tgt2),
             "sem1_tgt": one_hot19(sem_t), "sem2_tgt": one_hot19(sem_t), "flow_tgt": flow_t,
             "noc_tgt": torch.from_numpy(noc)}
    state0 = dict(state)
    names = ("img1_tgt", "img2_tgt", "sem1_tgt", "sem2_tgt", "flow_tgt", "noc_tgt")
    for obj, mask in (("car", car), ("pole", pole)):
        obj_mask = torch.from_numpy(mask)
        # trainer/kitti_trainer_ar.py: the cached object's mean flow
        out[f"{obj}_mean_flow"] = ((flow_t * obj_mask).mean(dim=[2, 3])
                                   / obj_mask.mean(dim=[2, 3])).numpy()
        res = rel["oc"].add_fake_object(
            {**state, "img_src": torch.from_numpy(src), "sem_src": one_hot19(sem_s),
             "obj_mask": obj_mask, "motion": torch.from_numpy(motions[obj])},
            return_new_occ=False)
        state = dict(zip(names, res[:6]))
    img1_ot, img2_ot, sem1_ot, sem2_ot = (state[k] for k in names[:4])
    flow_ot, noc_ot = state["flow_tgt"], state["noc_tgt"]
    # trainer/kitti_trainer_ar.py: the sky rule, after the objects are pasted
    sky_mask = sem1_ot[:, 10:11]
    flow_ot = sky_mask * (flow_ot / 2) + (1 - sky_mask) * flow_ot
    noc_ot = torch.max(noc_ot, sky_mask)
    # the Table 4 row "loss on new occlusions only" (ot_focus_new_occ): the mask starts
    # empty and gains each paste's object and newly covered pixels, then the sky
    state2 = {**state0, "noc_tgt": torch.zeros_like(state0["noc_tgt"])}
    for obj, mask in (("car", car), ("pole", pole)):
        res = rel["oc"].add_fake_object(
            {**state2, "img_src": torch.from_numpy(src), "sem_src": one_hot19(sem_s),
             "obj_mask": torch.from_numpy(mask), "motion": torch.from_numpy(motions[obj])},
            return_new_occ=True)
        state2 = dict(zip(names, res[:6]))
        state2["noc_tgt"] = torch.max(state2["noc_tgt"], res[7])
    out["out_valid_new_occ"] = torch.max(state2["noc_tgt"], state2["sem1_tgt"][:, 10:11]).numpy()
    others = [c for c in range(19) if c not in SEM_CLASSES]
    out.update({"out_img1": img1_ot.numpy(), "out_img2": img2_ot.numpy(),
                "out_sem1": sem1_ot.argmax(1).numpy().astype(np.uint8),
                "out_sem2": sem2_ot[:, list(SEM_CLASSES)].numpy(),
                "out_sem2_others": np.float64(sem2_ot[:, others].abs().max()),
                "out_flow": flow_ot.numpy(), "out_valid": noc_ot.numpy()})
    return out


def object_finding(rel) -> dict[str, np.ndarray]:
    """semantic_connected_components (vehicles) and find_semantic_group (poles) at
    256 x 832 on label maps with boxes just inside and outside the size bounds."""
    h, w = 256, 832
    maps = np.zeros((2, h, w), np.uint8)
    boxes = [(10, 10, 51, 60), (10, 100, 52, 60), (80, 200, 40, 302), (80, 520, 150, 90),
             (150, 10, 151, 52)]  # (y0, x0, height, width) in pixels covered
    for y0, x0, bh, bw in boxes:
        maps[0, y0:y0 + bh, x0:x0 + bw] = 13
    maps[1, 40:120, 300:420] = 14
    maps[1, 130:180, 700:830] = 13
    maps[1, 10:250, 600:606] = 5
    maps[1, 30:60, 590:640] = 7
    out = {"maps": maps}
    for i in range(2):
        onehot = one_hot19(maps[i:i + 1])[0]
        found = rel["oc"].semantic_connected_components(
            onehot, class_indices=[13, 14, 15, 16], width_range=(50, 300),
            height_range=(50, 150))
        out[f"vehicles{i}"] = np.array(
            [[ys.min(), xs.min(), ys.max() + 1, xs.max() + 1, m.sum()]
             for m in found for ys, xs in [np.nonzero(m)]], np.int64).reshape(-1, 5)
        pole = rel["oc"].find_semantic_group(onehot, class_indices=[5, 6, 7], win_width=200)
        out[f"pole{i}"] = (np.zeros((h, w), np.uint8) if pole is None
                           else (pole > 0).astype(np.uint8))
    return out


# ------------------------------------------------------------------------- optimiser
class TinyNet(torch.nn.Module):
    """Parameters of all three of the release's groups: weights, biases and the rest."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = torch.nn.Conv2d(2, 3, 3)
        self.fc = torch.nn.Linear(4, 2)
        self.gain = torch.nn.Parameter(torch.ones(3))


def optimiser(rel) -> dict[str, np.ndarray]:
    """BaseTrainer._create_optimizer's groups; 3 Adam steps, a new optimiser at the stage
    switch (as BaseTrainer.train does), 3 more steps, on fixed gradients."""
    torch.manual_seed(3)
    net = TinyNet()
    names = [n for n, _ in net.named_parameters()]
    out = {f"init/{n}": p.detach().numpy().copy() for n, p in net.named_parameters()}
    fake = types.SimpleNamespace(
        model=types.SimpleNamespace(module=net), _log=types.SimpleNamespace(info=lambda s: None),
        cfg=Cfg(optim="adam", lr=2e-4, momentum=0.9, beta=0.999, weight_decay=1e-6,
                bias_decay=0))
    opt = rel["base_trainer"].BaseTrainer._create_optimizer(fake)
    ids = {id(p): n for n, p in net.named_parameters()}
    out["groups"] = np.array([",".join(ids[id(p)] for p in g["params"]) for g in opt.param_groups])
    out["group_decay"] = np.array([g["weight_decay"] for g in opt.param_groups])
    out["group_eps"] = np.array([g["eps"] for g in opt.param_groups])
    rng = np.random.default_rng(4)
    for step in range(6):
        if step == 3:
            opt = rel["base_trainer"].BaseTrainer._create_optimizer(fake)
        opt.zero_grad()
        for n, p in net.named_parameters():
            g = rng.normal(0, 1, p.shape).astype(np.float32)
            out[f"grad{step}/{n}"] = g
            p.grad = torch.from_numpy(g)
        opt.step()
        for n, p in net.named_parameters():
            out[f"param{step}/{n}"] = p.detach().numpy().copy()
    for n, p in net.named_parameters():
        out[f"exp_avg/{n}"] = opt.state[p]["exp_avg"].numpy().copy()
        out[f"exp_avg_sq/{n}"] = opt.state[p]["exp_avg_sq"].numpy().copy()
    out["names"] = np.array(names)
    return out


SCHEDULE_ITERS = {
    "kitti": [0, 99999, 100000, 100001, 104998, 104999, 105000, 105001, 150000, 199999],
    "cityscapes": [0, 1, 5000, 9998, 9999, 10000, 10001, 100000, 150000, 199998, 199999],
}


def schedule(rel) -> dict[str, np.ndarray]:
    """The learning rate the release's BaseTrainer gives each iteration (kitti_base.json:
    lr 2e-4, OneCycleLR max 4e-4, pct_start 0.05, linear, no momentum cycling; epoch_size
    1000): KITTI's constant stage A and a OneCycle over stage B's 100 epochs after the new
    optimiser; Cityscapes' one dataset, whose OneCycle spans all 200 epochs."""
    from utils.one_cycle_lr import OneCycleLR

    out = {}
    for name, stages in (("kitti", [100, 100]), ("cityscapes", [200])):
        lrs, it = [], 0
        for i_set, epochs in enumerate(stages):
            opt = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=2e-4)
            if i_set < len(stages) - 1:  # BaseTrainer._create_scheduler: not the last set
                sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=1)
            else:
                sched = OneCycleLR(opt, max_lr=4e-4, pct_start=0.05, cycle_momentum=False,
                                   anneal_strategy="linear", epochs=epochs,
                                   steps_per_epoch=1000)
            for _ in range(epochs * 1000):
                lrs.append(opt.param_groups[0]["lr"])
                opt.step()
                sched.step()
                it += 1
        out[f"{name}_iters"] = np.array(SCHEDULE_ITERS[name])
        out[f"{name}_lr"] = np.array(lrs)[SCHEDULE_ITERS[name]]
    return out


# ------------------------------------------------------------------------- evaluation
def evaluation(rel, seed: int) -> dict[str, np.ndarray]:
    """utils/flow_utils.evaluate_flow on three predictions at network size against
    ground truth at KITTI-like size; the last image has no occluded pixels."""
    rng = np.random.default_rng(seed)
    big_h, big_w, h, w = 25, 80, 8, 24
    gts, preds = [], []
    for i in range(3):
        gt = smooth_field(rng, 1, 2, big_h, big_w, 12.0)[0].transpose(1, 2, 0)
        gt = gt.astype(np.float16).astype(np.float32)
        occ = (rng.uniform(size=(big_h, big_w, 1)) > 0.3).astype(np.float32)
        noc = occ * (rng.uniform(size=(big_h, big_w, 1)) > 0.2) if i < 2 else occ.copy()
        small = cv2.resize(gt, (w, h), interpolation=cv2.INTER_AREA) * (w / big_w, h / big_h)
        pred = (small + rng.normal(0, 0.4, (h, w, 2))).astype(np.float16)
        gts.append(np.concatenate([gt, occ, noc], 2).astype(np.float32))
        preds.append(pred.astype(np.float32))
    res = rel["flow_utils"].evaluate_flow(gts, preds)
    return {"gt": np.stack(gts)[..., :2].astype(np.float16),
            "gt_masks": np.stack(gts)[..., 2:].astype(np.uint8),
            "pred": np.stack(preds).astype(np.float16),
            "EPE_all": res[0], "EPE_noc": res[1], "EPE_occ": res[2], "Fl_all": res[3],
            "Fl_noc": res[4]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--release", required=True, type=Path, help="checkout of the release")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--torchvision", type=Path, default=None,
                    help="folder holding a torchvision package (an unzipped wheel, e.g. of "
                         "`pip download --no-deps torchvision==0.28.0`): needed for "
                         "sem_aug_draws.npz, the release loader's PIL jitter")
    ap.add_argument("--only", nargs="+", default=None, metavar="NAME",
                    help="make only these fixtures (e.g. sem_aug_draws)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    warnings.filterwarnings("ignore", category=UserWarning)  # the release's old torch idioms
    wanted = set(args.only or [])
    if args.torchvision is None:
        import importlib.util

        spec = importlib.util.find_spec("torchvision")
        if spec is not None and spec.origin:
            args.torchvision = Path(spec.origin).parent.parent
    if args.torchvision is None and "sem_aug_draws" in wanted:
        ap.error("sem_aug_draws.npz needs a torchvision: --torchvision DIR")
    rec = Recorder()
    rel_l = None
    if args.torchvision is not None:
        rel_l = release_loader_modules(args.release.resolve(), args.torchvision.resolve(), rec)
    rel = import_release(args.release.resolve())
    args.out.mkdir(parents=True, exist_ok=True)
    inp = pyramid_inputs(0, 2, 32, 64, 3.0)
    held = pyramid_inputs(100, 1, 48, 80, 5.0)  # the held-out check: another seed and size
    files = {  # each seeds its own draws: making a subset gives the same numbers
        "photometric": lambda: {**inp, **photometric(rel, inp), **ar_term(1)},
        "ar_transform": lambda: {**ar_transform(rel), **ar_noise(rel)},
        "sem_aug": lambda: {**sem_aug(rel),
                            **{f"find/{k}": v for k, v in object_finding(rel).items()}},
        "optimiser": lambda: optimiser(rel),
        "evaluation": lambda: evaluation(rel, 2),
        "schedule": lambda: schedule(rel),
        "heldout": lambda: {**held, **photometric(rel, held), **ar_term(101),
                            **{f"eval/{k}": v for k, v in evaluation(rel, 102).items()}},
        "sem_aug_draws": lambda: {**jitter_fixture(rel_l, rec),
                                  **sem_aug_loop(rel, rel_l, rec)},
    }
    unknown = wanted - set(files)
    if unknown:
        ap.error(f"unknown fixtures {sorted(unknown)}; known: {sorted(files)}")
    for name, make in files.items():
        if wanted and name not in wanted:
            continue
        if name == "sem_aug_draws" and rel_l is None:
            print("sem_aug_draws.npz: skipped (needs a torchvision: --torchvision DIR)")
            continue
        np.savez_compressed(args.out / f"{name}.npz", **make())
        print(f"{name}.npz: {(args.out / f'{name}.npz').stat().st_size / 1024:.0f} KiB")

if __name__ == "__main__":
    main()
