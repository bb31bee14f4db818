// Cascade MVSNet (Gu et al., CVPR 2020) with FusionDepth's entropy uncertainty (paper eqs. 5-6):
// a 3-stage coarse-to-fine cost volume at 1/4, 1/2 and full resolution. Each stage warps the
// source features onto fronto-parallel hypothesis planes of the reference camera, aggregates them
// with the variance over views, regularises with a 3D U-Net, and takes the softmax over the
// hypotheses; depth = sum_j p_j d_j (eq. 5) and U = f_u(-sum_j p_j log p_j) (eq. 5).
#pragma once

#include <torch/nn.h>
#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "fusiondepth/nets/options.h"

namespace fd::nets {

// One stage of the cascade; h, w the stage's resolution, D its number of hypotheses.
struct MvsStageOutput {
  torch::Tensor depth;        // [B,1,h,w] metres: expectation over the hypotheses (eq. 5)
  torch::Tensor log_var;      // [B,1,h,w] log-variance f_u(entropy) (eq. 5); undefined without
                              // uncertainty heads
  torch::Tensor entropy;      // [B,1,h,w] entropy of the probability volume (nats)
  torch::Tensor probability;  // [B,D,h,w] softmax over the hypotheses
  torch::Tensor hypotheses;   // [B,D,h,w] depth of each hypothesis (metres, increasing along D;
                              // no gradient)
  torch::Tensor confidence;   // [B,1,h,w] CasMVSNet's photometric confidence: probability mass of
                              // the 4 hypotheses i-1..i+2 around i = floor(expected index); no
                              // gradient
};

struct MvsOutput {
  std::vector<MvsStageOutput> stages;  // stage 0 = coarsest (1/4), last = full resolution
};

namespace detail {
class CasFeatureNetImpl;       // private to cas_mvsnet.cpp
class CasCostRegNetImpl;       // private to cas_mvsnet.cpp
class CasUncertaintyHeadImpl;  // private to cas_mvsnet.cpp
}  // namespace detail

// Parameters: "feature.*" (the feature pyramid, shared by all views), "cost_reg_k.*" (the 3D U-Net
// of stage k = 0, 1, 2) and, with uncertainty, "uncertainty_k.*".
//
// Images are normalised per image (CasMVSNet's zero mean, unit variance over all pixels and
// channels) before the pyramid, so the [0,1] scale and the brightness do not matter.
// Stage 1 hypotheses span [depth_min, depth_max]; stages 2, 3 sample around the previous stage's
// depth (detached, bilinearly upsampled) with depth_hypotheses_around.
// Initialisation: LibTorch's defaults; the last conv of each uncertainty head has its weights
// scaled by 0.1 and its bias set to log(0.1^2), so log_var starts near log(0.01) (a standard
// deviation of 0.1) for any entropy.
class CascadeMvsNetImpl : public torch::nn::Module {
 public:
  explicit CascadeMvsNetImpl(const CascadeMvsOptions& options = CascadeMvsOptions());

  // ref_image: [B,3,H,W] in [0,1], H and W multiples of 4 (the pyramid's 1/4 level).
  // src_images: S >= 1 tensors [B,3,H,W]. K: [B,4,4] intrinsics at (H,W) (stage k uses K scaled
  // with fd::geometry::scale_intrinsics). src_from_ref: S tensors [B,4,4], mapping
  // reference-camera points into source camera s.
  MvsOutput forward(const torch::Tensor& ref_image, const std::vector<torch::Tensor>& src_images,
                    const torch::Tensor& K, const std::vector<torch::Tensor>& src_from_ref);

  // The two halves of forward, for callers that see one image in several runs (the fusion's 12
  // runs of a frame see 5 images): the feature pyramid of images [N,3,H,W], per stage [N,C,h,w]
  // float32, and the cascade from the pyramids of the S + 1 views stacked reference first
  // (per stage [(S+1)B,C,h,w]: views[v] of sample b at row v * B + b). forward(ref, srcs, K, p)
  // is forward_features(features(cat(ref, srcs)), H, W, K, p).
  std::vector<torch::Tensor> features(const torch::Tensor& images);
  MvsOutput forward_features(const std::vector<torch::Tensor>& view_features, int64_t height, int64_t width,
                             const torch::Tensor& K, const std::vector<torch::Tensor>& src_from_ref);

  const CascadeMvsOptions& options() const { return options_; }

  // Whether the cost volumes are computed by variance_volume's fused CPU kernel where it applies
  // (the default); false runs the composition homography_warp + sums, for comparisons.
  void set_fused_cost_volume(bool fused) { fused_cost_volume_ = fused; }

 private:
  CascadeMvsOptions options_;
  bool fused_cost_volume_ = true;
  std::shared_ptr<detail::CasFeatureNetImpl> feature_;
  std::vector<std::shared_ptr<detail::CasCostRegNetImpl>> cost_reg_;
  std::vector<std::shared_ptr<detail::CasUncertaintyHeadImpl>> uncertainty_;
};

TORCH_MODULE(CascadeMvsNet);

// Stage-1 hypotheses [B,D,h,w] (dtype and device of `options`, float32 by default), the same at
// every pixel: d >= 2 samples from dmin (first) to dmax (last), uniform in 1/d for "inverse",
// uniform in d for "uniform".
torch::Tensor depth_hypotheses_initial(int64_t b, int64_t d, int64_t h, int64_t w, double dmin,
                                       double dmax, const std::string& sampling,
                                       const torch::TensorOptions& options = {});

// Hypotheses [B,D,h,w] (increasing depth along D) around prev_depth [B,1,h,w] (detached here,
// clamped to [dmin,dmax]): d samples `interval` apart in the sampled quantity (metres for
// "uniform", inverse depth 1/m for "inverse"), centred on prev: offsets (j - (d-1)/2) * interval,
// so for even d prev lies halfway between the two middle hypotheses (CasMVSNet instead starts at
// prev - d/2 * interval, which puts prev on hypothesis d/2). Near dmin or dmax the window is
// shifted, not clipped, so that it stays in [dmin,dmax] with d distinct values; a window longer
// than the range is shrunk to the range (interval = range / (d-1)).
torch::Tensor depth_hypotheses_around(const torch::Tensor& prev_depth, int64_t d, double interval,
                                      double dmin, double dmax, const std::string& sampling);

// Plane-sweep warp: for each reference pixel (u,v) and hypothesis depth d_j (hypotheses
// [B,D,h,w]), X = d_j K_ref^-1 (u,v,1), Y = src_from_ref X, src pixel = K_src Y / z (pixel centres
// at integers, grid_sample with align_corners=false), bilinear with zero padding; points with
// z <= 1e-6 in the source camera give zeros. src_feature: [B,C,hs,ws]; K_src (at (hs,ws)), K_ref
// (at (h,w)) and src_from_ref: [B,4,4]. Returns [B,C,D,h,w] (differentiable in src_feature),
// computed in src_feature's dtype also under autocast.
torch::Tensor homography_warp(const torch::Tensor& src_feature, const torch::Tensor& K_src,
                              const torch::Tensor& K_ref, const torch::Tensor& src_from_ref,
                              const torch::Tensor& hypotheses);

// The variance cost volume (MVSNet's aggregation): per channel and hypothesis, the variance
// E[f^2] - E[f]^2 over the reference feature and the S source features warped onto the plane by
// homography_warp. ref and sources: [B,C,h,w] (the same size); K [B,4,4] at (h,w), the camera of
// every view; src_from_ref S tensors [B,4,4]; hypotheses [B,D,h,w]. Returns [B,C,D,h,w]. With
// `fused`, no gradient and float32 CPU tensors, one pass over the volume samples every source
// and keeps the sums per row (no warped volumes: the output is its only full-size write);
// otherwise the composition of homography_warp and the sums (differentiable).
torch::Tensor variance_volume(const torch::Tensor& ref, const std::vector<torch::Tensor>& sources,
                              const torch::Tensor& K, const std::vector<torch::Tensor>& src_from_ref,
                              const torch::Tensor& hypotheses, bool fused = true);

// Expectation sum_j p_j d_j of probability and hypotheses [B,D,h,w] -> [B,1,h,w].
torch::Tensor regress_depth(const torch::Tensor& probability, const torch::Tensor& hypotheses);

// Entropy -sum_j p_j log p_j (nats, 0 log 0 = 0, finite gradients) of [B,D,h,w] -> [B,1,h,w].
torch::Tensor probability_entropy(const torch::Tensor& probability);

}  // namespace fd::nets
