#include "fusiondepth/eval/mono_eval.h"
#include "fusiondepth/eval/stream_infer.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <filesystem>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/progress.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/io/colormap.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/preview.h"
#include "fusiondepth/io/json.h"
#include "fusiondepth/io/text.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/train/checkpoint.h"
#include "fusiondepth/train/mono_trainer.h"

namespace fd::eval {

namespace fs = std::filesystem;
namespace F = torch::nn::functional;

bool MonoEvalOptions::median_scaling() const {
  if (eval.median_scaling == "auto") return pose_source != "gt";
  return eval.median_scaling == "true";
}

namespace {

// Scaled disparity (inverse depth) at the network resolution for one image [1,3,H,W].
torch::Tensor predict_inv_depth(nets::DepthNet& net, const torch::Tensor& image,
                                const nets::DepthNetOptions& options) {
  torch::NoGradGuard no_grad;
  const auto out = net->forward(image);
  return nets::disp_to_inv_depth(out.disp[0], options.min_depth, options.max_depth);
}

}  // namespace

io::Json mono_json(const MonoEvalResult& r) {
  io::Json out = errors_json(r.errors.mean, static_cast<int64_t>(r.errors.frames.size()), r.median_scaling);
  out["groups"] = groups_json(r.groups, r.median_scaling);
  return out;
}

MonoEvalResult evaluate_mono(const MonoEvalOptions& o) {
  o.data.Check();
  o.depth.Check();
  o.eval.Check();
  const auto device = train::resolve_device(o.device);
  auto net = train::load_depth_net(o.depth, o.checkpoint, device);
  data::DatasetOptions dopt = o.data;
  dopt.frame_ids = {0};
  data::KittiReadOptions read;
  read.load_depth = true;
  data::KittiOdometry dataset(dopt, o.data.test_sequences, read);
  MonoEvalResult result;
  result.median_scaling = o.median_scaling();
  DepthErrorOptions metric;
  metric.min_depth = o.eval.min_depth;
  metric.max_depth = o.eval.max_depth;
  metric.median_scaling = result.median_scaling;
  if (!o.out_dir.empty()) io::create_directories(o.out_dir);
  ErrorAccumulator acc;
  GroupAccumulator groups;
  core::ProgressOptions po;
  po.unit = "frames";
  core::Progress progress("evaluate mono", static_cast<int64_t>(dataset.size()), po);
  const size_t stride = std::max<size_t>(1, dataset.size() / static_cast<size_t>(std::max(1, o.previews)));
  double predict_seconds = 0;
  for (size_t i = 0; i < dataset.size(); ++i) {
    const auto sample = dataset.get(i);
    const auto gt = sample.depth[0];
    progress.step();
    if (!((gt > metric.min_depth) & (gt < metric.max_depth)).any().item<bool>()) {
      ++result.errors.skipped_no_gt;
      continue;
    }
    const auto t0 = std::chrono::steady_clock::now();
    auto inv = predict_inv_depth(net, sample.images[0].unsqueeze(0).to(device), o.depth).cpu();
    predict_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    // The prediction is resized in inverse depth to the GT size (as Monodepth2's evaluation).
    auto pred = io::resize_depth(1.0 / inv[0][0].clamp_min(1e-6), static_cast<int>(gt.size(0)), static_cast<int>(gt.size(1)));
    const std::string name = sample.sequence + "_" + data::frame_name(sample.frame);
    FrameErrors frame{name, compute_depth_errors(pred, gt, metric)};
    acc.add(frame.errors);
    result.errors.frames.push_back(frame);
    const auto label_path = (fs::path(data::sequence_dir(o.data.root, sample.sequence)) / "label_2" /
                             (data::frame_name(sample.frame) + ".png")).string();
    if (fs::exists(label_path)) {
      // Each group uses the frame's median-scaling ratio of all pixels (not its own).
      DepthErrorOptions fixed = metric;
      fixed.median_scaling = false;
      groups.add(pred * frame.errors.scale, gt, io::read_gray_u8(label_path), fixed);
    }
    if (!o.out_dir.empty() && o.previews > 0 && i % stride == 0) {
      auto rgb = F::interpolate(sample.images[0].unsqueeze(0),
                                F::InterpolateFuncOptions()
                                    .size(std::vector<int64_t>{gt.size(0), gt.size(1)})
                                    .mode(torch::kBilinear)
                                    .align_corners(false))[0];
      auto shown = pred * frame.errors.scale;
      const double scale = io::inverse_depth_scale(gt);  // GT and prediction on one colour scale
      io::PreviewSheet sheet(/*side_by_side=*/false);
      sheet.add("image", rgb);
      sheet.add("ground truth", io::colorize_depth(gt, scale), io::depth_scale(scale));
      sheet.add(frame.errors.scale != 1.0 ? "DepthNet (median-scaled)" : "DepthNet", io::colorize_depth(shown, scale),
                io::depth_scale(scale));
      const auto panel = sheet.image();
      io::write_rgb((fs::path(o.out_dir) / "previews" / (name + ".png")).string(), panel);
    }
  }
  progress.finish();
  FD_CHECK(acc.count() > 0, "no test frame with valid ground truth in sequences of ", o.data.root);
  result.errors.mean = acc.mean();
  result.groups = groups.mean();
  result.seconds_per_frame = predict_seconds / static_cast<double>(acc.count());
  if (!o.out_dir.empty()) write_frame_csv((fs::path(o.out_dir) / "frames.csv").string(), result.errors.frames);
  return result;
}

int64_t infer_mono_folder(const std::string& input_dir, const std::string& out_dir,
                          const InferOptions& o) {
  FD_CHECK_FILE(fs::is_directory(input_dir), "input folder not found: ", input_dir);
  FD_CHECK_ARG(!fs::exists(out_dir) || !fs::equivalent(input_dir, out_dir),
               "infer: the output folder must differ from the input folder (", out_dir, ")");
  data::FrameSourceOptions so;
  so.input = input_dir;
  so.height = o.height;
  so.width = o.width;
  StreamInferOptions io;
  io.mode = "mono";
  io.model.depth = o.depth;
  io.model.depth_checkpoint = o.checkpoint;
  io.model.device = o.device;
  io.format = o.format;
  io.previews = o.previews;
  io.Check();
  auto source = data::open_frame_source(so);
  return infer_stream(*source, out_dir, io).frames;
}

}  // namespace fd::eval
