// The three training subcommands: one body, a config, --set overrides and --overwrite.
#include <cstdio>
#include <functional>
#include <memory>

#include "commands.h"
#include "fusiondepth/config/config.h"

namespace fd::apps {

namespace {

// `train(config, overwrite)` runs the stage; `unit` names what its throughput counts.
// `example`: a shipped config for the help's examples.
Runner add_train(CLI::App& app, const char* name, const char* configs, const char* example, const char* unit,
                 std::function<train::TrainResult(const config::Config&, bool)> train) {
  app.footer(std::string("Examples:\n  fusiondepth ") + name + " --config " + example +
             "\n  fusiondepth " + name + " --config " + example +
             " --set train.out_dir=runs/x --set train.num_steps=100\n"
             "  fusiondepth " + name + " --config runs/x/config.yaml --set train.resume=true   (continue a run)\n"
             "Writes train.out_dir/{config.yaml, log.csv, learning_curve.png, ckpt_STEP.pt, last.pt}; every key is in\n"
             "docs/config.md (fusiondepth config --defaults).");
  auto config_path = std::make_shared<std::string>();
  auto overrides = std::make_shared<std::vector<std::string>>();
  auto overwrite = std::make_shared<bool>(false);
  app.add_option("--config", *config_path, std::string("YAML config (") + configs + ")")->required();
  app.add_option("--set", *overrides, "Override a config key: key.path=value (repeatable)");
  app.add_flag("--overwrite", *overwrite,
               "Start afresh over the checkpoints of an earlier run in train.out_dir (deletes them); without "
               "it such a folder is refused unless train.resume is set");
  return [=] {
    const auto config = config::load_config(*config_path, *overrides);
    const auto result = train(config, *overwrite);
    std::printf("%s: %lld steps (%lld skipped), final loss %.4f, %.2f %s/s, %.0f s; checkpoint %s\n", name,
                static_cast<long long>(result.steps), static_cast<long long>(result.skipped_steps),
                result.final_loss, result.images_per_s, unit, result.seconds, result.checkpoint.c_str());
    return 0;
  };
}

}  // namespace

Runner add_train_mono(CLI::App& app) {
  return add_train(app, "train_mono", "configs/*/mono.yaml", "configs/synthetic/mono.yaml", "img",
                   [](const config::Config& c, bool overwrite) {
    auto o = config::mono_trainer_options(c, config::to_yaml(c));
    o.train.overwrite = overwrite;
    return train::train_mono(o);
  });
}

Runner add_train_mvs(CLI::App& app) {
  return add_train(app, "train_mvs", "configs/*/mvs*.yaml", "configs/synthetic/mvs.yaml", "samples",
                   [](const config::Config& c, bool overwrite) {
    auto o = config::mvs_trainer_options(c, config::to_yaml(c));
    o.train.overwrite = overwrite;
    return train::train_mvs(o);
  });
}

Runner add_train_fusion(CLI::App& app) {
  return add_train(app, "train_fusion", "configs/*/fusion.yaml", "configs/synthetic/fusion.yaml", "img",
                   [](const config::Config& c, bool overwrite) {
    auto o = config::fusion_trainer_options(c, config::to_yaml(c));
    o.train.overwrite = overwrite;
    return train::train_fusion(o);
  });
}

}  // namespace fd::apps
