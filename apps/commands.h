// Subcommand registration for the fusiondepth program. Each command file registers its options
// on a CLI11 subcommand and returns the function that runs it (parse -> validate -> library call).
#pragma once

#include <CLI/CLI.hpp>

#include <functional>

namespace fd::apps {

using Runner = std::function<int()>;

Runner add_make_synthetic(CLI::App& app);
Runner add_velodyne_to_depth(CLI::App& app);
Runner add_evaluate(CLI::App& app);
Runner add_train_mono(CLI::App& app);
Runner add_train_mvs(CLI::App& app);
Runner add_train_fusion(CLI::App& app);
Runner add_infer(CLI::App& app);
Runner add_export(CLI::App& app);

}  // namespace fd::apps
