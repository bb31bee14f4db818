#include "fusiondepth/eval/groups.h"

#include <torch/torch.h>

#include "fusiondepth/data/synthetic.h"
#include "fusiondepth/io/json.h"

namespace fd::eval {

std::map<std::string, torch::Tensor> label_groups(const torch::Tensor& labels) {
  using L = data::SyntheticLabel;
  auto is = [&](L l) { return labels == static_cast<int>(l); };
  return {
      {"static_textured", is(L::kRoad) | is(L::kSidewalk) | is(L::kFacade) | is(L::kParkedCar) | is(L::kPole)},
      {"low_texture", is(L::kPlainWall) | is(L::kTruck)},
      {"moving", is(L::kMovingCar)},
  };
}

void GroupAccumulator::add(const torch::Tensor& pred, const torch::Tensor& gt, const torch::Tensor& labels,
                           const DepthErrorOptions& options) {
  for (const auto& [name, mask] : label_groups(labels)) {
    auto masked_gt = torch::where(mask, gt, torch::zeros_like(gt));
    if (!((masked_gt > options.min_depth) & (masked_gt < options.max_depth)).any().item<bool>()) continue;
    acc_[name].add(compute_depth_errors(pred, masked_gt, options));
  }
}

GroupErrors GroupAccumulator::mean() const {
  GroupErrors out;
  for (const auto& [name, acc] : acc_) {
    if (acc.count() > 0) out[name] = acc.mean();
  }
  return out;
}

io::Json groups_json(const GroupErrors& groups, bool median_scaling, const char* scaling) {
  io::Json out = io::Json::object();
  for (const auto& [name, e] : groups) out[name] = errors_json(e, 0, median_scaling, scaling);
  return out;
}

}  // namespace fd::eval
