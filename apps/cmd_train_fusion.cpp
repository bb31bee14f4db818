#include <cstdio>
#include <memory>

#include "commands.h"
#include "fusiondepth/config/config.h"

namespace fd::apps {

Runner add_train_fusion(CLI::App& app) {
  auto config_path = std::make_shared<std::string>();
  auto overrides = std::make_shared<std::vector<std::string>>();
  app.add_option("--config", *config_path, "YAML config (configs/*/fusion.yaml)")->required();
  app.add_option("--set", *overrides, "Override a config key: key.path=value (repeatable)");
  return [=] {
    const auto config = config::load_config(*config_path, *overrides);
    const auto result = train::train_fusion(config::fusion_trainer_options(config, config::to_yaml(config)));
    std::printf("train_fusion: %lld steps (%lld skipped), final loss %.4f, %.2f img/s, %.0f s; checkpoint %s\n",
                static_cast<long long>(result.steps), static_cast<long long>(result.skipped_steps),
                result.final_loss, result.images_per_s, result.seconds, result.checkpoint.c_str());
    return 0;
  };
}

}  // namespace fd::apps
