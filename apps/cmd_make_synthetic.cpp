#include <memory>

#include "commands.h"
#include "fusiondepth/data/synthetic.h"

namespace fd::apps {

Runner add_make_synthetic(CLI::App& app) {
  auto out = std::make_shared<std::string>();
  auto options = std::make_shared<data::SyntheticOptions>();
  auto no_velodyne = std::make_shared<bool>(false);
  app.add_option("--out", *out, "Output dataset root")->required();
  app.add_option("--preset", options->preset, "Scene preset: driving | indoor")->capture_default_str();
  app.add_option("--sequences", options->sequences, "Sequence ids, e.g. 00,09")
      ->delimiter(',')
      ->capture_default_str();
  app.add_option("--frames", options->frames, "Frames per sequence")->capture_default_str();
  app.add_option("--height", options->height, "Image height (pixels)")->capture_default_str();
  app.add_option("--width", options->width, "Image width (pixels)")->capture_default_str();
  app.add_option("--seed", options->seed, "Scene seed")->capture_default_str();
  app.add_option("--format", options->format, "Layout: kitti | dtu")->capture_default_str();
  app.add_option("--threads", options->threads, "Render threads (0 = all)")->capture_default_str();
  app.add_flag("--no-velodyne", *no_velodyne, "Do not write velodyne scans");
  return [=] {
    options->velodyne = !*no_velodyne;
    options->Check();
    data::make_synthetic(*out, *options);
    return 0;
  };
}

}  // namespace fd::apps
