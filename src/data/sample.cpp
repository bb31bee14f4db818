#include "fusiondepth/data/sample.h"

#include <torch/torch.h>

#include <algorithm>

#include "fusiondepth/core/check.h"
#include "fusiondepth/geometry/se3.h"

namespace fd::data {

namespace {

size_t find_slot(const std::vector<int>& ids, int frame_id) {
  const auto it = std::find(ids.begin(), ids.end(), frame_id);
  FD_CHECK_ARG(it != ids.end(), "frame id ", frame_id, " is not part of the sample");
  return static_cast<size_t>(it - ids.begin());
}

}  // namespace

size_t Sample::slot(int frame_id) const { return find_slot(frame_ids, frame_id); }
size_t Batch::slot(int frame_id) const { return find_slot(frame_ids, frame_id); }

torch::Tensor Batch::src_from_tgt(int frame_id) const {
  FD_CHECK_ARG(!poses.empty(), "the batch has no poses (the dataset has no poses file)");
  return geometry::relative_pose(poses[slot(frame_id)], poses[slot(0)]).to(torch::kFloat32);
}

namespace {

// A copy of `batch` with fn applied to every tensor.
template <typename F>
Batch map_tensors(const Batch& batch, F&& fn) {
  Batch out = batch;
  for (auto& t : out.images) t = fn(t);
  for (auto& t : out.poses) t = fn(t);
  out.K = fn(batch.K);
  out.inv_K = fn(batch.inv_K);
  if (batch.depth.defined()) out.depth = fn(batch.depth);
  return out;
}

}  // namespace

Batch Batch::to(const torch::Device& device) const {
  return map_tensors(*this, [&](const torch::Tensor& t) { return t.to(device, /*non_blocking=*/true); });
}

Batch Batch::pinned() const {
  return map_tensors(*this, [](const torch::Tensor& t) { return t.pin_memory(); });
}

Batch collate(const std::vector<Sample>& samples) {
  FD_CHECK_ARG(!samples.empty(), "cannot collate an empty batch");
  const auto& first = samples.front();
  Batch batch;
  batch.frame_ids = first.frame_ids;
  const size_t n = first.frame_ids.size();
  std::vector<torch::Tensor> Ks, depths;
  std::vector<std::vector<torch::Tensor>> images(n), poses(first.poses.empty() ? 0 : n);
  for (const auto& s : samples) {
    FD_CHECK_ARG(s.frame_ids == first.frame_ids, "samples of a batch must share frame ids");
    FD_CHECK_ARG(s.poses.size() == first.poses.size(), "samples of a batch must all have poses or none");
    FD_CHECK_ARG(s.depth.defined() == first.depth.defined(),
                 "samples of a batch must all have GT depth or none");
    for (size_t i = 0; i < n; ++i) {
      FD_CHECK_ARG(s.images[i].sizes() == first.images[0].sizes(), "image of ", s.sequence, "/",
                   s.frame, " has size ", s.images[i].sizes(), ", the batch has ",
                   first.images[0].sizes());
      images[i].push_back(s.images[i]);
      if (!poses.empty()) poses[i].push_back(s.poses[i]);
    }
    Ks.push_back(s.K);
    if (s.depth.defined()) {
      FD_CHECK_ARG(s.depth.sizes() == first.depth.sizes(), "GT depth of ", s.sequence, "/", s.frame,
                   " has size ", s.depth.sizes(), " but the batch has ", first.depth.sizes(),
                   " (sequences of different sizes need batch size 1)");
      depths.push_back(s.depth);
    }
    batch.sequences.push_back(s.sequence);
    batch.cameras.push_back(s.camera);
    batch.frames.push_back(s.frame);
  }
  for (auto& v : images) batch.images.push_back(torch::stack(v));
  for (auto& v : poses) batch.poses.push_back(torch::stack(v));
  batch.K = torch::stack(Ks);
  batch.inv_K = torch::linalg_inv(batch.K.to(torch::kFloat64)).to(torch::kFloat32);
  if (!depths.empty()) batch.depth = torch::stack(depths);
  return batch;
}

}  // namespace fd::data
