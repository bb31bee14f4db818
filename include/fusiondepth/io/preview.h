// Preview sheets people can read: image panels side by side or stacked, each with its name
// written on it, and colour bars with ticks in the units of their maps (depth in metres under
// colorize_depth's maps).
#pragma once

#include <torch/types.h>

#include <string>
#include <vector>

#include "fusiondepth/io/colormap.h"

namespace fd::io {

// How a panel's colours map to values: colorize_depth's inverse-depth map (ticks in metres), or
// apply_colormap's linear map of [vmin, vmax].
struct ColourScale {
  std::string title;          // the bar's name, e.g. "depth (m)"
  Colormap map = Colormap::kMagma;
  double vmin = 0, vmax = 1;  // inverse depth (1/m) for a depth scale
  bool inverse_depth = false;

  bool operator==(const ColourScale& other) const;
};

// colorize_depth(depth, max_inv_depth)'s scale: far (dark) to near (bright), ticks in metres.
ColourScale depth_scale(double max_inv_depth);

// apply_colormap(value, vmin, vmax, map)'s scale.
ColourScale value_scale(const std::string& title, double vmin, double vmax, Colormap map = Colormap::kViridis);

class PreviewSheet {
 public:
  // side_by_side: panels left to right, each scale's bar under its panel; otherwise stacked top to
  // bottom, the distinct scales' bars in one row under the last panel.
  explicit PreviewSheet(bool side_by_side) : side_by_side_(side_by_side) {}

  // rgb: float [3,H,W] in [0,1]; every panel of a sheet has the same H (side by side) or W
  // (stacked). scale: the bar of a colour-mapped panel (none for a photo or a mask).
  void add(const std::string& label, const torch::Tensor& rgb);
  void add(const std::string& label, const torch::Tensor& rgb, const ColourScale& scale);

  // The sheet: float [3,H',W'] in [0,1]. With any scale, H' is the panels' height plus
  // kBarHeight (side by side) or their total plus kBarHeight (stacked). Throws
  // std::invalid_argument for an empty sheet or panels of mismatched size.
  torch::Tensor image() const;

  static constexpr int kBarHeight = 40;

 private:
  struct Panel {
    std::string label;
    torch::Tensor rgb;
    bool has_scale = false;
    ColourScale scale;
  };
  bool side_by_side_;
  std::vector<Panel> panels_;
};

}  // namespace fd::io
