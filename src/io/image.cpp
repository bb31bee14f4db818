#include "fusiondepth/io/image.h"

#include <torch/torch.h>

#include <cctype>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/text.h"
#include "mat.h"

namespace fd::io {

namespace {

cv::Mat imread_checked(const std::string& path, int flags) {
  FD_CHECK_FILE(std::filesystem::exists(path), "image not found: ", path);
  // A PNG's header and end are checked first: a clearer message for a truncated or foreign file,
  // and no libpng complaint on stderr besides ours.
  std::string ext = std::filesystem::path(path).extension().string();
  for (auto& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (ext == ".png") read_png_info(path);
  cv::Mat image;
  try {
    image = cv::imread(path, flags);
  } catch (const cv::Exception& e) {
    FD_CHECK_FILE(false, "cannot decode image ", path, ": ", e.what());
  }
  FD_CHECK_FILE(!image.empty(), "cannot decode image ", path, " (missing, empty, truncated or not an image)");
  return image;
}

void imwrite_checked(const std::string& path, const cv::Mat& image) {
  const std::filesystem::path p(path);
  if (p.has_parent_path()) create_directories(p.parent_path().string());
  // Encoded in memory and written by write_file_atomic: cv::imwrite does not report a failed
  // flush (a full disk) and leaves a torn file under the final name.
  std::vector<uchar> bytes;
  bool ok = false;
  try {
    ok = cv::imencode(p.extension().string(), image, bytes);
  } catch (const cv::Exception& e) {
    FD_CHECK_FILE(false, "cannot write image ", path, ": ", e.what());
  }
  FD_CHECK_FILE(ok, "cannot write image ", path, ": encoding failed");
  write_file_atomic(path, std::string(bytes.begin(), bytes.end()), /*durable=*/false);
}

}  // namespace

PngInfo read_png_info(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  FD_CHECK_FILE(in.good(), "cannot open image ", path, ": ",
                std::filesystem::exists(path) ? "file is not readable" : "file not found");
  const auto size = static_cast<int64_t>(in.tellg());
  FD_CHECK_FILE(size > 0, "image ", path, " is empty");
  unsigned char head[33] = {};
  in.seekg(0);
  in.read(reinterpret_cast<char*>(head), sizeof(head));
  static const unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  FD_CHECK_FILE(in.gcount() >= 8 && std::memcmp(head, kSignature, 8) == 0, "image ", path,
                " is not a PNG file (wrong signature)");
  FD_CHECK_FILE(in.gcount() == 33 && std::memcmp(head + 12, "IHDR", 4) == 0, "image ", path,
                " is truncated or corrupt (no IHDR header)");
  auto be32 = [&](int at) {
    return (uint32_t{head[at]} << 24) | (uint32_t{head[at + 1]} << 16) | (uint32_t{head[at + 2]} << 8) |
           uint32_t{head[at + 3]};
  };
  PngInfo info;
  const uint32_t width = be32(16), height = be32(20);
  FD_CHECK_FILE(width > 0 && height > 0 && width < (1u << 20) && height < (1u << 20), "image ", path,
                " has an invalid size ", width, "x", height, " in its header");
  info.width = static_cast<int>(width);
  info.height = static_cast<int>(height);
  info.bit_depth = head[24];
  switch (head[25]) {
    case 0: info.channels = 1; break;
    case 2: info.channels = 3; break;
    case 3: info.channels = 3; break;
    case 4: info.channels = 2; break;
    case 6: info.channels = 4; break;
    default: FD_CHECK_FILE(false, "image ", path, " has an invalid PNG colour type ", int{head[25]});
  }
  // A PNG ends with the 12-byte IEND chunk: length 0, "IEND", CRC ae 42 60 82.
  static const unsigned char kIend[12] = {0, 0, 0, 0, 'I', 'E', 'N', 'D', 0xae, 0x42, 0x60, 0x82};
  unsigned char tail[12] = {};
  FD_CHECK_FILE(size >= 33 + 12, "image ", path, " is truncated (", size, " bytes)");
  in.seekg(size - 12);
  in.read(reinterpret_cast<char*>(tail), sizeof(tail));
  FD_CHECK_FILE(in.gcount() == 12 && std::memcmp(tail, kIend, 12) == 0, "image ", path,
                " is truncated (no IEND chunk at the end of its ", size, " bytes)");
  return info;
}

ImageSize read_image_size(const std::string& path) {
  const cv::Mat image = imread_checked(path, cv::IMREAD_UNCHANGED);
  return {image.cols, image.rows};
}

namespace detail {

torch::Tensor bgr_to_rgb_tensor(cv::Mat bgr, int height, int width) {
  if (height > 0 && width > 0 && (bgr.rows != height || bgr.cols != width)) {
    const bool shrink = width < bgr.cols && height < bgr.rows;
    cv::Mat resized;
    cv::resize(bgr, resized, cv::Size(width, height), 0, 0,
               shrink ? cv::INTER_AREA : cv::INTER_LINEAR);
    bgr = resized;
  }
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  auto t = torch::from_blob(rgb.data, {rgb.rows, rgb.cols, 3}, torch::kUInt8);
  return t.permute({2, 0, 1}).to(torch::kFloat32).div_(255.0).contiguous();
}

cv::Mat rgb_tensor_to_bgr(const torch::Tensor& rgb) {
  TORCH_CHECK(rgb.dim() == 3 && rgb.size(0) == 3, "expected an RGB image [3,H,W], got ", rgb.sizes());
  auto hwc = (rgb.detach().to(torch::kCPU, torch::kFloat32).clamp(0, 1) * 255.0)
                 .round()
                 .to(torch::kUInt8)
                 .permute({1, 2, 0})
                 .contiguous();
  cv::Mat image(static_cast<int>(hwc.size(0)), static_cast<int>(hwc.size(1)), CV_8UC3,
                hwc.data_ptr<uint8_t>());
  cv::Mat bgr;
  cv::cvtColor(image, bgr, cv::COLOR_RGB2BGR);
  return bgr;
}

}  // namespace detail

torch::Tensor read_rgb(const std::string& path, int height, int width, ImageSize* native) {
  cv::Mat bgr = imread_checked(path, cv::IMREAD_COLOR);
  if (native != nullptr) *native = {bgr.cols, bgr.rows};
  FD_CHECK_FILE(bgr.depth() == CV_8U, "expected an 8-bit colour image: ", path);
  return detail::bgr_to_rgb_tensor(bgr, height, width);
}

void write_rgb(const std::string& path, const torch::Tensor& rgb) {
  TORCH_CHECK(rgb.dim() == 3 && rgb.size(0) == 3, "write_rgb expects [3,H,W], got ", rgb.sizes());
  imwrite_checked(path, detail::rgb_tensor_to_bgr(rgb));
}

torch::Tensor read_depth_png(const std::string& path) {
  const cv::Mat image = imread_checked(path, cv::IMREAD_UNCHANGED);
  FD_CHECK_FILE(image.depth() == CV_16U && image.channels() == 1,
                "expected a 16-bit single-channel depth PNG (depth*256): ", path, " has ",
                image.channels(), " channel(s) of ", image.depth() == CV_8U ? "8" : "other", "-bit");
  cv::Mat depth;
  image.convertTo(depth, CV_32F, 1.0 / 256.0);
  return torch::from_blob(depth.data, {depth.rows, depth.cols}, torch::kFloat32).clone();
}

void write_depth_png(const std::string& path, const torch::Tensor& depth) {
  TORCH_CHECK(depth.dim() == 2, "write_depth_png expects [H,W], got ", depth.sizes());
  auto d = depth.detach().to(torch::kCPU, torch::kFloat64);
  d = torch::where(torch::isfinite(d) & (d > 0), d, torch::zeros_like(d));
  auto v = (d * 256.0).round().clamp(0, 65535).to(torch::kInt32).contiguous();
  cv::Mat image(static_cast<int>(v.size(0)), static_cast<int>(v.size(1)), CV_32S, v.data_ptr<int>());
  cv::Mat out;
  image.convertTo(out, CV_16U);
  imwrite_checked(path, out);
}

torch::Tensor read_gray_u8(const std::string& path) {
  const cv::Mat image = imread_checked(path, cv::IMREAD_UNCHANGED);
  FD_CHECK_FILE(image.depth() == CV_8U && image.channels() == 1,
                "expected an 8-bit single-channel PNG: ", path);
  return torch::from_blob(const_cast<uint8_t*>(image.ptr<uint8_t>()), {image.rows, image.cols},
                          torch::kUInt8)
      .clone();
}

torch::Tensor resize_depth(const torch::Tensor& depth, int height, int width) {
  TORCH_CHECK(depth.dim() == 2, "resize_depth expects [H,W], got ", depth.sizes());
  if (depth.size(0) == height && depth.size(1) == width) return depth;
  namespace F = torch::nn::functional;
  auto resize = [&](const torch::Tensor& t) {
    return F::interpolate(t.unsqueeze(0).unsqueeze(0), F::InterpolateFuncOptions()
                                                           .size(std::vector<int64_t>{height, width})
                                                           .mode(torch::kBilinear)
                                                           .align_corners(false))
        .squeeze(0)
        .squeeze(0);
  };
  auto d = depth.to(torch::kFloat32);
  auto valid = (d > 0) & torch::isfinite(d);
  auto inv = torch::where(valid, 1.0 / d.clamp_min(1e-12), torch::zeros_like(d));
  auto weight = resize(valid.to(torch::kFloat32));
  auto inv_r = resize(inv) / weight.clamp_min(1e-12);
  return torch::where((weight > 1e-6) & (inv_r > 0), 1.0 / inv_r.clamp_min(1e-12), torch::zeros_like(inv_r));
}

}  // namespace fd::io
