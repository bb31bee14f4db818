#include <cstdio>
#include <filesystem>
#include <memory>

#include "commands.h"
#include "fusiondepth/config/config.h"
#include "fusiondepth/core/check.h"

namespace fd::apps {

Runner add_infer(CLI::App& app) {
  struct Args {
    std::string config, input, out, mode = "mono", checkpoint, format = "png";
    std::vector<std::string> overrides;
    bool no_previews = false, ply = false;
    int ply_stride = 1;
  };
  auto a = std::make_shared<Args>();
  app.add_option("--config", a->config, "YAML config the model was trained with")->required();
  app.add_option("--input", a->input,
                 "mono: a folder of images; fused: a sequence folder ROOT/sequences/SS (calib.txt, image_2/, "
                 "poses in ROOT/poses/SS.txt)")->required();
  app.add_option("--out", a->out, "Output folder")->required();
  app.add_option("--mode", a->mode, "mono | fused")->capture_default_str();
  app.add_option("--checkpoint", a->checkpoint, "Checkpoint (default: train.out_dir/last.pt)");
  app.add_option("--format", a->format, "Depth output: png (16-bit, depth*256) | npy")->capture_default_str();
  app.add_flag("--no-previews", a->no_previews, "Do not write colour-mapped previews");
  app.add_flag("--ply", a->ply, "fused: write OUT/fused_points.ply, the refined points of the sequence (world frame)");
  app.add_option("--ply-stride", a->ply_stride, "fused: every n-th frame into the point cloud")->capture_default_str();
  app.add_option("--set", a->overrides, "Override a config key: key.path=value (repeatable)");
  return [=] {
    FD_CHECK_ARG(a->mode == "mono" || a->mode == "fused", "infer --mode ", a->mode, ": expected mono or fused");
    const auto config = config::load_config(a->config, a->overrides);
    if (a->mode == "fused") {
      FD_CHECK_ARG(a->format == "png", "infer --mode fused writes 16-bit PNG depth (--format png)");
      const std::filesystem::path input = std::filesystem::absolute(a->input).lexically_normal();
      const auto seq = (input.filename().empty() ? input.parent_path() : input).filename().string();
      const auto seq_dir = input.filename().empty() ? input.parent_path() : input;
      FD_CHECK_FILE(std::filesystem::is_directory(seq_dir / "image_2"), "infer --mode fused: ", seq_dir.string(),
                    " is not a sequence folder (no image_2/)");
      FD_CHECK_ARG(data::is_sequence_id(seq), "infer --mode fused: the sequence folder must be named by a two-digit id, got '",
                   seq, "'");
      eval::FusedInferOptions o;
      o.eval = config::fused_eval_options(config, a->checkpoint.empty() ? config.train.out_dir + "/last.pt"
                                                                        : a->checkpoint);
      o.eval.data.root = seq_dir.parent_path().parent_path().string();
      o.eval.data.test_sequences = {seq};
      o.ply = a->ply;
      o.ply_stride = a->ply_stride;
      const auto n = eval::infer_fused(a->out, o);
      std::printf("infer: %lld frames -> %s%s\n", static_cast<long long>(n), a->out.c_str(),
                  a->ply ? " (+ fused_points.ply)" : "");
      return 0;
    }
    FD_CHECK_ARG(!a->ply, "infer --ply needs --mode fused");
    eval::InferOptions o;
    o.depth = config.model.depth;
    o.checkpoint = a->checkpoint.empty() ? config.train.out_dir + "/last.pt" : a->checkpoint;
    o.device = config.train.device;
    o.height = config.data.height;
    o.width = config.data.width;
    o.format = a->format;
    o.previews = !a->no_previews;
    const auto n = eval::infer_mono_folder(a->input, a->out, o);
    std::printf("infer: %lld images -> %s\n", static_cast<long long>(n), a->out.c_str());
    return 0;
  };
}

}  // namespace fd::apps
