// FusionDepth as a library: load a trained DepthNet and MVSNet, predict the depth of frame 1 of
// a sequence from the image alone, then refine it with the MVS observations of frames 0 and 2
// (the paper's view set {t-1, t+1}) through the consistency check and the Bayesian filter.
//
//   fuse_three_frames CONFIG DEPTH_CKPT MVS_CKPT SEQUENCE_DIR
//
// CONFIG is the training config (model options and resolution), SEQUENCE_DIR a KITTI-layout
// sequence (image_2/, calib.txt, ROOT/poses/SS.txt). With ground truth (depth_2/) the errors of
// both depths are printed too.
#include <fusiondepth/config/config.h>
#include <fusiondepth/data/frame_source.h>
#include <fusiondepth/data/sample.h>
#include <fusiondepth/eval/metrics.h>
#include <fusiondepth/fusion/fusion.h>
#include <fusiondepth/io/image.h>
#include <fusiondepth/nets/cas_mvsnet.h>
#include <fusiondepth/nets/depth_net.h>
#include <fusiondepth/train/checkpoint.h>
#include <fusiondepth/train/mono_trainer.h>

#include <cmath>
#include <cstdio>
#include <exception>
#include <stdexcept>
#include <filesystem>
#include <vector>

#include <torch/torch.h>

int main(int argc, char** argv) {
  if (argc != 5) {
    std::fprintf(stderr, "usage: %s CONFIG DEPTH_CKPT MVS_CKPT SEQUENCE_DIR\n", argv[0]);
    return 2;
  }
  try {
    const auto config = fd::config::load_config(argv[1]);

    // The networks, in eval mode on the CPU.
    auto depth_net = fd::train::load_depth_net(config.model.depth, argv[2], torch::kCPU);
    fd::nets::CascadeMvsNet mvs(config.model.mvs);
    fd::train::NamedModules modules{{"mvs", mvs.get()}};
    fd::train::load_checkpoint(argv[3], modules, nullptr);
    mvs->eval();

    // Frames 0, 1, 2 at the network resolution, with K and camera-2 poses.
    fd::data::FrameSourceOptions so;
    so.input = argv[4];
    so.height = config.data.height;
    so.width = config.data.width;
    auto source = fd::data::open_frame_source(so);
    std::vector<fd::data::Frame> frames(3);
    for (auto& f : frames) {
      if (!source->next(f)) throw std::runtime_error("the sequence needs at least three frames");
    }
    if (!source->has_poses()) throw std::runtime_error("the sequence needs poses (ROOT/poses/SS.txt)");

    // One sample: target frame 1 (offset 0) with its neighbours at offsets -1 and +1.
    fd::data::Sample sample;
    sample.frame_ids = {0, -1, 1};
    for (int i : {1, 0, 2}) {
      sample.images.push_back(frames[i].image);
      sample.poses.push_back(frames[i].pose);
    }
    sample.K = source->K();
    const auto batch = fd::data::collate({sample});

    torch::NoGradGuard no_grad;
    // Monocular depth [1,1,H,W] (metres) and the inverse-depth standard deviation (1/m).
    const auto estimate = fd::nets::depth_estimate(depth_net->forward(batch.image(0)), config.model.depth);
    const auto& mono = estimate.depth;
    const auto& mono_inv_std = estimate.inv_depth_std;
    if (!mono_inv_std.defined()) throw std::runtime_error("the DepthNet has no uncertainty head (model.depth.uncertainty)");

    // MVSNet with each frame as reference, the consistency check, and one filter update.
    fd::fusion::FusionOptions fo = config.fusion;
    fo.view_sets = {{-1, 1}};
    const auto observations = fd::fusion::mvs_observations(*mvs, batch, fo);
    const bool align = config.model.pose.source != "gt";  // PoseNet depth is up to scale
    const auto fused = fd::fusion::fuse(mono, mono_inv_std, observations, fo.filter, align);

    const double refined = fused.refined.to(torch::kFloat64).mean().item<double>();
    std::printf("fuse_three_frames: frame %s: mono depth median %.3f m, fused median %.3f m, %lld inlier "
                "observations, %.1f %% of pixels refined, scale %.3f\n",
                frames[1].name.c_str(), mono.median().item<double>(), fused.depth.median().item<double>(),
                static_cast<long long>(fused.inliers.at(0)), 100.0 * refined, fused.scale[0].item<double>());
    if (!torch::isfinite(fused.depth).all().item<bool>() || !(fused.depth > 0).all().item<bool>()) {
      std::fprintf(stderr, "fuse_three_frames: the fused depth is not finite and positive\n");
      return 1;
    }

    // Against ground truth, when the sequence has it.
    const auto gt_path = std::filesystem::path(argv[4]) / "depth_2" / (frames[1].name + ".png");
    if (std::filesystem::exists(gt_path)) {
      const auto gt = fd::io::read_depth_png(gt_path.string());
      fd::eval::DepthErrorOptions eo;
      eo.max_depth = config.eval.max_depth;
      eo.median_scaling = align;
      auto at_gt = [&](const torch::Tensor& d) {
        return fd::io::resize_depth(d[0][0], static_cast<int>(gt.size(0)), static_cast<int>(gt.size(1)));
      };
      const auto e_mono = fd::eval::compute_depth_errors(at_gt(mono), gt, eo);
      const auto e_fused = fd::eval::compute_depth_errors(at_gt(fused.depth), gt, eo);
      std::printf("fuse_three_frames: abs_rel mono %.4f, fused %.4f; rmse mono %.3f, fused %.3f\n", e_mono.abs_rel,
                  e_fused.abs_rel, e_mono.rmse, e_fused.rmse);
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuse_three_frames: error: %s\n", e.what());
    return 1;
  }
}
