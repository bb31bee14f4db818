// Monodepth2's training augmentation: colour jitter (the network input only; the loss uses the
// originals) and horizontal flips (images, intrinsics and poses mirrored consistently).
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <vector>

#include "fusiondepth/core/rng.h"
#include "fusiondepth/data/sample.h"

namespace fd::data {

struct AugmentOptions {
  // Probability of colour jitter per sample (the same jitter for all frames of a sample).
  double jitter_probability = 0.5;
  // Jitter ranges: factors in [1-x, 1+x] for brightness, contrast, saturation; hue shift in
  // [-hue, hue] (fraction of the colour circle).
  double brightness = 0.2;
  double contrast = 0.2;
  double saturation = 0.2;
  double hue = 0.1;
  // Probability of a horizontal flip per sample.
  double flip_probability = 0.5;

  void Check() const;
};

// The augmentation RNG (its state is checkpointed).
using Rng = core::Rng;

struct AugmentedBatch {
  Batch batch;                        // flipped where chosen: original colours (for the loss)
  std::vector<torch::Tensor> inputs;  // per frame id: jittered images (for the networks)
  std::vector<bool> flipped;          // per sample: mirrored horizontally
};

// Applies flips and colour jitter per sample. Deterministic given the Rng state.
AugmentedBatch augment(const Batch& batch, const AugmentOptions& options, Rng& rng);

// Colour jitter of [B,3,H,W] images in [0,1] with per-sample factors [B] (hue shift in turns).
torch::Tensor color_jitter(const torch::Tensor& images, const torch::Tensor& brightness,
                           const torch::Tensor& contrast, const torch::Tensor& saturation,
                           const torch::Tensor& hue);

}  // namespace fd::data
