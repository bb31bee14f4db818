// FusionDepth's multi-view depth consistency check (paper Sec. "Depth Consistency Check"):
// MVS depths of the target t and of each source s (each computed with itself as the reference)
// are compared by a round trip t -> s -> t; the pixels that agree become sparse inverse-depth
// observations of t with a variance tau^2 for the depth filter.
#pragma once

#include <torch/types.h>

#include <vector>

#include "fusiondepth/fusion/options.h"

namespace fd::fusion {

struct PairConsistency {
  torch::Tensor reprojection_error;  // [B,1,H,W] E_dist: pixels between p and its round trip
  torch::Tensor relative_depth_error;  // [B,1,H,W] E_diff: |D_s->t - D_t| / D_t
  torch::Tensor depth_reprojected;   // [B,1,H,W] D_s->t: depth (z in t) of s's back-projected point
  torch::Tensor valid;               // [B,1,H,W] bool: the round trip stays in front of both
                                     // cameras and inside the source image
};

// depth_t, depth_s: [B,1,H,W] metres (<= 0: none) of the same camera K (intrinsics [B,4,4] at
// (H,W), inv_K its inverse); s_from_t [B,4,4] maps t's camera points into s. For each pixel p of
// t: X = D_t(p) K^-1 p, p_s = pi(K s_from_t X), D_s sampled bilinearly at p_s, X' = D_s(p_s)
// K^-1 p_s back into t through t_from_s, p' = pi(K X'); E_dist = |p' - p|, E_diff =
// |z(X') - D_t(p)| / D_t(p) (CasMVSNet's reproject_with_depth).
PairConsistency check_pair(const torch::Tensor& depth_t, const torch::Tensor& depth_s, const torch::Tensor& K,
                           const torch::Tensor& inv_K, const torch::Tensor& s_from_t);

// SVO's inverse-depth standard deviation of a point seen at depth `depth` ([B,1,H,W], z metres)
// of t and matched in a camera whose centre is at `baseline` ([B,3], in t's frame) with an error
// of `pixel_noise` pixels at focal length `focal` (pixels): px_err = 2 atan(pixel_noise / (2 f)),
// alpha = angle(f_hat, t), beta = angle(a, -t) with a = f_hat z_r - t (z_r the ray length),
// beta+ = beta + px_err, gamma+ = pi - alpha - beta+, z+ = |t| sin(beta+) / sin(gamma+),
// tau = z+ - z_r, tau_inv = (1/max(z_r - tau, 1e-7) - 1/(z_r + tau)) / 2 per ray length, divided
// by cos(theta) = z / z_r to become a z-inverse-depth.
torch::Tensor svo_inverse_depth_std(const torch::Tensor& depth, const torch::Tensor& inv_K,
                                    const torch::Tensor& baseline, double focal, double pixel_noise);

// One observation of t's inverse depth from one source-view set.
struct Observation {
  torch::Tensor inv_depth;       // [B,1,H,W] x (1/m): the mean inverse depth of D_t and the
                                 // agreeing D_s->t
  torch::Tensor tau2;            // [B,1,H,W] its variance (1/m^2)
  torch::Tensor valid;           // [B,1,H,W] bool: at least min_consistent_views sources agree
  torch::Tensor num_consistent;  // [B,1,H,W] int64: agreeing sources
};

// The check of t against every source of a view set. depth_sources[i] is the MVS depth of source
// i with itself as the reference; s_from_t[i] maps t into it. Source i agrees at p when E_dist <
// e1 and E_diff < e2 (options). The variance model: per agreeing source,
//   tau_s^2 = tau_svo,s^2 (1 + E_dist^2) + (E_diff x)^2,
// tau_svo,s = svo_inverse_depth_std with the baseline of s (pixel_noise pixels of matching error,
// grown with the measured round-trip error) plus the measured relative disagreement as an
// inverse-depth spread; tau^2 is the mean of tau_s^2 over the agreeing sources (they share D_t,
// so they are not treated as independent).
Observation check_consistency(const torch::Tensor& depth_t, const std::vector<torch::Tensor>& depth_sources,
                              const torch::Tensor& K, const torch::Tensor& inv_K,
                              const std::vector<torch::Tensor>& s_from_t, const ConsistencyOptions& options);

namespace detail {
// The same check written with tensor operations (any device; the reference of the fused CPU
// kernel that check_consistency uses for contiguous float32 CPU tensors).
Observation check_consistency_tensor(const torch::Tensor& depth_t, const std::vector<torch::Tensor>& depth_sources,
                                     const torch::Tensor& K, const torch::Tensor& inv_K,
                                     const std::vector<torch::Tensor>& s_from_t, const ConsistencyOptions& options);
}  // namespace detail

}  // namespace fd::fusion
