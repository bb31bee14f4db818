// Subcommand registration for the fusiondepth program. Each command file registers its options
// on a CLI11 subcommand and returns the function that runs it (parse -> validate -> library call).
#pragma once

#include <CLI/CLI.hpp>

#include <filesystem>
#include <functional>
#include <string>

#include "fusiondepth/core/check.h"

namespace fd::apps {

using Runner = std::function<int()>;

// Nothing a user made is overwritten without --overwrite: refuses (one line naming `path` and
// the flag) when `path` is a file, or a folder that holds anything, and `overwrite` is false.
inline void refuse_to_overwrite(const std::string& command, const std::string& path, bool overwrite,
                                const std::string& what) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (overwrite || !fs::exists(path, ec)) return;
  const bool filled = !fs::is_directory(path, ec) || !fs::is_empty(path, ec);
  FD_CHECK_ARG(!filled, command, ": ", path, " already holds ", what, "; choose another path or pass --overwrite to write over it");
}

// The whole program: parses argv, runs the subcommand, returns the exit code (apps/main.cpp).
int run_cli(int argc, char** argv);

Runner add_make_synthetic(CLI::App& app);
Runner add_velodyne_to_depth(CLI::App& app);
Runner add_evaluate(CLI::App& app);
Runner add_train_mono(CLI::App& app);
Runner add_train_mvs(CLI::App& app);
Runner add_train_fusion(CLI::App& app);
Runner add_infer(CLI::App& app);
Runner add_export(CLI::App& app);
Runner add_config(CLI::App& app);
Runner add_report(CLI::App& app);

}  // namespace fd::apps
