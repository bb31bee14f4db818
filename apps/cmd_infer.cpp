#include <cstdio>
#include <memory>

#include "commands.h"
#include "fusiondepth/config/config.h"
#include "fusiondepth/core/check.h"

namespace fd::apps {

Runner add_infer(CLI::App& app) {
  struct Args {
    std::string config, input, out, mode = "mono", checkpoint, format = "png";
    std::vector<std::string> overrides;
    bool no_previews = false;
  };
  auto a = std::make_shared<Args>();
  app.add_option("--config", a->config, "YAML config the model was trained with")->required();
  app.add_option("--input", a->input, "Folder of images")->required();
  app.add_option("--out", a->out, "Output folder")->required();
  app.add_option("--mode", a->mode, "mono (fused: not in this build yet)")->capture_default_str();
  app.add_option("--checkpoint", a->checkpoint, "Checkpoint (default: train.out_dir/last.pt)");
  app.add_option("--format", a->format, "Depth output: png (16-bit, depth*256) | npy")->capture_default_str();
  app.add_flag("--no-previews", a->no_previews, "Do not write colour-mapped previews");
  app.add_option("--set", a->overrides, "Override a config key: key.path=value (repeatable)");
  return [=] {
    FD_CHECK_ARG(a->mode == "mono", "infer --mode ", a->mode, ": only 'mono' exists in this build");
    const auto config = config::load_config(a->config, a->overrides);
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
