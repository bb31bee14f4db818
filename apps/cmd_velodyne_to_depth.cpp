#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>

#include "commands.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/data/options.h"
#include "fusiondepth/data/velodyne.h"

namespace fd::apps {

Runner add_velodyne_to_depth(CLI::App& app) {
  auto root = std::make_shared<std::string>();
  auto sequences = std::make_shared<std::vector<std::string>>();
  auto options = std::make_shared<data::VelodyneToDepthOptions>();
  app.footer(
      "Example:\n"
      "  fusiondepth velodyne_to_depth --data data/kitti_odometry/dataset --sequences 09,10\n"
      "Projects each scan into camera 2 (KITTI's calib.txt: Tr, P2) and writes ROOT/sequences/SS/OUT_DIR/NNNNNN.png\n"
      "(16-bit, depth*256, 0 = no point), the ground truth evaluate reads.");
  app.add_option("--data", *root, "Dataset root (KITTI odometry layout)")->required();
  app.add_option("--sequences", *sequences, "Sequence ids (default: every sequence under ROOT)")
      ->delimiter(',');
  app.add_option("--out-dir", options->out_dir, "Output folder inside each sequence")
      ->capture_default_str();
  app.add_flag("--overwrite", options->overwrite, "Replace existing depth maps");
  app.add_flag("--monodepth2-shift", options->monodepth2_shift,
               "Subtract 1 from the rounded pixel coordinates, as Monodepth2's generate_depth_map");
  return [=] {
    namespace fs = std::filesystem;
    std::vector<std::string> ids = *sequences;
    if (ids.empty()) {
      const fs::path dir = fs::path(*root) / "sequences";
      FD_CHECK_FILE(fs::is_directory(dir), "sequence folder not found: ", dir.string());
      for (const auto& entry : fs::directory_iterator(dir)) {
        const auto name = entry.path().filename().string();
        if (entry.is_directory() && data::is_sequence_id(name)) ids.push_back(name);
      }
      std::sort(ids.begin(), ids.end());
      FD_CHECK_FILE(!ids.empty(), "no sequences under ", dir.string());
    }
    const auto n = data::convert_velodyne(*root, ids, *options);
    std::printf("wrote %lld depth maps\n", static_cast<long long>(n));
    return 0;
  };
}

}  // namespace fd::apps
