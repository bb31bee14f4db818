// One training/evaluation sample and a collated batch.
#pragma once

#include <torch/types.h>

#include <string>
#include <vector>

namespace fd::data {

struct Sample {
  std::vector<int> frame_ids;          // offsets; frame_ids[0] == 0 is the target frame
  std::vector<torch::Tensor> images;   // per frame id: [3,H,W] float RGB in [0,1]
  torch::Tensor K;                     // [4,4] float32 intrinsics at (H, W)
  std::vector<torch::Tensor> poses;    // per frame id: [4,4] float64 world_from_cam (image_2);
                                       // empty when the dataset has no poses
  torch::Tensor depth;                 // [1,Hd,Wd] float32 GT depth (metres, 0 = none), or undefined
  std::string sequence;                // e.g. "09"
  int camera = 2;                      // colour camera: 2 (image_2) or 3 (image_3)
  int frame = 0;                       // target frame index in the sequence

  // Position of `frame_id` in frame_ids; throws when absent.
  size_t slot(int frame_id) const;
};

struct Batch {
  std::vector<int> frame_ids;
  std::vector<torch::Tensor> images;  // per frame id: [B,3,H,W]
  torch::Tensor K;                    // [B,4,4] float32
  torch::Tensor inv_K;                // [B,4,4] float32
  std::vector<torch::Tensor> poses;   // per frame id: [B,4,4] float64 world_from_cam, or empty
  torch::Tensor depth;                // [B,1,Hd,Wd] or undefined
  std::vector<std::string> sequences;
  std::vector<int> cameras;           // per sample: 2 or 3
  std::vector<int> frames;

  int64_t size() const { return static_cast<int64_t>(frames.size()); }
  size_t slot(int frame_id) const;
  const torch::Tensor& image(int frame_id) const { return images[slot(frame_id)]; }
  // src_from_tgt for warping the target (offset 0) into `frame_id`, [B,4,4] float32. Needs poses.
  torch::Tensor src_from_tgt(int frame_id) const;
  // Copy with every tensor on `device` (non_blocking where possible).
  Batch to(const torch::Device& device) const;
  // Copy with every tensor in page-locked host memory (needs a CUDA-enabled LibTorch).
  Batch pinned() const;
};

// Stacks samples with identical frame ids and image sizes; throws otherwise.
Batch collate(const std::vector<Sample>& samples);

}  // namespace fd::data
