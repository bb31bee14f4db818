// fd::DepthEstimator: FusionDepth as a library for inference, with no training header. Load a
// trained model once, then get
//   estimate(image)   the DepthNet's depth and its uncertainty from one image,
//   fuse(window)      the fused depth of a frame from its neighbours with known poses: the MVSNet
//                     runs of the view sets, the multi-view consistency check and the Bayesian
//                     filter (Gaussian on inverse depth x Beta inlier ratio) over the DepthNet prior,
//   stream(source)    either, for every frame of an image folder, a KITTI sequence or a video, in
//                     order, as soon as each frame's window has been read.
// All results are at the network resolution (height() x width()), on the CPU.
//
//   auto estimator = fd::DepthEstimator::from_run("runs/demo/fusion");
//   auto result = estimator.estimate(image);   // image: [3,H,W] float RGB in [0,1], any size
//   result.depth;                              // [h,w] metres
#pragma once

#include <torch/torch.h>

#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "fusiondepth/data/frame_source.h"

namespace fd {

struct EstimatorOptions {
  // DepthNet weights: "" = RUN/last.pt (from_run) or the config's train.out_dir/last.pt.
  std::string depth_checkpoint;
  // MVSNet weights: "" = the config's fusion.mvs_checkpoint; without one, fuse() cannot be used.
  std::string mvs_checkpoint;
  // cpu | cuda | cuda:N | auto; "" = the config's train.device.
  std::string device;
  // Config overrides, "key.path=value" as `fusiondepth --set` takes them.
  std::vector<std::string> overrides;
  // Intra-op threads (torch::set_num_threads, process-wide): 0 = the config's train.threads
  // (itself 0 = all hardware threads); -1 = leave LibTorch's setting (Debian's: one thread).
  int threads = 0;
};

// One frame's depth, at the network resolution, on the CPU.
struct DepthResult {
  torch::Tensor depth;          // [H,W] float32, metres
  torch::Tensor inv_depth_std;  // [H,W] std of the inverse depth (1/m); undefined without the uncertainty head
  torch::Tensor refined;        // [H,W] bool (fused): pixels with at least one inlier MVS observation
  double scale = 1.0;           // fused with PoseNet depth: the DepthNet's alignment to the poses' scale
  bool fused = false;           // false: the DepthNet's depth alone

  // Depth std in metres, first order from the inverse-depth std: sigma_z * d^2 (undefined
  // without inv_depth_std).
  torch::Tensor depth_std() const;
};

// A target frame and its neighbours for fuse(): offset 0 is the target, the others must include
// window_offsets(). Images [3,H,W] float RGB in [0,1] at the network resolution, poses [4,4]
// world_from_cam (camera frame x right, y down, z forward; metres), K [3,3] or [4,4] in pixels at
// the network resolution.
struct Window {
  torch::Tensor K;
  std::map<int, torch::Tensor> images;
  std::map<int, torch::Tensor> poses;

  Window& add(int offset, torch::Tensor image, torch::Tensor world_from_cam);
};

class DepthEstimator {
 public:
  // A run folder of `fusiondepth train_mono` or `train_fusion`: RUN/config.yaml and RUN/last.pt.
  static DepthEstimator from_run(const std::string& run_dir, EstimatorOptions options = {});

  // A config (the model options and the network resolution) and the checkpoints in `options`.
  explicit DepthEstimator(const std::string& config_yaml, EstimatorOptions options = {});

  ~DepthEstimator();
  DepthEstimator(DepthEstimator&&) noexcept;
  DepthEstimator& operator=(DepthEstimator&&) noexcept;

  int height() const;
  int width() const;
  bool can_fuse() const;                 // an MVSNet is loaded and the DepthNet has its uncertainty head
  std::vector<int> window_offsets() const;  // the neighbours fuse() needs (fusion.view_sets), sorted

  // The DepthNet alone. image: [3,h,w] float RGB in [0,1] at any size (resized to the network's).
  DepthResult estimate(const torch::Tensor& image);

  // The fused depth of window's target frame. Throws std::invalid_argument naming what is missing.
  DepthResult fuse(const Window& window);

  // Every frame of `source`, in order; on_frame is called for each as soon as its window has been
  // read. fused: frames without their full window (the first and last few) get estimate()'s depth
  // (DepthResult::fused = false). Returns the number of frames handed over.
  using FrameCallback = std::function<void(const data::Frame& frame, const DepthResult& result)>;
  int64_t stream(data::FrameSource& source, const FrameCallback& on_frame, bool fused = true);

  // Opens an image folder, a KITTI-layout sequence (ROOT/sequences/SS) or a video at the network
  // resolution; calib and poses as `fusiondepth infer --calib --poses` take them ("" = none, or the
  // sequence's own).
  std::unique_ptr<data::FrameSource> open(const std::string& input, const std::string& calib = "",
                                          const std::string& poses = "") const;

 private:
  struct Impl;
  explicit DepthEstimator(std::unique_ptr<Impl> impl);
  static std::unique_ptr<Impl> load(const std::string& config_yaml, const EstimatorOptions& options,
                                    const std::string& run_dir);
  std::unique_ptr<Impl> impl_;
};

}  // namespace fd
