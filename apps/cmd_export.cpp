#include <cstdio>
#include <filesystem>
#include <memory>

#include "commands.h"
#include "fusiondepth/config/config.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/nets/export.h"
#include "fusiondepth/train/mono_trainer.h"

namespace fd::apps {

Runner add_export(CLI::App& app) {
  struct Args {
    std::string checkpoint, out, config;
    std::vector<std::string> overrides;
    int height = 0, width = 0;
  };
  auto a = std::make_shared<Args>();
  app.footer(
      "Example:\n"
      "  fusiondepth export --checkpoint runs/demo/fusion/last.pt --out depth_net.pt\n"
      "In Python: net = torch.jit.load('depth_net.pt'); depth, inv_depth_std = net(image)  # image [B,3,H,W] in [0,1]");
  app.add_option("--checkpoint", a->checkpoint, "A train_mono or train_fusion checkpoint (its \"depth\" module)")
      ->required()->group("Model");
  app.add_option("--out", a->out, "TorchScript file to write (e.g. depth_net.pt)")->required()
      ->group("Output");
  app.add_option("--config", a->config,
                 "Config the model was trained with (default: config.yaml beside the checkpoint)")
      ->group("Model");
  app.add_option("--height", a->height, "Height of the example input traced (default: data.height)")
      ->group("Trace");
  app.add_option("--width", a->width, "Width of the example input traced (default: data.width)")
      ->group("Trace");
  app.add_option("--set", a->overrides, "Override a config key: key.path=value (repeatable)")->group("Model");
  auto overwrite = std::make_shared<bool>(false);
  app.add_flag("--overwrite", *overwrite, "Replace an existing --out file")->group("Output");
  return [=] {
    namespace fs = std::filesystem;
    FD_CHECK_FILE(fs::is_regular_file(a->checkpoint), "checkpoint not found: ", a->checkpoint);
    refuse_to_overwrite("export", a->out, *overwrite, "a file");
    const auto config_path =
        a->config.empty() ? (fs::path(a->checkpoint).parent_path() / "config.yaml").string() : a->config;
    FD_CHECK_FILE(fs::is_regular_file(config_path), "config not found: ", config_path,
                  " (export reads the model options from the training config; pass --config)");
    const auto config = config::load_config(config_path, a->overrides);
    core::set_num_threads(config.train.threads);
    auto net = train::load_depth_net(config.model.depth, a->checkpoint, torch::kCPU);
    nets::ExportOptions e;
    e.trace_height = a->height > 0 ? a->height : config.data.height;
    e.trace_width = a->width > 0 ? a->width : config.data.width;
    nets::export_depth_net(net, a->out, e);
    std::printf("export: %s -> %s (TorchScript; forward(image [B,3,H,W] in [0,1]) -> (depth m, inverse-depth std))\n",
                a->checkpoint.c_str(), a->out.c_str());
    return 0;
  };
}

}  // namespace fd::apps
