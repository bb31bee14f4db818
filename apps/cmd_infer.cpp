#include <cstdio>
#include <filesystem>
#include <memory>

#include "commands.h"
#include "fusiondepth/config/config.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/data/frame_source.h"
#include "fusiondepth/eval/stream_infer.h"

namespace fd::apps {

Runner add_infer(CLI::App& app) {
  struct Args {
    std::string config, input, out, mode = "mono", checkpoint, format = "png", calib, poses, video;
    std::vector<std::string> overrides;
    bool no_previews = false, ply = false;
    int ply_stride = 1;
    double voxel = 0.05, fps = 10.0;
  };
  auto a = std::make_shared<Args>();
  app.footer(
      "Examples:\n"
      "  fusiondepth infer --config runs/demo/fusion/config.yaml --input data/synthetic/sequences/09 --out runs/infer_09\n"
      "  fusiondepth infer --config runs/demo/fusion/config.yaml --mode fused --input data/synthetic/sequences/09 \\\n"
      "      --out runs/infer_09_fused --ply --preview-video runs/infer_09_fused/previews.avi\n"
      "  fusiondepth infer --config runs/demo/mono/config.yaml --input my_drive.mp4 --out runs/my_drive\n"
      "Writes NAME.png (16-bit depth*256) or NAME.npy, NAME_std.png (depth std), NAME_preview.png (labelled,\n"
      "with colour bars in metres) and frames.csv per input frame.");
  app.add_option("--config", a->config, "YAML config the model was trained with")->required()->group("Model");
  app.add_option("--input", a->input,
                 "A folder of images, a sequence folder ROOT/sequences/SS (image_2/, calib.txt, poses in "
                 "ROOT/poses/SS.txt), or a video file (.avi .mp4 .mkv .mov ...)")->required()->group("Input");
  app.add_option("--out", a->out, "Output folder")->required()->group("Output");
  app.add_option("--mode", a->mode, "mono | fused (needs intrinsics and poses)")->capture_default_str()
      ->group("Model");
  app.add_option("--checkpoint", a->checkpoint,
                 "DepthNet checkpoint (default: train.out_dir/last.pt; fused: the MVSNet is fusion.mvs_checkpoint)")
      ->group("Model");
  app.add_option("--calib", a->calib, "KITTI calib.txt for a folder or a video (P2 = the camera's K)")
      ->group("Input");
  app.add_option("--poses", a->poses,
                 "KITTI poses file, one 3x4 world_from_cam0 line per frame (converted to camera 2 with --calib)")
      ->group("Input");
  app.add_option("--format", a->format, "Depth output: png (16-bit, depth*256) | npy (float32 metres)")
      ->capture_default_str()->group("Output");
  app.add_flag("--no-previews", a->no_previews, "Do not write NAME_preview.png (input | depth | uncertainty)")
      ->group("Output");
  app.add_option("--preview-video", a->video, "Also write the previews as a Motion-JPEG AVI to this file")
      ->group("Output");
  app.add_option("--fps", a->fps, "Frame rate of the preview video")->capture_default_str()->group("Output");
  app.add_flag("--ply", a->ply, "fused: write OUT/fused_points.ply, the refined points of the input (world frame)")
      ->group("Output");
  app.add_option("--voxel-size", a->voxel, "fused --ply: voxel edge in metres (one averaged point per voxel)")
      ->capture_default_str()->group("Output");
  app.add_option("--ply-stride", a->ply_stride, "fused --ply: every n-th frame into the point cloud")
      ->capture_default_str()->group("Output");
  app.add_option("--set", a->overrides, "Override a config key: key.path=value (repeatable)")->group("Model");
  auto overwrite = std::make_shared<bool>(false);
  app.add_flag("--overwrite", *overwrite, "Write into an --out folder that already holds files")
      ->group("Output");
  return [=] {
    namespace fs = std::filesystem;
    const auto config = config::load_config(a->config, a->overrides);
    core::set_num_threads(config.train.threads);
    eval::StreamInferOptions o;
    o.mode = a->mode;
    o.model = config::fused_eval_options(config, a->checkpoint.empty() ? config.train.out_dir + "/last.pt"
                                                                        : a->checkpoint);
    o.format = a->format;
    o.previews = !a->no_previews;
    o.preview_video = a->video;
    o.video_fps = a->fps;
    o.ply = a->ply;
    o.voxel_size = a->voxel;
    o.ply_stride = a->ply_stride;
    o.Check();
    FD_CHECK_ARG(!fs::exists(a->out) || !fs::exists(a->input) || !fs::equivalent(a->input, a->out),
                 "infer: the output folder must differ from the input folder (", a->out, ")");
    refuse_to_overwrite("infer", a->out, *overwrite, "files");
    data::FrameSourceOptions so;
    so.input = a->input;
    so.calib = a->calib;
    so.poses = a->poses;
    so.height = config.data.height;
    so.width = config.data.width;
    so.intrinsics = config.data.intrinsics;
    auto source = data::open_frame_source(so);
    eval::check_stream_source(*source, o);
    std::fprintf(stderr, "infer: %s, %s mode\n", source->description().c_str(), o.mode.c_str());
    const auto r = eval::infer_stream(*source, a->out, o);
    std::printf("infer: %lld frames -> %s (%lld fused), %.3f s per frame, outputs trail the input by %g frame(s)",
                static_cast<long long>(r.frames), a->out.c_str(), static_cast<long long>(r.fused_frames),
                r.seconds_per_frame, r.latency_frames);
    if (o.ply) {
      std::printf("; fused_points.ply: %lld points (%lld refined points on a %g m grid)",
                  static_cast<long long>(r.ply_points), static_cast<long long>(r.ply_input_points), o.voxel_size);
    }
    if (!o.preview_video.empty()) std::printf("; previews in %s", o.preview_video.c_str());
    std::printf("\n");
    return 0;
  };
}

}  // namespace fd::apps
