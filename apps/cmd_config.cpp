#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "commands.h"
#include "fusiondepth/config/config.h"
#include "fusiondepth/core/check.h"

namespace fd::apps {

Runner add_config(CLI::App& app) {
  struct Args {
    std::string config;
    std::vector<std::string> overrides;
    bool defaults = false, docs = false, markdown = false;
  };
  auto args = std::make_shared<Args>();
  app.footer(
      "Examples:\n"
      "  fusiondepth config --defaults                  every key, its default and what it means\n"
      "  fusiondepth config --config configs/kitti_odometry/mono.yaml --set train.batch_size=4\n"
      "                                                 the config a command would run with\n"
      "  fusiondepth config --defaults --markdown       the reference of docs/config.md");
  auto* defaults = app.add_flag("--defaults", args->defaults, "Print the default of every key with its doc");
  app.add_option("--config", args->config, "Print this YAML config resolved: every key, defaults filled in")
      ->excludes(defaults);
  app.add_option("--set", args->overrides, "Override a config key: key.path=value (repeatable)");
  app.add_flag("--docs", args->docs, "With --config: a comment with each key's doc");
  app.add_flag("--markdown", args->markdown, "Markdown tables (key, value, doc) instead of YAML");
  return [=] {
    FD_CHECK_ARG(args->defaults != !args->config.empty(), "config needs --defaults or --config FILE");
    FD_CHECK_ARG(args->overrides.empty() || !args->config.empty(),
                 "config --set needs --config (the defaults are printed as they are)");
    const config::Config config =
        args->defaults ? config::Config{} : config::load_config(args->config, args->overrides);
    const std::string text = args->markdown ? config::reference_markdown(config)
                                            : config::to_yaml(config, args->defaults || args->docs);
    std::fputs(text.c_str(), stdout);
    return 0;
  };
}

}  // namespace fd::apps
