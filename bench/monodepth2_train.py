#!/usr/bin/env python3
"""Reference run: Monodepth2's DepthNet trained in Python on the synthetic dataset with ground-truth
poses, as `fusiondepth train_mono --config configs/synthetic/mono.yaml` trains ours, then evaluated
per pixel group as `fusiondepth evaluate --mode mono` does. It answers whether a low Abs Rel on a
group (the low-texture walls and trucks) is our implementation's or the method's on this scene.

The model and the loss are bench/monodepth2_step.py's (`--variant monodepth2`: ResNet-18 encoder from
torchvision, Monodepth2's decoder, 0.85 SSIM + 0.15 L1 at full resolution for the four scales,
per-pixel minimum over the sources with auto-masking, edge-aware smoothness 1e-3 / 2^s on the
mean-normalised disparity), with the dataset's poses instead of a PoseNet. The rest follows the
demo's config: 96x320 from the 640x192 renders (2x2 box filter, what cv::INTER_AREA gives at 2x),
K from P2 scaled as fd::geometry::scale_intrinsics does, frames {0,-1,+1}, batch 4, Adam 1e-4
dropped x0.1 after 75 % of the steps, colour jitter and flip with probability 0.5 each (the same
for all frames of a sample; the flip mirrors K and the relative poses), the disparity heads
initialised to 10 m (bias, weights x0.1). The grid is the pixel-centre one our warp uses
((2x + 1) / W - 1) rather than Monodepth2's x / (W - 1).

  /usr/bin/python3 bench/monodepth2_train.py --data data/synthetic --steps 1500 --out runs/md2py
  build/fusiondepth evaluate --pred-dir runs/md2py/pred_09 --gt-dir data/synthetic/sequences/09/depth_2

Prints the table for all pixels and for the groups of label_2 (static textured, low texture,
moving), the per-frame means that `evaluate --mode mono` reports, and writes the predicted depth
(float32 .npy at 96x320, metres) for `fusiondepth evaluate --pred-dir`.
"""
import argparse
import math
import os
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F
import torchvision.transforms.functional as TF
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from monodepth2_step import DepthDecoder, Encoder, photometric, smooth  # noqa: E402

MIN_DEPTH, MAX_DEPTH = 0.1, 100.0
MIN_DISP, MAX_DISP = 1 / MAX_DEPTH, 1 / MIN_DEPTH
GROUPS = {"static_textured": (1, 2, 3, 5, 7), "low_texture": (4, 6), "moving": (8,)}


def read_p2(path):
    for line in open(path):
        if line.startswith("P2:"):
            return np.array([float(v) for v in line.split()[1:]]).reshape(3, 4)
    raise SystemExit(f"{path}: no P2")


def read_poses(path):
    rows = np.loadtxt(path).reshape(-1, 3, 4)
    out = np.tile(np.eye(4), (rows.shape[0], 1, 1))
    out[:, :3] = rows
    return out


def load_rgb(path, h, w):
    im = Image.open(path).convert("RGB")
    if im.size != (w, h):
        fx, fy = im.size[0] // w, im.size[1] // h
        im = im.reduce((fx, fy)) if im.size == (w * fx, h * fy) else im.resize((w, h), Image.BILINEAR)
    return torch.from_numpy(np.asarray(im, dtype=np.float32) / 255.0).permute(2, 0, 1).contiguous()


def load_sequence(root, seq, h, w, with_poses=True):
    d = os.path.join(root, "sequences", seq)
    names = sorted(f[:-4] for f in os.listdir(os.path.join(d, "image_2")) if f.endswith(".png"))
    imgs = torch.stack([load_rgb(os.path.join(d, "image_2", n + ".png"), h, w) for n in names])
    P2 = read_p2(os.path.join(d, "calib.txt"))
    W0, H0 = Image.open(os.path.join(d, "image_2", names[0] + ".png")).size
    sx, sy = w / W0, h / H0
    K = np.eye(4)
    K[0, 0], K[1, 1] = P2[0, 0] * sx, P2[1, 1] * sy
    K[0, 2], K[1, 2] = (P2[0, 2] + 0.5) * sx - 0.5, (P2[1, 2] + 0.5) * sy - 0.5
    out = {"names": names, "images": imgs, "K": K, "dir": d}
    if with_poses:
        world_from_cam0 = read_poses(os.path.join(root, "poses", seq + ".txt"))
        cam0_from_cam2 = np.eye(4)
        cam0_from_cam2[0, 3] = -P2[0, 3] / P2[0, 0]
        out["poses"] = world_from_cam0 @ cam0_from_cam2
    return out


def jitter(x, b, c, s, hue):
    x = TF.adjust_brightness(x, b)
    x = TF.adjust_contrast(x, c)
    x = TF.adjust_saturation(x, s)
    return TF.adjust_hue(x, hue)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", default="data/synthetic")
    p.add_argument("--train", default="00,01,02")
    p.add_argument("--test", default="09")
    p.add_argument("--height", type=int, default=96)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--decay-at", type=float, default=0.75)
    p.add_argument("--init-depth", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--out", required=True)
    a = p.parse_args()
    torch.set_num_threads(a.threads or len(os.sched_getaffinity(0)))
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    h, w, B = a.height, a.width, a.batch
    os.makedirs(a.out, exist_ok=True)

    seqs = [load_sequence(a.data, s, h, w) for s in a.train.split(",")]
    samples = [(i, t) for i, s in enumerate(seqs) for t in range(1, len(s["names"]) - 1)]
    enc, dec = Encoder(), DepthDecoder(uncertainty=False)
    with torch.no_grad():
        bias = math.log((1 / a.init_depth - MIN_DISP) / (MAX_DISP - MIN_DISP) /
                        (1 - (1 / a.init_depth - MIN_DISP) / (MAX_DISP - MIN_DISP)))
        for head in dec.disp:
            head[1].bias.fill_(bias)
            head[1].weight.mul_(0.1)
    params = list(enc.parameters()) + list(dec.parameters())
    opt = torch.optim.Adam(params, a.lr, betas=(0.9, 0.999))
    decay = int(round(a.decay_at * a.steps))
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    pix = torch.stack([xs.flatten(), ys.flatten(), torch.ones(h * w)], 0).unsqueeze(0)
    M = np.diag([-1.0, 1, 1, 1])
    log = open(os.path.join(a.out, "log.csv"), "w")
    log.write("step,loss,lr,seconds\n")
    enc.train()
    dec.train()
    order, at, t_start = [], 0, time.time()
    for step in range(a.steps):
        if step == decay:
            for g in opt.param_groups:
                g["lr"] = a.lr * 0.1
        if at + B > len(order):
            order, at = rng.permutation(len(samples)), 0
        batch = [samples[j] for j in order[at:at + B]]
        at += B
        tgt, srcs, inputs, Ks, Ts = [], [[], []], [], [], [[], []]
        for si, t in batch:
            s = seqs[si]
            frames = [s["images"][t], s["images"][t - 1], s["images"][t + 1]]
            K = s["K"].copy()
            rel = [np.linalg.inv(s["poses"][t + f]) @ s["poses"][t] for f in (-1, 1)]  # src_from_tgt
            if rng.uniform() < 0.5:  # flip: mirror the images, K's principal point and the poses
                frames = [f.flip(2) for f in frames]
                K[0, 2] = (w - 1) - K[0, 2]
                rel = [M @ r @ M for r in rel]
            net_in = frames[0]
            if rng.uniform() < 0.5:
                b, c, sat = (rng.uniform(0.8, 1.2) for _ in range(3))
                net_in = jitter(frames[0], b, c, sat, rng.uniform(-0.1, 0.1))
            tgt.append(frames[0])
            inputs.append(net_in)
            for k in range(2):
                srcs[k].append(frames[k + 1])
                Ts[k].append(torch.tensor(rel[k], dtype=torch.float32))
            Ks.append(torch.tensor(K, dtype=torch.float32))
        tgt, inputs = torch.stack(tgt), torch.stack(inputs)
        srcs = [torch.stack(x) for x in srcs]
        K = torch.stack(Ks)
        inv_K = torch.inverse(K)
        Ts = [torch.stack(x) for x in Ts]
        scaled = [tgt] + [F.interpolate(tgt, [h // 2 ** s, w // 2 ** s], mode="area") for s in range(1, 4)]

        opt.zero_grad()
        disps = dec(enc(inputs))
        cam_dirs = inv_K[:, :3, :3] @ pix.expand(B, 3, h * w)
        identity = torch.cat([photometric(srcs[0], tgt), photometric(srcs[1], tgt)], 1)
        total = 0
        for s in range(4):
            d = F.interpolate(disps[s], [h, w], mode="bilinear", align_corners=False)
            depth = 1 / (MIN_DISP + (MAX_DISP - MIN_DISP) * d)
            cam = cam_dirs * depth.view(B, 1, -1)
            errs = []
            for k in range(2):
                P = (K @ Ts[k])[:, :3]
                q = P[:, :, :3] @ cam + P[:, :, 3:]
                xy = (q[:, :2] / (q[:, 2:3] + 1e-7)).view(B, 2, h, w).permute(0, 2, 3, 1)
                grid = torch.stack([(2 * xy[..., 0] + 1) / w - 1, (2 * xy[..., 1] + 1) / h - 1], -1)
                warped = F.grid_sample(srcs[k], grid, padding_mode="border", align_corners=False)
                errs.append(photometric(warped, tgt))
            ident = identity + torch.randn(identity.shape) * 1e-5
            to_optimise, _ = torch.cat([ident, torch.cat(errs, 1)], 1).min(1)
            mean = disps[s].mean(2, True).mean(3, True)
            total = total + to_optimise.mean() + 1e-3 / 2 ** s * smooth(disps[s] / (mean + 1e-7), scaled[s])
        loss = total / 4
        if not torch.isfinite(loss):
            raise SystemExit(f"step {step}: non-finite loss")
        loss.backward()
        opt.step()
        el = time.time() - t_start
        log.write(f"{step + 1},{loss.item():.6g},{opt.param_groups[0]['lr']:.3g},{el:.1f}\n")
        if (step + 1) % 50 == 0 or step + 1 == a.steps:
            log.flush()
            rate = (step + 1) / el
            print(f"md2py train {step + 1}/{a.steps} loss {loss.item():.4f} {rate:.2f} steps/s "
                  f"ETA {(a.steps - step - 1) / rate:.0f} s", flush=True)
    torch.save({"enc": enc.state_dict(), "dec": dec.state_dict()}, os.path.join(a.out, "model.pt"))

    # Evaluation as evaluate --mode mono: inverse depth resized bilinearly to the GT size, cap 80 m,
    # no median scaling (metric poses); per-frame errors averaged over frames (per group: frames
    # that have pixels of the group).
    enc.eval()
    dec.eval()
    test = load_sequence(a.data, a.test, h, w, with_poses=False)
    pred_dir = os.path.join(a.out, "pred_" + a.test)
    os.makedirs(pred_dir, exist_ok=True)
    sums = {k: np.zeros(3) for k in ["all"] + list(GROUPS)}
    counts = {k: 0 for k in sums}
    with torch.no_grad():
        for i, name in enumerate(test["names"]):
            disp = dec(enc(test["images"][i:i + 1]))[0]
            inv = MIN_DISP + (MAX_DISP - MIN_DISP) * disp
            np.save(os.path.join(pred_dir, name + ".npy"), (1 / inv)[0, 0].numpy().astype(np.float32))
            gt = np.asarray(Image.open(os.path.join(test["dir"], "depth_2", name + ".png")), dtype=np.float64) / 256
            label = np.asarray(Image.open(os.path.join(test["dir"], "label_2", name + ".png")))
            inv_up = F.interpolate(inv, list(gt.shape), mode="bilinear", align_corners=False)[0, 0].double().numpy()
            pred = np.clip(1 / inv_up, 1e-3, 80.0)
            valid = (gt > 1e-3) & (gt < 80.0)
            for key, mask in [("all", valid)] + [(k, valid & np.isin(label, v)) for k, v in GROUPS.items()]:
                if not mask.any():
                    continue
                g, pr = gt[mask], pred[mask]
                ratio = np.maximum(g / pr, pr / g)
                sums[key] += [np.mean(np.abs(pr - g) / g), np.sqrt(np.mean((pr - g) ** 2)), np.mean(ratio < 1.25)]
                counts[key] += 1
    print(f"md2py {a.steps} steps, {time.time() - t_start:.0f} s; sequence {a.test}, {counts['all']} frames:")
    print("%-18s %8s %8s %8s" % ("", "abs_rel", "rmse", "d<1.25"))
    for key in sums:
        if counts[key]:
            m = sums[key] / counts[key]
            print("%-18s %8.3f %8.3f %8.3f" % (key, m[0], m[1], m[2]))


if __name__ == "__main__":
    main()
