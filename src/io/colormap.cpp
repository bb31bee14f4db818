#include "fusiondepth/io/colormap.h"

#include <torch/torch.h>

#include "fusiondepth/io/image.h"

namespace fd::io {

namespace {

// matplotlib's colour maps (public domain, CC0), sampled at i/32 for i = 0..32.
constexpr float kMagma[33][3] = {
    {0.0015f, 0.0005f, 0.0139f}, {0.0137f, 0.0118f, 0.0687f}, {0.0396f, 0.0311f, 0.1335f},
    {0.0743f, 0.0520f, 0.2027f}, {0.1131f, 0.0655f, 0.2768f}, {0.1590f, 0.0684f, 0.3527f},
    {0.2117f, 0.0620f, 0.4186f}, {0.2654f, 0.0602f, 0.4618f}, {0.3167f, 0.0717f, 0.4854f},
    {0.3660f, 0.0903f, 0.4980f}, {0.4147f, 0.1104f, 0.5047f}, {0.4635f, 0.1299f, 0.5077f},
    {0.5128f, 0.1482f, 0.5076f}, {0.5629f, 0.1654f, 0.5047f}, {0.6136f, 0.1818f, 0.4985f},
    {0.6649f, 0.1981f, 0.4888f}, {0.7164f, 0.2150f, 0.4753f}, {0.7674f, 0.2337f, 0.4578f},
    {0.8169f, 0.2559f, 0.4365f}, {0.8633f, 0.2837f, 0.4124f}, {0.9043f, 0.3196f, 0.3881f},
    {0.9372f, 0.3649f, 0.3686f}, {0.9609f, 0.4183f, 0.3596f}, {0.9767f, 0.4762f, 0.3645f},
    {0.9867f, 0.5356f, 0.3822f}, {0.9928f, 0.5949f, 0.4103f}, {0.9961f, 0.6537f, 0.4462f},
    {0.9973f, 0.7118f, 0.4882f}, {0.9969f, 0.7696f, 0.5349f}, {0.9951f, 0.8271f, 0.5857f},
    {0.9924f, 0.8843f, 0.6401f}, {0.9894f, 0.9415f, 0.6975f}, {0.9871f, 0.9914f, 0.7495f}};
constexpr float kViridis[33][3] = {
    {0.2670f, 0.0049f, 0.3294f}, {0.2770f, 0.0503f, 0.3757f}, {0.2823f, 0.0950f, 0.4173f},
    {0.2829f, 0.1359f, 0.4534f}, {0.2788f, 0.1755f, 0.4834f}, {0.2706f, 0.2141f, 0.5071f},
    {0.2590f, 0.2515f, 0.5247f}, {0.2450f, 0.2877f, 0.5373f}, {0.2297f, 0.3224f, 0.5457f},
    {0.2143f, 0.3556f, 0.5512f}, {0.1994f, 0.3876f, 0.5546f}, {0.1856f, 0.4186f, 0.5568f},
    {0.1727f, 0.4488f, 0.5579f}, {0.1607f, 0.4785f, 0.5581f}, {0.1490f, 0.5081f, 0.5573f},
    {0.1378f, 0.5375f, 0.5549f}, {0.1276f, 0.5669f, 0.5506f}, {0.1206f, 0.5964f, 0.5436f},
    {0.1206f, 0.6258f, 0.5335f}, {0.1323f, 0.6550f, 0.5197f}, {0.1579f, 0.6838f, 0.5017f},
    {0.1966f, 0.7118f, 0.4792f}, {0.2461f, 0.7389f, 0.4520f}, {0.3041f, 0.7647f, 0.4199f},
    {0.3692f, 0.7889f, 0.3829f}, {0.4401f, 0.8111f, 0.3410f}, {0.5160f, 0.8312f, 0.2943f},
    {0.5958f, 0.8487f, 0.2433f}, {0.6785f, 0.8637f, 0.1895f}, {0.7624f, 0.8764f, 0.1371f},
    {0.8456f, 0.8873f, 0.0997f}, {0.9261f, 0.8973f, 0.1041f}, {0.9932f, 0.9062f, 0.1439f}};

}  // namespace

torch::Tensor apply_colormap(const torch::Tensor& value, double vmin, double vmax, Colormap map) {
  TORCH_CHECK(value.dim() == 2, "apply_colormap expects [H,W], got ", value.sizes());
  const auto& table = map == Colormap::kMagma ? kMagma : kViridis;
  auto lut = torch::from_blob(const_cast<float*>(&table[0][0]), {33, 3}, torch::kFloat32).clone();
  auto v = value.detach().to(torch::kCPU, torch::kFloat32);
  auto finite = torch::isfinite(v);
  const double range = vmax > vmin ? vmax - vmin : 1.0;
  auto x = ((torch::where(finite, v, torch::zeros_like(v)) - vmin) / range).clamp(0, 1) * 32.0;
  auto i0 = x.floor().clamp(0, 31).to(torch::kLong);
  auto frac = (x - i0.to(torch::kFloat32)).unsqueeze(-1);
  auto c0 = lut.index_select(0, i0.flatten()).view({v.size(0), v.size(1), 3});
  auto c1 = lut.index_select(0, (i0 + 1).flatten()).view({v.size(0), v.size(1), 3});
  auto rgb = (c0 * (1 - frac) + c1 * frac) * finite.unsqueeze(-1);
  return rgb.permute({2, 0, 1}).contiguous();
}

double inverse_depth_scale(const torch::Tensor& depth) {
  auto d = depth.detach().to(torch::kCPU, torch::kFloat32);
  auto valid = torch::isfinite(d) & (d > 0);
  if (!valid.any().item<bool>()) return 1.0;
  auto values = 1.0 / d.masked_select(valid).clamp_min(1e-6);
  const double vmax = torch::quantile(values, 0.95).item<double>();
  return vmax > 0 ? vmax : values.max().item<double>() + 1e-6;
}

torch::Tensor colorize_depth(const torch::Tensor& depth, double max_inv_depth) {
  TORCH_CHECK(depth.dim() == 2, "colorize_depth expects [H,W], got ", depth.sizes());
  auto d = depth.detach().to(torch::kCPU, torch::kFloat32);
  auto valid = torch::isfinite(d) & (d > 0);
  auto disp = torch::where(valid, 1.0 / d.clamp_min(1e-6), torch::zeros_like(d));
  const double vmax = max_inv_depth > 0 ? max_inv_depth : inverse_depth_scale(d);
  auto rgb = apply_colormap(disp, 0.0, vmax, Colormap::kMagma);
  return rgb * valid.unsqueeze(0);
}

void write_depth_preview(const std::string& path, const torch::Tensor& depth) {
  write_rgb(path, colorize_depth(depth));
}

}  // namespace fd::io
