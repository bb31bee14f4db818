#include "fusiondepth/eval/evaluate.h"

#include <torch/torch.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <functional>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/npy.h"
#include "fusiondepth/io/text.h"

namespace fd::eval {

namespace fs = std::filesystem;

namespace {

// predict(name, gt_path, gt) -> [h,w] depth (resized to the GT size afterwards).
using Predictor = std::function<torch::Tensor(const std::string& name, const std::string& gt_path,
                                              const torch::Tensor& gt)>;

// Evaluates predict(name) against every NNNNNN.png in gt_dir, in name order.
EvaluationResult evaluate_frames(const std::string& gt_dir, const DepthErrorOptions& options,
                                 const Predictor& predict) {
  FD_CHECK_FILE(fs::is_directory(gt_dir), "ground-truth folder not found: ", gt_dir);
  std::vector<std::string> names;
  for (const auto& entry : fs::directory_iterator(gt_dir)) {
    if (entry.is_regular_file() && entry.path().extension() == ".png") {
      names.push_back(entry.path().stem().string());
    }
  }
  std::sort(names.begin(), names.end());
  FD_CHECK_FILE(!names.empty(), "no ground-truth .png depth maps in ", gt_dir);
  EvaluationResult result;
  ErrorAccumulator acc;
  for (const auto& name : names) {
    const auto gt_path = (fs::path(gt_dir) / (name + ".png")).string();
    const auto gt = io::read_depth_png(gt_path);
    const auto valid = ((gt > options.min_depth) & (gt < options.max_depth)).any().item<bool>();
    if (!valid) {
      ++result.skipped_no_gt;
      continue;
    }
    auto pred = predict(name, gt_path, gt);
    pred = io::resize_depth(pred, static_cast<int>(gt.size(0)), static_cast<int>(gt.size(1)));
    FrameErrors frame{name, compute_depth_errors(pred, gt, options)};
    acc.add(frame.errors);
    result.frames.push_back(frame);
  }
  FD_CHECK_FILE(acc.count() > 0, "no frame in ", gt_dir, " has valid ground truth in (",
                options.min_depth, ", ", options.max_depth, ")");
  result.mean = acc.mean();
  return result;
}

}  // namespace

EvaluationResult evaluate_directories(const std::string& pred_dir, const std::string& gt_dir,
                                      const DepthErrorOptions& options) {
  FD_CHECK_FILE(fs::is_directory(pred_dir), "prediction folder not found: ", pred_dir);
  return evaluate_frames(gt_dir, options, [&](const std::string& name, const std::string& gt_path, const torch::Tensor&) {
    const auto png = (fs::path(pred_dir) / (name + ".png")).string();
    const auto npy = (fs::path(pred_dir) / (name + ".npy")).string();
    const bool has_png = fs::exists(png), has_npy = fs::exists(npy);
    FD_CHECK_FILE(has_png || has_npy, "no prediction for ", gt_path, ": expected ", png, " or ", npy);
    FD_CHECK_FILE(!(has_png && has_npy), "ambiguous prediction: both ", png, " and ", npy, " exist");
    torch::Tensor pred;
    if (has_png) {
      pred = io::read_depth_png(png);
    } else {
      pred = io::read_npy(npy);
      FD_CHECK_FILE(pred.dim() == 2 && pred.is_floating_point(), npy,
                    ": expected a float [H,W] depth array, got ", pred.scalar_type(), " ", pred.sizes());
      pred = pred.to(torch::kFloat32);
    }
    return pred;
  });
}

EvaluationResult evaluate_constant_baseline(const std::string& gt_dir, const DepthErrorOptions& options) {
  DepthErrorOptions median = options;
  median.median_scaling = true;
  return evaluate_frames(gt_dir, median,
                         [](const std::string&, const std::string&, const torch::Tensor& gt) {
                           return torch::ones_like(gt);
                         });
}

void write_frame_csv(const std::string& path, const std::vector<FrameErrors>& frames) {
  std::string out = "frame,abs_rel,sq_rel,rmse,rmse_log,a1,a2,a3,scale,pixels\n";
  char buffer[512];
  for (const auto& f : frames) {
    const auto& e = f.errors;
    std::snprintf(buffer, sizeof(buffer), "%s,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%lld\n",
                  f.name.c_str(), e.abs_rel, e.sq_rel, e.rmse, e.rmse_log, e.a1, e.a2, e.a3, e.scale,
                  static_cast<long long>(e.num_pixels));
    out += buffer;
  }
  io::write_file_atomic(path, out);
}

}  // namespace fd::eval
