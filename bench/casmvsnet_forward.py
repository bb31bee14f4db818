#!/usr/bin/env python3
"""Reference: Cascade MVSNet's forward in Python (Debian's python3-torch, the same LibTorch 1.13),
for scripts/bench.sh to compare with bench_fusion's C++ forward in the same run, on the same
weights and inputs.

`bench_fusion --export-mvs FILE` writes the C++ network's parameters and buffers, its options,
the inputs at 96x320 and 192x640 (reference + 2 sources, K, src_from_ref), the outputs of each
stage and the C++ forward's median time, as one dict of tensors (torch::pickle_save). This
script builds the network from the published CasMVSNet architecture (Gu et al., "Cascade Cost
Volume for High-Resolution Multi-View Stereo and Stereo Matching", CVPR 2020; its code's
computation, not its text), loads the same weights, runs the same inputs, compares the outputs
and times the forward:

  - FeatureNet: conv0 (full resolution, 8 channels), conv1 (1/2, 16), conv2 (1/4, 32), an FPN
    with nearest x2 upsampling, inner1/inner2 lateral 1x1 convolutions, out1/out2/out3 heads;
    each view's pyramid computed in a loop over the views, as CasMVSNet's forward does;
  - per stage: homography warp of each source onto the hypothesis planes (CasMVSNet's
    homo_warping: K_src T K_ref^-1, rotation times the pixel grid, times the depths, plus the
    translation, divided by z, grid_sample bilinear with zero padding), the variance over views
    accumulated in place (CasMVSNet's `volume_sum += warped` / `warped.pow_(2)` at test time),
    CostRegNet (a 3D U-Net 8-16-32-64 with stride-2 transposed convolutions and additive skips),
    softmax over the hypotheses, depth regression, and CasMVSNet's 4-bin photometric
    confidence (its avg_pool3d of the padded probability volume, gathered at the expected index);
  - stages 2 and 3 sample around the previous stage's depth, bilinearly upsampled.

Where FusionDepth departs from CasMVSNet, this reference computes what FusionDepth computes, so
that the outputs can be compared: images normalised per image; hypotheses uniform in inverse
depth over [depth_min, depth_max] and centred on the previous depth (CasMVSNet starts d/2
intervals below it), shifted to stay in range; grid_sample with align_corners=False and its pixel
convention (x + 0.5) / W * 2 - 1; points with z <= 1e-6 in the source camera sampled as zero;
the entropy uncertainty head of the FusionDepth paper (eq. 5); parameter names as the C++
network's state dict.

  /usr/bin/python3 bench/casmvsnet_forward.py FILE [--reps 5] [--threads T (0: all cores)]
"""
import argparse
import math
import os
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


def conv_bn_relu_2d(cin, cout, kernel, stride):
    return [nn.Conv2d(cin, cout, kernel, stride, kernel // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU()]


class FeatureNet(nn.Module):
    def __init__(self, base):
        super().__init__()
        b1, b2, b4 = base, 2 * base, 4 * base
        self.conv0 = nn.Sequential(*conv_bn_relu_2d(3, b1, 3, 1), *conv_bn_relu_2d(b1, b1, 3, 1))
        self.conv1 = nn.Sequential(*conv_bn_relu_2d(b1, b2, 5, 2), *conv_bn_relu_2d(b2, b2, 3, 1),
                                   *conv_bn_relu_2d(b2, b2, 3, 1))
        self.conv2 = nn.Sequential(*conv_bn_relu_2d(b2, b4, 5, 2), *conv_bn_relu_2d(b4, b4, 3, 1),
                                   *conv_bn_relu_2d(b4, b4, 3, 1))
        self.out1 = nn.Conv2d(b4, b4, 1, bias=False)
        self.inner1 = nn.Conv2d(b2, b4, 1, bias=True)
        self.inner2 = nn.Conv2d(b1, b4, 1, bias=True)
        self.out2 = nn.Conv2d(b4, b2, 3, padding=1, bias=False)
        self.out3 = nn.Conv2d(b4, b1, 3, padding=1, bias=False)

    def forward(self, x):
        c0 = self.conv0(x)
        c1 = self.conv1(c0)
        c2 = self.conv2(c1)
        out = [self.out1(c2)]
        intra = F.interpolate(c2, scale_factor=2, mode="nearest") + self.inner1(c1)
        out.append(self.out2(intra))
        intra = F.interpolate(intra, scale_factor=2, mode="nearest") + self.inner2(c0)
        out.append(self.out3(intra))
        return out


def conv_bn_relu_3d(cin, cout, stride):
    return nn.Sequential(nn.Conv3d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm3d(cout), nn.ReLU())


class CostRegNet(nn.Module):
    def __init__(self, cin):
        super().__init__()
        self.conv0 = conv_bn_relu_3d(cin, 8, 1)
        self.conv1 = conv_bn_relu_3d(8, 16, 2)
        self.conv2 = conv_bn_relu_3d(16, 16, 1)
        self.conv3 = conv_bn_relu_3d(16, 32, 2)
        self.conv4 = conv_bn_relu_3d(32, 32, 1)
        self.conv5 = conv_bn_relu_3d(32, 64, 2)
        self.conv6 = conv_bn_relu_3d(64, 64, 1)
        # CasMVSNet's Deconv3d: stride 2, padding 1, output_padding 1 (even sizes double).
        self.up7 = nn.ConvTranspose3d(64, 32, 3, 2, 1, output_padding=1, bias=False)
        self.bn7 = nn.BatchNorm3d(32)
        self.up9 = nn.ConvTranspose3d(32, 16, 3, 2, 1, output_padding=1, bias=False)
        self.bn9 = nn.BatchNorm3d(16)
        self.up11 = nn.ConvTranspose3d(16, 8, 3, 2, 1, output_padding=1, bias=False)
        self.bn11 = nn.BatchNorm3d(8)
        self.prob = nn.Conv3d(8, 1, 3, 1, 1, bias=False)

    def forward(self, x):
        c0 = self.conv0(x)
        c2 = self.conv2(self.conv1(c0))
        c4 = self.conv4(self.conv3(c2))
        x = self.conv6(self.conv5(c4))
        x = c4 + F.relu(self.bn7(self.up7(x)))
        x = c2 + F.relu(self.bn9(self.up9(x)))
        x = c0 + F.relu(self.bn11(self.up11(x)))
        return self.prob(x)


class UncertaintyHead(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(1, 8, 3, padding=1)
        self.conv2 = nn.Conv2d(8, 8, 3, padding=1)
        self.conv3 = nn.Conv2d(8, 1, 3, padding=1)

    def forward(self, entropy):
        return self.conv3(F.relu(self.conv2(F.relu(self.conv1(entropy)))))


def scale_intrinsics(K, sx, sy):
    K = K.clone()
    K[:, 0, 0] *= sx
    K[:, 1, 1] *= sy
    K[:, 0, 2] = (K[:, 0, 2] + 0.5) * sx - 0.5
    K[:, 1, 2] = (K[:, 1, 2] + 0.5) * sy - 0.5
    return K


def homo_warping(src_fea, K, src_from_ref, depth_values):
    """src_fea [B,C,H,W], K [B,4,4] at (H,W), depth_values [B,D,H,W] -> [B,C,D,H,W]."""
    batch, channels, height, width = src_fea.shape
    num_depth = depth_values.shape[1]
    with torch.no_grad():
        proj = (K.double() @ src_from_ref.double() @ torch.linalg.inv(K.double())).float()
        rot, trans = proj[:, :3, :3], proj[:, :3, 3:4]
        y, x = torch.meshgrid(torch.arange(height, dtype=torch.float32),
                              torch.arange(width, dtype=torch.float32), indexing="ij")
        xyz = torch.stack((x.reshape(-1), y.reshape(-1), torch.ones(height * width)))  # [3,HW]
        rot_xyz = torch.matmul(rot, xyz)  # [B,3,HW]
        rot_depth_xyz = rot_xyz.unsqueeze(2) * depth_values.view(batch, 1, num_depth, -1)
        proj_xyz = rot_depth_xyz + trans.view(batch, 3, 1, 1)  # [B,3,D,HW]
        z = proj_xyz[:, 2]
        in_front = z > 1e-6
        proj_xy = proj_xyz[:, :2] / torch.where(in_front, z, torch.ones_like(z)).unsqueeze(1)
        gx = (2 * proj_xy[:, 0] + 1) / width - 1
        gy = (2 * proj_xy[:, 1] + 1) / height - 1
        grid = torch.stack((gx, gy), dim=3).clamp(-2, 2)  # [B,D,HW,2]
        grid = torch.where(in_front.unsqueeze(-1), grid, torch.full_like(grid, -2.0))
    warped = F.grid_sample(src_fea, grid.view(batch, num_depth * height, width, 2), mode="bilinear",
                           padding_mode="zeros", align_corners=False)
    return warped.view(batch, channels, num_depth, height, width)


class CascadeMvsNet(nn.Module):
    def __init__(self, num_depths, interval_ratios, depth_min, depth_max, base, uncertainty):
        super().__init__()
        self.num_depths, self.interval_ratios = num_depths, interval_ratios
        self.depth_min, self.depth_max = depth_min, depth_max
        self.feature = FeatureNet(base)
        channels = [4 * base, 2 * base, base]
        for k in range(len(num_depths)):
            setattr(self, f"cost_reg_{k}", CostRegNet(channels[k]))
            if uncertainty:
                setattr(self, f"uncertainty_{k}", UncertaintyHead())
        self.uncertainty = uncertainty

    def initial_hypotheses(self, b, d, h, w):
        values = torch.linspace(1 / self.depth_min, 1 / self.depth_max, d, dtype=torch.float64).reciprocal()
        values = values.clamp(self.depth_min, self.depth_max).float()
        return values.view(1, d, 1, 1).expand(b, d, h, w).contiguous()

    def hypotheses_around(self, prev, d, interval):
        lo, hi = 1 / self.depth_max, 1 / self.depth_min
        step = min(interval, (hi - lo) / (d - 1))
        span = step * (d - 1)
        centre = prev.clamp(self.depth_min, self.depth_max).reciprocal()
        start = (centre - 0.5 * span).clamp(lo, max(lo, hi - span))
        offsets = torch.arange(d, dtype=prev.dtype).view(1, d, 1, 1) * step
        return ((start + span) - offsets).reciprocal().clamp(self.depth_min, self.depth_max).contiguous()

    def forward(self, imgs, K, src_from_ref):
        """imgs: list of [B,3,H,W] (reference first); K [B,4,4]; src_from_ref: list of [B,4,4]."""
        H, W = imgs[0].shape[2:]
        features = []
        for img in imgs:  # CasMVSNet: one pyramid per view
            flat = img.flatten(1)
            mean = flat.mean(1, keepdim=True)
            std = (flat - mean).pow(2).mean(1, keepdim=True).sqrt()
            features.append(self.feature(((flat - mean) / (std + 1e-8)).view_as(img)))
        num_views = len(imgs)
        inverse_range = 1 / self.depth_min - 1 / self.depth_max
        outputs, depth = [], None
        for k, num_depth in enumerate(self.num_depths):
            feats = [f[k] for f in features]
            b, _, h, w = feats[0].shape
            K_k = scale_intrinsics(K, w / W, h / H)
            if k == 0:
                depth_values = self.initial_hypotheses(b, num_depth, h, w)
            else:
                prev = F.interpolate(depth, [h, w], mode="bilinear", align_corners=False)
                depth_values = self.hypotheses_around(prev, num_depth,
                                                      inverse_range / 192 * self.interval_ratios[k])
            ref_volume = feats[0].unsqueeze(2).repeat(1, 1, num_depth, 1, 1)
            volume_sum = ref_volume
            volume_sq_sum = ref_volume ** 2
            del ref_volume
            for src_fea, pose in zip(feats[1:], src_from_ref):
                warped = homo_warping(src_fea, K_k, pose, depth_values)
                volume_sum += warped
                volume_sq_sum += warped.pow_(2)
                del warped
            variance = volume_sq_sum.div_(num_views).sub_(volume_sum.div_(num_views).pow_(2))
            del volume_sum, volume_sq_sum
            cost = getattr(self, f"cost_reg_{k}")(variance).squeeze(1)
            prob = F.softmax(cost, dim=1)
            depth = torch.sum(prob * depth_values, 1, keepdim=True)
            entropy = -(prob * prob.clamp_min(1e-12).log()).sum(1, keepdim=True)
            log_var = getattr(self, f"uncertainty_{k}")(entropy) if self.uncertainty else None
            with torch.no_grad():
                sum4 = 4 * F.avg_pool3d(F.pad(prob.unsqueeze(1), pad=(0, 0, 0, 0, 1, 2)), (4, 1, 1), stride=1,
                                        padding=0).squeeze(1)
                index = torch.sum(prob * torch.arange(num_depth, dtype=prob.dtype).view(1, -1, 1, 1), 1).long()
                confidence = torch.gather(sum4, 1, index.clamp(0, num_depth - 1).unsqueeze(1))
            outputs.append({"depth": depth, "log_var": log_var, "confidence": confidence})
        return outputs


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("reference", help="file written by bench_fusion --export-mvs")
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--threads", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads or len(os.sched_getaffinity(0)))
    ref = torch.load(args.reference)
    num_depths = ref["options/num_depths"].tolist()
    net = CascadeMvsNet(num_depths, ref["options/interval_ratios"].tolist(),
                        float(ref["options/depth_range"][0]), float(ref["options/depth_range"][1]),
                        int(ref["options/base_channels"]), bool(ref["options/uncertainty"]))
    params = {k[len("param/"):]: v for k, v in ref.items() if k.startswith("param/")}
    net.load_state_dict(params, strict=True)  # every name and shape as the C++ network's
    net.eval()
    print(f"casmvsnet_forward.py: {torch.get_num_threads()} threads, medians of {args.reps} repetitions")
    mismatch = False
    sizes = sorted({k.split("/")[0] for k in ref if k.endswith("/ref")}, key=lambda s: int(s.split("x")[0]))
    for size in sizes:
        imgs = [ref[f"{size}/ref"], ref[f"{size}/src0"], ref[f"{size}/src1"]]
        poses = [ref[f"{size}/pose0"], ref[f"{size}/pose1"]]
        K = ref[f"{size}/K"]
        with torch.no_grad():
            out = net(imgs, K, poses)
            times = []
            for _ in range(args.reps):
                t0 = time.perf_counter()
                net(imgs, K, poses)
                times.append(time.perf_counter() - t0)
        py = sorted(times)[len(times) // 2]
        cpp = float(ref[f"{size}/seconds"])
        diffs = []
        for k in range(len(num_depths)):
            for name in ("depth", "log_var", "confidence"):
                key = f"{size}/{name}_{k}"
                if key in ref and out[k][name] is not None:
                    a, b = out[k][name], ref[key]
                    rel = ((a - b).abs() / b.abs().clamp_min(1e-6)).max().item() if name == "depth" else math.nan
                    diffs.append((f"{name}_{k}", (a - b).abs().max().item(), rel))
        worst = max(d[1] for d in diffs if d[0].startswith("depth"))
        # float32 tolerance: the two compute the same sums in different orders.
        mismatch |= max(d[2] for d in diffs if d[0].startswith("depth")) > 1e-4
        print(f"MVSNet forward (ref + 2 sources, {num_depths} hypotheses), {size}: Python reference "
              f"{1e3 * py:.1f} ms, C++ {1e3 * cpp:.1f} ms: ratio {py / cpp:.2f}x (target >= 1.5x); "
              f"max |depth difference| {worst:.2e} m")
        print("  outputs, max |C++ - Python| (depth: m, and relative): " +
              ", ".join(f"{n} {a:.1e}" + (f" ({r:.1e})" if not math.isnan(r) else "") for n, a, r in diffs))
    if mismatch:
        raise SystemExit("casmvsnet_forward.py: the C++ and Python depths differ by more than 1e-4 (relative)")


if __name__ == "__main__":
    main()
