#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "commands.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/data/synthetic.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/video.h"

namespace fd::apps {

Runner add_make_synthetic(CLI::App& app) {
  auto out = std::make_shared<std::string>();
  auto options = std::make_shared<data::SyntheticOptions>();
  auto no_velodyne = std::make_shared<bool>(false);
  app.footer(
      "Examples:\n"
      "  fusiondepth make_synthetic --out data/synthetic --sequences 00,01,02,05,09 --frames 200\n"
      "  fusiondepth make_synthetic --out data/indoor_dtu --preset indoor --format dtu --sequences 01,02 --frames 30 \\\n"
      "      --height 128 --width 160");
  app.add_option("--out", *out, "Output dataset root")->required()->group("Output");
  app.add_option("--preset", options->preset, "Scene preset: driving | indoor")->capture_default_str()
      ->group("Scene");
  app.add_option("--sequences", options->sequences, "Sequence ids, e.g. 00,09")
      ->delimiter(',')
      ->capture_default_str()->group("Output");
  app.add_option("--frames", options->frames, "Frames per sequence")->capture_default_str()->group("Output");
  app.add_option("--height", options->height, "Image height (pixels)")->capture_default_str()
      ->group("Output");
  app.add_option("--width", options->width, "Image width (pixels)")->capture_default_str()->group("Output");
  app.add_option("--seed", options->seed, "Scene seed")->capture_default_str()->group("Scene");
  app.add_option("--format", options->format, "Layout: kitti | dtu")->capture_default_str()->group("Output");
  app.add_option("--threads", options->threads, "Render threads (0 = all)")->capture_default_str()
      ->group("Scene");
  app.add_flag("--no-velodyne", *no_velodyne, "Do not write velodyne scans")->group("Output");
  app.add_flag("--stereo", options->stereo, "kitti: also render camera 3 into sequences/SS/image_3")
      ->group("Output");
  auto overwrite = std::make_shared<bool>(false);
  app.add_flag("--overwrite", *overwrite, "Write over sequences (scans) that already exist under --out")
      ->group("Output");
  app.add_option("--low-texture-grain", options->low_texture_grain,
                 "driving: amplitude of a fine albedo grain on the plain walls and trucks, in [0, 1] (0 = nearly "
                 "uniform)")
      ->capture_default_str()->group("Scene");
  auto video = std::make_shared<double>(0.0);
  app.add_option("--video-fps", *video,
                 "kitti: also encode each sequence's image_2/ as sequences/SS/image_2.avi (Motion-JPEG) at this "
                 "frame rate, an input for infer on video (0 = none)")
      ->capture_default_str()->group("Output");
  return [=] {
    options->velodyne = !*no_velodyne;
    options->Check();
    FD_CHECK_ARG(*video >= 0, "make_synthetic --video-fps must be >= 0, got ", *video);
    FD_CHECK_ARG(*video == 0 || options->format == "kitti", "make_synthetic --video-fps needs --format kitti");
    // --overwrite replaces a sequence (scan) whole: no file of the earlier one is left behind
    // (image_3 of an earlier --stereo render, say).
    namespace fs = std::filesystem;
    for (const auto& seq : options->sequences) {
      const std::string scan = "scan" + std::to_string(std::stoi(seq)) + "_train";
      const std::vector<std::string> dirs =
          options->format == "kitti" ? std::vector<std::string>{data::sequence_dir(*out, seq)}
                                     : std::vector<std::string>{*out + "/Rectified/" + scan, *out + "/Depths/" + scan};
      for (const auto& dir : dirs) {
        refuse_to_overwrite("make_synthetic", dir, *overwrite, options->format == "kitti" ? "a sequence" : "a scan");
      }
      for (const auto& dir : dirs) fs::remove_all(dir);
    }
    data::make_synthetic(*out, *options);
    if (*video > 0) {
      for (const auto& seq : options->sequences) {
        const auto dir = data::sequence_dir(*out, seq);
        io::VideoWriter writer(dir + "/image_2.avi", *video);
        for (int f = 0; f < options->frames; ++f) writer.write(io::read_rgb(dir + "/image_2/" + data::frame_name(f) + ".png"));
        writer.close();
        std::printf("make_synthetic: %s/image_2.avi (%d frames, %g fps)\n", dir.c_str(), options->frames, *video);
      }
    }
    return 0;
  };
}

}  // namespace fd::apps
