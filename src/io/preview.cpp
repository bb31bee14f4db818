#include "fusiondepth/io/preview.h"

#include <opencv2/imgproc.hpp>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "fusiondepth/core/check.h"
#include "mat.h"

namespace fd::io {
namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kFontScale = 0.4;

cv::Size text_size(const std::string& text) {
  int baseline = 0;
  return cv::getTextSize(text, kFont, kFontScale, 1, &baseline);
}

// The label on a dark, half-transparent box in the panel's top-left corner.
void draw_label(cv::Mat& bgr, const std::string& label) {
  if (label.empty()) return;
  const cv::Size size = text_size(label);
  const cv::Rect box(0, 0, std::min(bgr.cols, size.width + 8), std::min(bgr.rows, size.height + 8));
  cv::Mat roi = bgr(box);
  cv::Mat dark(roi.size(), roi.type(), cv::Scalar(0, 0, 0));
  cv::addWeighted(roi, 0.4, dark, 0.6, 0.0, roi);
  cv::putText(bgr, label, cv::Point(4, size.height + 3), kFont, kFontScale, cv::Scalar(255, 255, 255), 1,
              cv::LINE_AA);
}

std::string tick_text(double v) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%g", v);
  return buffer;
}

// Nice round steps (1, 2, 5 x 10^k) giving about four ticks over [lo, hi].
double nice_step(double lo, double hi) {
  const double raw = (hi - lo) / 4;
  const double power = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0}) {
    if (m * power >= raw) return m * power;
  }
  return 10 * power;
}

// A colour bar `width` x kBarHeight: its title, the gradient, and ticks that do not overlap.
cv::Mat draw_bar(const ColourScale& s, int width) {
  cv::Mat bar(PreviewSheet::kBarHeight, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Size title = text_size(s.title);
  const int left = std::min(width / 3, title.width + 8), right = 6;
  cv::putText(bar, s.title, cv::Point(3, 16), kFont, kFontScale, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  const int span = width - left - right;
  if (span < 8) return bar;
  // The gradient: the map sampled at each column.
  const auto ramp = torch::linspace(0.0, 1.0, span, torch::kFloat32).unsqueeze(0).expand({10, span}).contiguous();
  cv::Mat gradient = detail::rgb_tensor_to_bgr(apply_colormap(ramp, 0.0, 1.0, s.map));
  gradient.copyTo(bar(cv::Rect(left, 6, span, 10)));
  cv::rectangle(bar, cv::Rect(left, 6, span, 10), cv::Scalar(0, 0, 0), 1);
  // Ticks: position t in [0, 1] along the gradient.
  std::vector<std::pair<double, std::string>> ticks;
  if (s.inverse_depth) {
    for (double d : {0.5, 1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 50.0, 80.0, 120.0, 200.0, 500.0}) {
      const double t = (1.0 / d) / s.vmax;
      if (t > 0.03 && t <= 1.0) ticks.push_back({t, tick_text(d)});
    }
    std::reverse(ticks.begin(), ticks.end());  // near (right) first: they are the sparse ones
  } else if (s.vmax > s.vmin && std::isfinite(s.vmin) && std::isfinite(s.vmax)) {
    const double step = nice_step(s.vmin, s.vmax);
    for (double v = std::ceil(s.vmin / step) * step; v <= s.vmax + 1e-9 * step; v += step) {
      ticks.push_back({(v - s.vmin) / (s.vmax - s.vmin), tick_text(std::abs(v) < 1e-9 * step ? 0.0 : v)});
    }
  }
  std::vector<std::pair<int, int>> taken;  // x ranges of the tick texts drawn
  for (const auto& [t, text] : ticks) {
    const int x = left + static_cast<int>(std::lround(t * (span - 1)));
    const cv::Size size = text_size(text);
    const int x0 = std::clamp(x - size.width / 2, 0, width - size.width);
    const bool free = std::none_of(taken.begin(), taken.end(), [&](const auto& r) {
      return x0 < r.second + 6 && x0 + size.width + 6 > r.first;
    });
    if (!free || x0 < title.width + 6) continue;
    taken.push_back({x0, x0 + size.width});
    cv::line(bar, cv::Point(x, 16), cv::Point(x, 20), cv::Scalar(0, 0, 0), 1);
    cv::putText(bar, text, cv::Point(x0, 33), kFont, kFontScale, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  return bar;
}

torch::Tensor to_tensor(const cv::Mat& bgr) { return detail::bgr_to_rgb_tensor(bgr, 0, 0); }

}  // namespace

bool ColourScale::operator==(const ColourScale& o) const {
  return title == o.title && map == o.map && vmin == o.vmin && vmax == o.vmax && inverse_depth == o.inverse_depth;
}

ColourScale depth_scale(double max_inv_depth) {
  ColourScale s;
  s.title = "depth (m)";
  s.map = Colormap::kMagma;
  s.vmin = 0;
  s.vmax = max_inv_depth;
  s.inverse_depth = true;
  return s;
}

ColourScale value_scale(const std::string& title, double vmin, double vmax, Colormap map) {
  ColourScale s;
  s.title = title;
  s.map = map;
  s.vmin = vmin;
  s.vmax = vmax;
  return s;
}

void PreviewSheet::add(const std::string& label, const torch::Tensor& rgb) {
  TORCH_CHECK(rgb.dim() == 3 && rgb.size(0) == 3, "preview panel '", label, "': expected [3,H,W], got ", rgb.sizes());
  panels_.push_back({label, rgb, false, {}});
}

void PreviewSheet::add(const std::string& label, const torch::Tensor& rgb, const ColourScale& scale) {
  add(label, rgb);
  panels_.back().has_scale = true;
  panels_.back().scale = scale;
}

torch::Tensor PreviewSheet::image() const {
  FD_CHECK_ARG(!panels_.empty(), "preview sheet without panels");
  std::vector<cv::Mat> mats;
  for (const auto& p : panels_) {
    cv::Mat bgr = detail::rgb_tensor_to_bgr(p.rgb);
    const cv::Mat& first = mats.empty() ? bgr : mats.front();
    FD_CHECK_ARG(side_by_side_ ? bgr.rows == first.rows : bgr.cols == first.cols, "preview panel '", p.label,
                 "' is ", bgr.cols, "x", bgr.rows, ", the first ", first.cols, "x", first.rows);
    draw_label(bgr, p.label);
    mats.push_back(bgr);
  }
  const bool any_scale = std::any_of(panels_.begin(), panels_.end(), [](const Panel& p) { return p.has_scale; });
  cv::Mat sheet;
  if (side_by_side_) {
    cv::hconcat(mats, sheet);
    if (any_scale) {
      std::vector<cv::Mat> bars;
      for (size_t i = 0; i < panels_.size(); ++i) {
        bars.push_back(panels_[i].has_scale ? draw_bar(panels_[i].scale, mats[i].cols)
                                            : cv::Mat(PreviewSheet::kBarHeight, mats[i].cols, CV_8UC3,
                                                      cv::Scalar(255, 255, 255)));
      }
      cv::Mat row;
      cv::hconcat(bars, row);
      cv::vconcat(sheet, row, sheet);
    }
  } else {
    cv::vconcat(mats, sheet);
    std::vector<ColourScale> scales;
    for (const auto& p : panels_) {
      if (p.has_scale && std::find(scales.begin(), scales.end(), p.scale) == scales.end()) scales.push_back(p.scale);
    }
    if (!scales.empty()) {
      const int width = sheet.cols;
      std::vector<cv::Mat> bars;
      int used = 0;
      for (size_t i = 0; i < scales.size(); ++i) {
        const int w = i + 1 == scales.size() ? width - used : width / static_cast<int>(scales.size());
        bars.push_back(draw_bar(scales[i], w));
        used += w;
      }
      cv::Mat row;
      cv::hconcat(bars, row);
      cv::vconcat(sheet, row, sheet);
    }
  }
  return to_tensor(sheet);
}

}  // namespace fd::io
