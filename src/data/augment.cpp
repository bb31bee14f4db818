#include "fusiondepth/data/augment.h"

#include <torch/torch.h>

#include "fusiondepth/core/check.h"
#include "fusiondepth/geometry/camera.h"

namespace fd::data {

void AugmentOptions::Check() const {
  FD_CHECK_ARG(jitter_probability >= 0 && jitter_probability <= 1,
               "augment.jitter_probability must be in [0,1], got ", jitter_probability);
  FD_CHECK_ARG(flip_probability >= 0 && flip_probability <= 1,
               "augment.flip_probability must be in [0,1], got ", flip_probability);
  FD_CHECK_ARG(brightness >= 0 && brightness < 1 && contrast >= 0 && contrast < 1 && saturation >= 0 &&
                   saturation < 1,
               "augment.brightness/contrast/saturation must be in [0,1)");
  FD_CHECK_ARG(hue >= 0 && hue <= 0.5, "augment.hue must be in [0,0.5], got ", hue);
}

namespace {

// RGB [B,3,H,W] <-> HSV with h in [0,1).
torch::Tensor rgb_to_hsv(const torch::Tensor& rgb) {
  auto r = rgb.select(1, 0), g = rgb.select(1, 1), b = rgb.select(1, 2);
  auto maxc = std::get<0>(rgb.max(1)), minc = std::get<0>(rgb.min(1));
  auto v = maxc;
  auto delta = maxc - minc;
  auto s = torch::where(maxc > 0, delta / maxc.clamp_min(1e-12), torch::zeros_like(maxc));
  auto dsafe = delta.clamp_min(1e-12);
  auto rc = (maxc - r) / dsafe, gc = (maxc - g) / dsafe, bc = (maxc - b) / dsafe;
  auto h = torch::where(maxc == r, bc - gc, torch::where(maxc == g, 2.0 + rc - bc, 4.0 + gc - rc));
  h = torch::where(delta > 0, torch::remainder(h / 6.0, 1.0), torch::zeros_like(h));
  return torch::stack({h, s, v}, 1);
}

torch::Tensor hsv_to_rgb(const torch::Tensor& hsv) {
  auto h = hsv.select(1, 0), s = hsv.select(1, 1), v = hsv.select(1, 2);
  auto k = [&](double n) {
    auto kk = torch::remainder(n + h * 6.0, 6.0);
    return v - v * s * torch::clamp(torch::min(kk, 4.0 - kk), 0.0, 1.0);
  };
  return torch::stack({k(5), k(3), k(1)}, 1);
}

}  // namespace

torch::Tensor color_jitter(const torch::Tensor& images, const torch::Tensor& brightness,
                           const torch::Tensor& contrast, const torch::Tensor& saturation,
                           const torch::Tensor& hue) {
  auto view = [](const torch::Tensor& t) { return t.view({-1, 1, 1, 1}); };
  auto x = (images * view(brightness)).clamp(0, 1);
  auto gray = (0.299 * x.select(1, 0) + 0.587 * x.select(1, 1) + 0.114 * x.select(1, 2)).unsqueeze(1);
  auto mean = gray.mean({2, 3}, /*keepdim=*/true);
  x = (view(contrast) * x + (1 - view(contrast)) * mean).clamp(0, 1);
  gray = (0.299 * x.select(1, 0) + 0.587 * x.select(1, 1) + 0.114 * x.select(1, 2)).unsqueeze(1);
  x = (view(saturation) * x + (1 - view(saturation)) * gray).clamp(0, 1);
  auto hsv = rgb_to_hsv(x);
  auto h = torch::remainder(hsv.select(1, 0) + hue.view({-1, 1, 1}), 1.0);
  return hsv_to_rgb(torch::stack({h, hsv.select(1, 1), hsv.select(1, 2)}, 1)).clamp(0, 1);
}

AugmentedBatch augment(const Batch& batch, const AugmentOptions& options, Rng& rng) {
  const int64_t b = batch.size();
  AugmentedBatch out;
  out.batch = batch;
  out.flipped.assign(static_cast<size_t>(b), false);
  std::vector<int64_t> flip_rows;
  std::vector<float> bright(b, 1.f), contr(b, 1.f), satur(b, 1.f), hue(b, 0.f);
  bool any_jitter = false;
  for (int64_t i = 0; i < b; ++i) {
    if (rng.uniform() < options.flip_probability) {
      flip_rows.push_back(i);
      out.flipped[static_cast<size_t>(i)] = true;
    }
    if (rng.uniform() < options.jitter_probability) {
      any_jitter = true;
      bright[i] = static_cast<float>(rng.uniform(1 - options.brightness, 1 + options.brightness));
      contr[i] = static_cast<float>(rng.uniform(1 - options.contrast, 1 + options.contrast));
      satur[i] = static_cast<float>(rng.uniform(1 - options.saturation, 1 + options.saturation));
      hue[i] = static_cast<float>(rng.uniform(-options.hue, options.hue));
    }
  }
  if (!flip_rows.empty()) {
    auto rows = torch::tensor(flip_rows, torch::kLong).to(batch.K.device());
    const auto width = batch.images[0].size(3);
    for (auto& img : out.batch.images) {
      img = img.clone();
      img.index_put_({rows}, img.index({rows}).flip({3}));
    }
    out.batch.K = batch.K.clone();
    out.batch.K.index_put_({rows}, geometry::flip_intrinsics(batch.K.index({rows}), static_cast<int>(width)));
    out.batch.inv_K = torch::linalg_inv(out.batch.K.to(torch::kFloat64)).to(torch::kFloat32);
    // Mirroring x in every camera and in the world: P' = M P M with M = diag(-1, 1, 1, 1), so
    // relative poses become M src_from_tgt M.
    auto M = torch::diag(torch::tensor({-1.0, 1.0, 1.0, 1.0}, torch::kFloat64)).to(batch.K.device());
    for (auto& pose : out.batch.poses) {
      pose = pose.clone();
      pose.index_put_({rows}, torch::matmul(torch::matmul(M, pose.index({rows})), M));
    }
  }
  if (!any_jitter) {
    out.inputs = out.batch.images;
    return out;
  }
  auto dev = batch.images[0].device();
  auto bt = torch::tensor(bright).to(dev), ct = torch::tensor(contr).to(dev);
  auto st = torch::tensor(satur).to(dev), ht = torch::tensor(hue).to(dev);
  for (const auto& img : out.batch.images) out.inputs.push_back(color_jitter(img, bt, ct, st, ht));
  return out;
}

}  // namespace fd::data
