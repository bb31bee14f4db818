#!/usr/bin/env python3
"""Reference: Monodepth2's training step in Python (Debian's python3-torch + torchvision, the
same LibTorch 1.13), for scripts/bench.sh to compare with bench_train_step in the same run.

ResNet-18 depth encoder + Monodepth2 decoder (4 scales), separate ResNet-18 PoseNet on stacked
frame pairs, frames {0,-1,+1}, full-resolution photometric loss (0.85 SSIM + 0.15 L1) with
per-pixel minimum and auto-masking, edge-aware smoothness, Adam; prints the median img/s.
Written for this benchmark from Monodepth2's published code (its computation, not its text), in
two variants:

  --variant monodepth2 (default): the step as Monodepth2's trainer computes it (trainer.py
      generate_images_pred / compute_losses, layers.py, networks/): the identity reprojection
      loss, with its tie-breaking noise, once per scale; BackprojectDepth (K^-1 pix for every
      warp, homogeneous 4-row points) and Project3D (K T, [B,3,4] x [B,4,HW], normalisation by
      W-1, H-1); a pose decoder with 6 x 2 outputs of which frame 0 is used, and
      transformation_from_parameters; no uncertainty heads (Monodepth2 has none), and its
      decoder's concatenation at scale 0 (of one tensor: a copy); the per-scale images for the
      smoothness term come from the data loader, outside the step.
  --variant lean: what this script computed before (identity loss once per batch, 3x3 + t
      projection, the decoder's uncertainty heads run and left unused, 6 pose outputs).

  /usr/bin/python3 bench/monodepth2_step.py --height 96 --width 320 --batch 4 --steps 8
"""
import argparse
import time

import torch
import torch.nn as nn
import torch.nn.functional as F
import torchvision


class Encoder(nn.Module):
    def __init__(self, num_input_images=1):
        super().__init__()
        net = torchvision.models.resnet18(weights=None)
        if num_input_images > 1:
            net.conv1 = nn.Conv2d(3 * num_input_images, 64, 7, 2, 3, bias=False)
        self.net = net

    def forward(self, x):
        n = self.net
        x = (x - 0.45) / 0.225
        f0 = n.relu(n.bn1(n.conv1(x)))
        f1 = n.layer1(n.maxpool(f0))
        f2 = n.layer2(f1)
        f3 = n.layer3(f2)
        f4 = n.layer4(f3)
        return [f0, f1, f2, f3, f4]


def conv_block(cin, cout):
    return nn.Sequential(nn.ReflectionPad2d(1), nn.Conv2d(cin, cout, 3), nn.ELU(inplace=True))


class DepthDecoder(nn.Module):
    def __init__(self, enc=(64, 64, 128, 256, 512), dec=(16, 32, 64, 128, 256), uncertainty=True):
        super().__init__()
        self.uncertainty = uncertainty
        self.up0 = nn.ModuleList()
        self.up1 = nn.ModuleList()
        for i in range(4, -1, -1):
            cin = enc[-1] if i == 4 else dec[i + 1]
            self.up0.append(conv_block(cin, dec[i]))
            cin = dec[i] + (enc[i - 1] if i > 0 else 0)
            self.up1.append(conv_block(cin, dec[i]))
        self.disp = nn.ModuleList([nn.Sequential(nn.ReflectionPad2d(1), nn.Conv2d(dec[s], 1, 3)) for s in range(4)])
        if uncertainty:
            self.unc = nn.ModuleList([nn.Sequential(nn.ReflectionPad2d(1), nn.Conv2d(dec[s], 1, 3)) for s in range(4)])

    def forward(self, feats):
        x = feats[-1]
        disps = {}
        for k, i in enumerate(range(4, -1, -1)):
            x = F.interpolate(self.up0[k](x), scale_factor=2, mode="nearest")
            if i > 0:
                x = torch.cat([x, feats[i - 1]], 1)
            elif not self.uncertainty:  # the monodepth2 variant: its decoder concatenates [x] alone too
                x = torch.cat([x], 1)
            x = self.up1[k](x)
            if i < 4:
                disps[i] = torch.sigmoid(self.disp[i](x))
                if self.uncertainty:
                    self.unc[i](x)
        return [disps[s] for s in range(4)]


class PoseDecoder(nn.Module):
    def __init__(self, frames=1):
        super().__init__()
        self.frames = frames
        self.squeeze = nn.Conv2d(512, 256, 1)
        self.p0 = nn.Conv2d(256, 256, 3, 1, 1)
        self.p1 = nn.Conv2d(256, 256, 3, 1, 1)
        self.p2 = nn.Conv2d(256, 6 * frames, 1)

    def forward(self, f):
        x = F.relu(self.squeeze(f))
        x = F.relu(self.p0(x))
        x = F.relu(self.p1(x))
        x = self.p2(x).mean(3).mean(2) * 0.01
        if self.frames == 1:
            return x[:, :3], x[:, 3:]
        x = x.view(-1, self.frames, 1, 6)  # Monodepth2: [B, frames, 1, 6], frame 0 is used
        return x[..., :3], x[..., 3:]


def md2_pose(axisangle, translation, invert):
    """[B,1,3] axis-angle and translation -> [B,4,4], as Monodepth2's
    transformation_from_parameters computes it: a 4x4 rotation and a 4x4 translation matrix, each
    written entry by entry into a zero matrix, multiplied (R^T (-t) for past frames)."""
    b = axisangle.shape[0]
    angle = torch.norm(axisangle, 2, 2, True)
    u = axisangle / (angle + 1e-7)
    c, s = torch.cos(angle), torch.sin(angle)
    k = 1 - c
    ux, uy, uz = (u[..., i].unsqueeze(1) for i in range(3))
    entries = [[ux * ux * k + c, ux * uy * k - uz * s, uz * ux * k + uy * s],
               [ux * uy * k + uz * s, uy * uy * k + c, uy * uz * k - ux * s],
               [uz * ux * k - uy * s, uy * uz * k + ux * s, uz * uz * k + c]]
    R = torch.zeros((b, 4, 4))
    for i in range(3):
        for j in range(3):
            R[:, i, j] = torch.squeeze(entries[i][j])
    R[:, 3, 3] = 1
    t = translation.clone()
    if invert:
        R = R.transpose(1, 2)
        t = t * -1
    T = torch.zeros(b, 4, 4)
    for i in range(4):
        T[:, i, i] = 1
    T[:, :3, 3, None] = t.contiguous().view(-1, 3, 1)
    return torch.matmul(R, T) if invert else torch.matmul(T, R)


def rot_from_axisangle(v):
    angle = v.norm(dim=1, keepdim=True).clamp_min(1e-7)
    a = v / angle
    c, s = torch.cos(angle), torch.sin(angle)
    C = 1 - c
    x, y, z = a[:, 0:1], a[:, 1:2], a[:, 2:3]
    R = torch.cat([c + x * x * C, x * y * C - z * s, x * z * C + y * s,
                   y * x * C + z * s, c + y * y * C, y * z * C - x * s,
                   z * x * C - y * s, z * y * C + x * s, c + z * z * C], 1).view(-1, 3, 3)
    return R


def pose_matrix(aa, t, invert):
    R = rot_from_axisangle(aa)
    t = t.unsqueeze(2)
    if invert:
        R = R.transpose(1, 2)
        t = -R @ t
    T = torch.zeros(aa.shape[0], 4, 4)
    T[:, :3, :3] = R
    T[:, :3, 3:] = t
    T[:, 3, 3] = 1
    return T


def ssim(x, y):
    x, y = F.pad(x, (1, 1, 1, 1), mode="reflect"), F.pad(y, (1, 1, 1, 1), mode="reflect")
    mx, my = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sx = F.avg_pool2d(x * x, 3, 1) - mx ** 2
    sy = F.avg_pool2d(y * y, 3, 1) - my ** 2
    sxy = F.avg_pool2d(x * y, 3, 1) - mx * my
    n = (2 * mx * my + 1e-4) * (2 * sxy + 9e-4)
    d = (mx ** 2 + my ** 2 + 1e-4) * (sx + sy + 9e-4)
    return torch.clamp((1 - n / d) / 2, 0, 1)


def photometric(a, b):
    return 0.85 * ssim(a, b).mean(1, True) + 0.15 * (a - b).abs().mean(1, True)


def smooth(disp, img):
    gx = (disp[:, :, :, :-1] - disp[:, :, :, 1:]).abs() * torch.exp(-(img[:, :, :, :-1] - img[:, :, :, 1:]).abs().mean(1, True))
    gy = (disp[:, :, :-1] - disp[:, :, 1:]).abs() * torch.exp(-(img[:, :, :-1] - img[:, :, 1:]).abs().mean(1, True))
    return gx.mean() + gy.mean()


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--height", type=int, default=96)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--steps", type=int, default=8)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--variant", choices=["monodepth2", "lean"], default="monodepth2")
    p.add_argument("--profile", type=int, default=0, help="N > 0: one more step under the profiler, top N ops")
    a = p.parse_args()
    import os
    torch.set_num_threads(a.threads or len(os.sched_getaffinity(0)))
    torch.manual_seed(0)
    h, w, b = a.height, a.width, a.batch
    md2 = a.variant == "monodepth2"
    enc, dec = Encoder(), DepthDecoder(uncertainty=not md2)
    penc, pdec = Encoder(2), PoseDecoder(frames=2 if md2 else 1)
    params = list(enc.parameters()) + list(dec.parameters()) + list(penc.parameters()) + list(pdec.parameters())
    opt = torch.optim.Adam(params, 1e-4)
    K = torch.tensor([[0.58 * w, 0, 0.5 * w, 0], [0, 1.92 * h, 0.5 * h, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]).expand(b, 4, 4)
    inv_K = torch.inverse(K)
    imgs = [torch.rand(b, 3, h, w) for _ in range(3)]
    # Monodepth2's data loader provides the target at every scale (for the smoothness term).
    scaled = [imgs[0]] + [F.interpolate(imgs[0], [h // 2 ** s, w // 2 ** s], mode="area") for s in range(1, 4)]
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    pix = torch.stack([xs.flatten(), ys.flatten(), torch.ones(h * w)], 0).unsqueeze(0).expand(b, 3, h * w)
    ones = torch.ones(b, 1, h * w)

    def one_step():
        opt.zero_grad()
        disps = dec(enc(imgs[0]))
        poses = {}
        for f, src in ((-1, imgs[1]), (1, imgs[2])):
            pair = torch.cat([src, imgs[0]], 1) if f < 0 else torch.cat([imgs[0], src], 1)
            aa, t = pdec(penc(pair)[-1])
            poses[f] = md2_pose(aa[:, 0], t[:, 0], f < 0) if md2 else pose_matrix(aa, t, f < 0)
        if not md2:
            identity = torch.cat([photometric(imgs[1], imgs[0]), photometric(imgs[2], imgs[0])], 1)
            identity = identity + torch.randn_like(identity) * 1e-5
        total = 0
        for s in range(4):
            d = F.interpolate(disps[s], [h, w], mode="bilinear", align_corners=False)
            depth = 1 / (0.01 + (10 - 0.01) * d)
            errs = []
            if md2:
                # BackprojectDepth and Project3D, for every warp.
                for f, src in ((-1, imgs[1]), (1, imgs[2])):
                    cam = torch.cat([depth.view(b, 1, -1) * (inv_K[:, :3, :3] @ pix), ones], 1)
                    q = (K @ poses[f])[:, :3, :] @ cam
                    xy = (q[:, :2, :] / (q[:, 2, :].unsqueeze(1) + 1e-7)).view(b, 2, h, w).permute(0, 2, 3, 1)
                    xy[..., 0] /= w - 1
                    xy[..., 1] /= h - 1
                    warped = F.grid_sample(src, (xy - 0.5) * 2, padding_mode="border", align_corners=False)
                    errs.append(photometric(warped, imgs[0]))
                identity = torch.cat([photometric(imgs[1], imgs[0]), photometric(imgs[2], imgs[0])], 1)
                identity = identity + torch.randn(identity.shape) * 1e-5
            else:
                cam = (inv_K[:, :3, :3] @ pix) * depth.view(b, 1, -1)
                for f, src in ((-1, imgs[1]), (1, imgs[2])):
                    P = (K @ poses[f])[:, :3]
                    q = P[:, :, :3] @ cam + P[:, :, 3:]
                    xy = q[:, :2] / (q[:, 2:3] + 1e-7)
                    xy = xy.view(b, 2, h, w).permute(0, 2, 3, 1)
                    grid = torch.stack([(2 * xy[..., 0] + 1) / w - 1, (2 * xy[..., 1] + 1) / h - 1], -1)
                    warped = F.grid_sample(src, grid, padding_mode="border", align_corners=False)
                    errs.append(photometric(warped, imgs[0]))
            to_optimise, idxs = torch.cat([identity, torch.cat(errs, 1)], 1).min(1)
            if md2:
                (idxs > identity.shape[1] - 1).float()  # Monodepth2's identity_selection output
            loss = to_optimise.mean()
            img_s = scaled[s] if md2 else (F.avg_pool2d(imgs[0], 2 ** s) if s > 0 else imgs[0])
            mean = disps[s].mean(2, True).mean(3, True) if md2 else disps[s].mean((2, 3), True)
            nd = disps[s] / (mean + 1e-7)
            total = total + loss + 1e-3 / 2 ** s * smooth(nd, img_s)
        (total / 4).backward()
        opt.step()

    times = []
    for step in range(a.warmup + a.steps):
        t0 = time.perf_counter()
        one_step()
        if step >= a.warmup:
            times.append(time.perf_counter() - t0)
    times.sort()
    print("python train step %dx%d batch %d threads %d (%s): %.3f img/s (median of %d steps)"
          % (h, w, b, torch.get_num_threads(), a.variant, b / times[len(times) // 2], a.steps))
    if a.profile:
        # Self time per operator, as bench_train_step --profile prints it, and the convolutions' share.
        t0 = time.perf_counter()
        with torch.autograd.profiler.profile() as prof:
            one_step()
        wall = time.perf_counter() - t0
        rows = sorted(prof.key_averages(), key=lambda e: -e.self_cpu_time_total)
        total = sum(e.self_cpu_time_total for e in rows) / 1e3
        conv = sum(e.self_cpu_time_total for e in rows if "convolution" in e.key) / 1e3
        print("python profile of one step (%.0f ms wall; %.0f ms in operators, convolutions %.0f ms = %.0f %%, "
              "the rest %.0f ms):" % (1e3 * wall, total, conv, 100 * conv / max(total, 1e-9), total - conv))
        for e in rows[:a.profile]:
            print("  %6.1f ms %5.1f %%  %6d calls  %s" % (e.self_cpu_time_total / 1e3,
                                                       100 * e.self_cpu_time_total / 1e3 / max(total, 1e-9),
                                                       e.count, e.key))


if __name__ == "__main__":
    main()
