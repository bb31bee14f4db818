// fusiondepth: one program, COLMAP-style subcommands. Errors are caught here once, printed as one
// line, and turned into exit code 1.
#include <cstdio>
#include <exception>
#include <map>
#include <string>

#include <c10/util/Exception.h>

#include "commands.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/core/signals.h"

int fd::apps::run_cli(int argc, char** argv) {
  CLI::App app{"FusionDepth: self-supervised monocular depth refined by multi-view stereo through "
               "Bayesian fusion"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "fusiondepth 0.1.0");
  std::map<CLI::App*, fd::apps::Runner> runners;
  auto add = [&](const char* name, const char* help, fd::apps::Runner (*reg)(CLI::App&)) {
    CLI::App* sub = app.add_subcommand(name, help);
    runners[sub] = reg(*sub);
  };
  add("make_synthetic", "Render a synthetic dataset in the KITTI odometry (or DTU) layout",
      fd::apps::add_make_synthetic);
  add("velodyne_to_depth", "Ground-truth depth maps (depth_2) from velodyne scans",
      fd::apps::add_velodyne_to_depth);
  add("train_mono", "Stage 1: train the DepthNet (+ PoseNet) with the monocular loss",
      fd::apps::add_train_mono);
  add("train_mvs", "Stage 1: train the Cascade MVSNet (self-supervised, or supervised on DTU)",
      fd::apps::add_train_mvs);
  add("train_fusion", "Stage 2: online fusion retraining of the DepthNet (L_mono + fused-depth NLL)",
      fd::apps::add_train_fusion);
  add("infer", "Depth (mono or fused) for a folder of images, a KITTI sequence or a video, streamed",
      fd::apps::add_infer);
  add("export", "TorchScript DepthNet (image -> depth, uncertainty) for Python and C++ users",
      fd::apps::add_export);
  add("evaluate", "Depth metrics (the paper's table) of predictions against ground truth",
      fd::apps::add_evaluate);
  add("report", "Collect evaluations' JSON into one report and print its tables", fd::apps::add_report);
  add("config", "Print every config key with its default and doc, or a config resolved",
      fd::apps::add_config);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help
    // A bad command line: one line and exit 1, as every other bad input.
    std::string msg = e.what();
    for (auto& c : msg) {
      if (c == '\n') c = ' ';
    }
    std::string sub_name;
    for (auto* sub : app.get_subcommands()) sub_name = " " + sub->get_name();
    if (sub_name.empty() && argc > 1 && argv[1][0] != '-') {
      // CLI11 says only that a subcommand is required.
      msg = "unknown subcommand '" + std::string(argv[1]) + "'; expected one of:";
      for (const auto* sub : app.get_subcommands({})) msg += " " + sub->get_name();
    }
    std::fprintf(stderr, "fusiondepth: error: %s (see fusiondepth%s --help)\n", msg.c_str(), sub_name.c_str());
    return 1;
  }
  try {
    fd::core::set_num_threads(0);  // all hardware threads unless a command's config says otherwise
    for (auto& [sub, run] : runners) {
      if (sub->parsed()) return run();
    }
    return 1;
  } catch (const fd::core::Interrupted& e) {
    std::fprintf(stderr, "fusiondepth: %s\n", e.what());
    return 128 + e.signal();
  } catch (const c10::Error& e) {
    // TORCH_CHECK failures: the message without LibTorch's C++ backtrace, on one line.
    std::string msg = e.what_without_backtrace();
    for (auto& c : msg) {
      if (c == '\n') c = ' ';
    }
    std::fprintf(stderr, "fusiondepth: error: %s\n", msg.c_str());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fusiondepth: error: %s\n", e.what());
    return 1;
  }
}
