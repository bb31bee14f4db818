// Your own frames fused into one point cloud: the images of FOLDER (sorted by name) read with
// OpenCV, one world_from_cam pose per image (a KITTI-style text file: 12 numbers per line, the top
// 3x4 rows), the camera's intrinsics at the images' size, and a trained DepthNet + MVSNet. Each
// frame with its full window of neighbours is fused; its refined pixels (the ones the multi-view
// check confirmed) go into OUT.ply in the world frame, coloured. Config overrides may follow
// (e.g. fusion.consistency.max_reprojection_error=2).
//
//   folder_to_ply RUN_DIR MVS_CKPT FOLDER POSES.txt FX FY CX CY OUT.ply [KEY=VALUE ...]
#include <fusiondepth/api/depth_estimator.h>
#include <fusiondepth/io/ply.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  if (argc < 10) {
    std::fprintf(stderr, "usage: %s RUN_DIR MVS_CKPT FOLDER POSES.txt FX FY CX CY OUT.ply [KEY=VALUE ...]\n", argv[0]);
    return 2;
  }
  try {
    fd::EstimatorOptions options;
    options.mvs_checkpoint = argv[2];
    options.overrides.assign(argv + 10, argv + argc);
    auto estimator = fd::DepthEstimator::from_run(argv[1], options);
    const int h = estimator.height(), w = estimator.width();

    std::vector<std::filesystem::path> files;
    for (const auto& e : std::filesystem::directory_iterator(argv[3])) {
      const auto ext = e.path().extension().string();
      if (ext == ".png" || ext == ".jpg" || ext == ".jpeg") files.push_back(e.path());
    }
    std::sort(files.begin(), files.end());
    std::vector<torch::Tensor> images, poses;
    cv::Size native;
    std::ifstream pose_file(argv[4]);
    for (const auto& path : files) {
      cv::Mat bgr = cv::imread(path.string(), cv::IMREAD_COLOR), rgb;
      if (bgr.empty()) throw std::runtime_error("cannot read image " + path.string());
      native = bgr.size();
      cv::resize(bgr, rgb, cv::Size(w, h), 0, 0, cv::INTER_AREA);
      cv::cvtColor(rgb, rgb, cv::COLOR_BGR2RGB);
      images.push_back(torch::from_blob(rgb.data, {h, w, 3}, torch::kUInt8).permute({2, 0, 1}).to(torch::kFloat32) / 255.0);
      auto pose = torch::eye(4, torch::kFloat64);
      for (int i = 0; i < 12; ++i) {
        if (!(pose_file >> pose.data_ptr<double>()[i])) throw std::runtime_error(std::string("too few poses in ") + argv[4]);
      }
      poses.push_back(pose);
    }
    // The intrinsics at the network resolution.
    const double sx = static_cast<double>(w) / native.width, sy = static_cast<double>(h) / native.height;
    const auto K = torch::tensor({std::stod(argv[5]) * sx, 0.0, std::stod(argv[7]) * sx,  //
                                  0.0, std::stod(argv[6]) * sy, std::stod(argv[8]) * sy,  //
                                  0.0, 0.0, 1.0}).reshape({3, 3}).to(torch::kFloat32);

    const auto offsets = estimator.window_offsets();
    const int lo = -offsets.front(), hi = offsets.back();
    std::vector<torch::Tensor> points, colours;
    for (int t = lo; t + hi < static_cast<int>(images.size()); ++t) {
      fd::Window window;
      window.K = K;
      window.add(0, images[t], poses[t]);
      for (int off : offsets) window.add(off, images[t + off], poses[t + off]);
      const auto fused = estimator.fuse(window);

      // Back-project the refined pixels: X = d * K^-1 [u, v, 1], then world = R X + t.
      const auto keep = fused.refined.reshape({-1});
      const auto v = torch::arange(h, torch::kFloat32).view({h, 1}).expand({h, w}).reshape({-1});
      const auto u = torch::arange(w, torch::kFloat32).view({1, w}).expand({h, w}).reshape({-1});
      const auto d = fused.depth.reshape({-1});
      const auto cam = torch::stack({(u - K[0][2]) / K[0][0] * d, (v - K[1][2]) / K[1][1] * d, d}, 1).index({keep});
      const auto pose = poses[t].to(torch::kFloat32);
      points.push_back(torch::matmul(cam, pose.slice(0, 0, 3).slice(1, 0, 3).t()) + pose.slice(0, 0, 3).select(1, 3));
      colours.push_back(images[t].reshape({3, -1}).t().index({keep}));
      std::printf("folder_to_ply: %s: %lld refined points\n", files[t].filename().c_str(),
                  static_cast<long long>(points.back().size(0)));
    }
    if (points.empty()) throw std::runtime_error("too few frames for one window of neighbours");
    fd::io::PointCloud cloud;
    cloud.points = torch::cat(points);
    cloud.colors = torch::cat(colours);
    fd::io::write_ply(argv[9], cloud);
    std::printf("folder_to_ply: %lld points -> %s\n", static_cast<long long>(cloud.points.size(0)), argv[9]);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "folder_to_ply: error: %s\n", e.what());
    return 1;
  }
}
