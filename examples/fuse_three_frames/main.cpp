// Frame 1 of a sequence: the DepthNet's depth from the image alone, then refined by the MVS
// observations of frames 0 and 2 (the view set {t-1, t+1}) through the multi-view consistency check
// and the Bayesian filter. With ground truth (depth_2/) both are scored.
//
//   fuse_three_frames CONFIG DEPTH_CKPT MVS_CKPT SEQUENCE_DIR
//
// SEQUENCE_DIR is KITTI-layout: image_2/, calib.txt, and ROOT/poses/SS.txt.
#include <fusiondepth/api/depth_estimator.h>
#include <fusiondepth/eval/metrics.h>
#include <fusiondepth/io/image.h>

#include <cstdio>
#include <exception>
#include <filesystem>

int main(int argc, char** argv) {
  if (argc != 5) {
    std::fprintf(stderr, "usage: %s CONFIG DEPTH_CKPT MVS_CKPT SEQUENCE_DIR\n", argv[0]);
    return 2;
  }
  try {
    fd::EstimatorOptions options;
    options.depth_checkpoint = argv[2];
    options.mvs_checkpoint = argv[3];
    options.overrides = {"fusion.view_sets=[[-1, 1]]"};
    fd::DepthEstimator estimator(argv[1], options);

    auto source = estimator.open(argv[4]);  // frames at the network resolution, K, camera-2 poses
    fd::data::Frame frames[3];
    for (auto& f : frames) {
      if (!source->next(f)) throw std::runtime_error("the sequence needs at least three frames");
    }
    fd::Window window;
    window.K = source->K();
    window.add(-1, frames[0].image, frames[0].pose).add(0, frames[1].image, frames[1].pose)
          .add(1, frames[2].image, frames[2].pose);

    const auto mono = estimator.estimate(frames[1].image);
    const auto fused = estimator.fuse(window);
    std::printf("fuse_three_frames: frame %s: mono depth median %.3f m, fused median %.3f m, %.1f %% of pixels "
                "refined, scale %.3f\n", frames[1].name.c_str(), mono.depth.median().item<double>(),
                fused.depth.median().item<double>(), 100.0 * fused.refined.to(torch::kFloat64).mean().item<double>(),
                fused.scale);

    const auto gt_path = std::filesystem::path(argv[4]) / "depth_2" / (frames[1].name + ".png");
    if (std::filesystem::exists(gt_path)) {
      const auto gt = fd::io::read_depth_png(gt_path.string());
      auto abs_rel = [&](const torch::Tensor& d) {
        const auto at_gt = fd::io::resize_depth(d, static_cast<int>(gt.size(0)), static_cast<int>(gt.size(1)));
        return fd::eval::compute_depth_errors(at_gt, gt, {}).abs_rel;
      };
      std::printf("fuse_three_frames: abs_rel mono %.4f, fused %.4f\n", abs_rel(mono.depth), abs_rel(fused.depth));
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuse_three_frames: error: %s\n", e.what());
    return 1;
  }
}
