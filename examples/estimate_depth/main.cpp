// The DepthNet of a trained run on one image of your own: its depth as a 16-bit PNG (metres * 256,
// KITTI's convention) at the image's size, and the median depth and relative uncertainty.
//
//   estimate_depth RUN_DIR IMAGE OUT.png
#include <fusiondepth/api/depth_estimator.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cstdio>
#include <exception>

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: %s RUN_DIR IMAGE OUT.png\n", argv[0]);
    return 2;
  }
  try {
    auto estimator = fd::DepthEstimator::from_run(argv[1]);

    cv::Mat bgr = cv::imread(argv[2], cv::IMREAD_COLOR);
    if (bgr.empty()) throw std::runtime_error(std::string("cannot read image ") + argv[2]);
    cv::Mat rgb;
    cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
    const auto image = torch::from_blob(rgb.data, {rgb.rows, rgb.cols, 3}, torch::kUInt8)
                           .permute({2, 0, 1}).to(torch::kFloat32) / 255.0;  // [3,H,W] in [0,1]

    const auto result = estimator.estimate(image);  // at the network resolution
    cv::Mat depth(estimator.height(), estimator.width(), CV_32F, result.depth.contiguous().data_ptr<float>());
    cv::Mat native, png;
    cv::resize(depth, native, bgr.size(), 0, 0, cv::INTER_NEAREST);
    native.convertTo(png, CV_16U, 256.0);
    if (!cv::imwrite(argv[3], png)) throw std::runtime_error(std::string("cannot write ") + argv[3]);

    std::printf("estimate_depth: %s: median depth %.2f m", argv[2], result.depth.median().item<double>());
    if (result.inv_depth_std.defined()) {  // sigma_z / z: the relative std of depth, to first order
      std::printf(", median relative uncertainty %.3f", (result.inv_depth_std * result.depth).median().item<double>());
    }
    std::printf(" -> %s\n", argv[3]);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "estimate_depth: error: %s\n", e.what());
    return 1;
  }
}
