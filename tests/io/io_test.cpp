#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <opencv2/imgcodecs.hpp>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/colormap.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/json.h"
#include "fusiondepth/io/npy.h"
#include "fusiondepth/io/pfm.h"
#include "fusiondepth/io/plot.h"
#include "fusiondepth/io/ply.h"
#include "fusiondepth/io/preview.h"
#include "fusiondepth/io/text.h"
#include "test_utils.h"

namespace fd::io {
namespace {

using fd::testing::error_of;
using fd::testing::temp_dir;
using fd::testing::write_text;

TEST(Image, RgbRoundTripAndChannelOrder) {
  const auto dir = temp_dir();
  auto rgb = torch::zeros({3, 4, 5});
  rgb[0] = 1.0;  // pure red
  write_rgb(dir + "/red.png", rgb);
  // OpenCV sees BGR: red is the last channel.
  cv::Mat raw = cv::imread(dir + "/red.png", cv::IMREAD_COLOR);
  ASSERT_FALSE(raw.empty());
  EXPECT_EQ(raw.at<cv::Vec3b>(0, 0)[2], 255);
  EXPECT_EQ(raw.at<cv::Vec3b>(0, 0)[0], 0);
  auto back = read_rgb(dir + "/red.png");
  EXPECT_TRUE(torch::equal(back, rgb));
  auto noise = torch::rand({3, 6, 7});
  write_rgb(dir + "/noise.png", noise);
  EXPECT_LE((read_rgb(dir + "/noise.png") - noise).abs().max().item<float>(), 0.5f / 255 + 1e-6);
  ImageSize native;
  auto small = read_rgb(dir + "/noise.png", 3, 4, &native);
  EXPECT_EQ(small.sizes(), (torch::IntArrayRef{3, 3, 4}));
  EXPECT_EQ(native.width, 7);
  EXPECT_EQ(native.height, 6);
}

TEST(Image, DepthPngRoundTripsAtQuarterMillimetre) {
  const auto dir = temp_dir();
  auto depth = torch::rand({10, 12}) * 100;
  depth[0][0] = 0;     // invalid stays 0
  depth[0][1] = -5;    // negative -> 0
  depth[0][2] = 300;   // beyond 255.99 m clamps to 65535/256
  write_depth_png(dir + "/d.png", depth);
  cv::Mat raw = cv::imread(dir + "/d.png", cv::IMREAD_UNCHANGED);
  EXPECT_EQ(raw.depth(), CV_16U);
  EXPECT_EQ(raw.channels(), 1);
  auto back = read_depth_png(dir + "/d.png");
  EXPECT_EQ(back[0][0].item<float>(), 0.0f);
  EXPECT_EQ(back[0][1].item<float>(), 0.0f);
  EXPECT_FLOAT_EQ(back[0][2].item<float>(), 65535.0f / 256);
  auto rest = torch::indexing::Slice(1);
  EXPECT_LE((back.index({rest}) - depth.index({rest})).abs().max().item<float>(), 0.5f / 256 + 1e-5);
}

TEST(Image, MissingCorruptAndWrongTypeFilesNameThePath) {
  const auto dir = temp_dir();
  auto msg = error_of([&] { read_rgb(dir + "/nope.png"); });
  EXPECT_NE(msg.find(dir + "/nope.png"), std::string::npos) << msg;
  write_text(dir + "/corrupt.png", "\x89PNG garbage that is not an image");
  msg = error_of([&] { read_rgb(dir + "/corrupt.png"); });
  EXPECT_NE(msg.find("corrupt.png"), std::string::npos) << msg;
  write_text(dir + "/empty.png", "");
  EXPECT_THROW(read_depth_png(dir + "/empty.png"), core::FileError);
  // An 8-bit PNG is not a depth map.
  write_rgb(dir + "/rgb.png", torch::rand({3, 4, 4}));
  msg = error_of([&] { read_depth_png(dir + "/rgb.png"); });
  EXPECT_NE(msg.find("16-bit"), std::string::npos) << msg;
  EXPECT_NE(msg.find("rgb.png"), std::string::npos) << msg;
  // A truncated PNG.
  write_rgb(dir + "/full.png", torch::rand({3, 32, 32}));
  const auto size = std::filesystem::file_size(dir + "/full.png");
  std::filesystem::copy_file(dir + "/full.png", dir + "/trunc.png");
  std::filesystem::resize_file(dir + "/trunc.png", size / 2);
  EXPECT_THROW(read_rgb(dir + "/trunc.png"), core::FileError);
}

TEST(Image, ResizeDepthIsBilinearInInverseDepthAndSkipsInvalid) {
  auto d = torch::tensor({{1.0f, 3.0f}});
  auto r = resize_depth(d, 1, 4);
  // inverse depth 1, 1/3 -> 1, 5/6, 1/2, 1/3
  EXPECT_FLOAT_EQ(r[0][0].item<float>(), 1.0f);
  EXPECT_NEAR(r[0][1].item<float>(), 1.2f, 1e-5);
  EXPECT_NEAR(r[0][2].item<float>(), 2.0f, 1e-5);
  EXPECT_NEAR(r[0][3].item<float>(), 3.0f, 1e-5);
  // An invalid neighbour does not pull valid pixels towards 0.
  auto holes = resize_depth(torch::tensor({{2.0f, 0.0f}}), 1, 4);
  EXPECT_NEAR(holes[0][1].item<float>(), 2.0f, 1e-5);
  EXPECT_EQ(holes[0][3].item<float>(), 0.0f);
}

TEST(Npy, RoundTripsEveryDtypeAndShape) {
  const auto dir = temp_dir();
  std::vector<torch::Tensor> tensors = {
      torch::rand({3, 4}),
      torch::rand({2, 3, 4}, torch::kFloat64),
      torch::randint(-100, 100, {5}, torch::kInt32),
      torch::randint(0, 1000, {2, 2}, torch::kInt64),
      torch::randint(0, 255, {7, 1}, torch::kUInt8),
      torch::rand({4}) > 0.5,
      torch::tensor(3.5f),
  };
  for (size_t i = 0; i < tensors.size(); ++i) {
    const auto path = dir + "/t" + std::to_string(i) + ".npy";
    write_npy(path, tensors[i]);
    auto back = read_npy(path);
    EXPECT_EQ(back.scalar_type(), tensors[i].scalar_type()) << i;
    EXPECT_EQ(back.sizes(), tensors[i].sizes()) << i;
    EXPECT_TRUE(torch::equal(back, tensors[i])) << i;
    // Header length is padded so the payload is 64-byte aligned.
    EXPECT_EQ((std::filesystem::file_size(path) - static_cast<size_t>(back.numel() * back.element_size())) % 64, 0u);
  }
}

TEST(Npy, RejectsBadHeadersAndTruncatedData) {
  const auto dir = temp_dir();
  write_text(dir + "/bad.npy", "not numpy at all");
  auto msg = error_of([&] { read_npy(dir + "/bad.npy"); });
  EXPECT_NE(msg.find("bad magic"), std::string::npos) << msg;
  EXPECT_NE(msg.find("bad.npy"), std::string::npos) << msg;
  write_npy(dir + "/ok.npy", torch::rand({4, 4}));
  std::filesystem::resize_file(dir + "/ok.npy", std::filesystem::file_size(dir + "/ok.npy") - 8);
  msg = error_of([&] { read_npy(dir + "/ok.npy"); });
  EXPECT_NE(msg.find("truncated"), std::string::npos) << msg;
  std::string header = "{'descr': '<c8', 'fortran_order': False, 'shape': (2,), }";
  std::string blob = std::string("\x93NUMPY\x01\x00", 8) + static_cast<char>(header.size()) + '\0' + header;
  write_text(dir + "/complex.npy", blob + std::string(16, '\0'));
  msg = error_of([&] { read_npy(dir + "/complex.npy"); });
  EXPECT_NE(msg.find("unsupported .npy dtype '<c8'"), std::string::npos) << msg;
  header = "{'descr': '<f4', 'fortran_order': True, 'shape': (2,), }";
  blob = std::string("\x93NUMPY\x01\x00", 8) + static_cast<char>(header.size()) + '\0' + header;
  write_text(dir + "/fortran.npy", blob + std::string(8, '\0'));
  EXPECT_NE(error_of([&] { read_npy(dir + "/fortran.npy"); }).find("Fortran"), std::string::npos);
}

TEST(Pfm, RoundTripsAndStoresRowsBottomToTop) {
  const auto dir = temp_dir();
  auto depth = torch::rand({5, 7}) * 10;
  write_pfm(dir + "/d.pfm", depth);
  EXPECT_TRUE(torch::equal(read_pfm(dir + "/d.pfm"), depth));
  auto color = torch::rand({3, 4, 6});
  write_pfm(dir + "/c.pfm", color);
  EXPECT_TRUE(torch::equal(read_pfm(dir + "/c.pfm"), color));
  // The first stored row is the bottom one.
  auto ramp = torch::arange(6, torch::kFloat32).view({3, 2});
  write_pfm(dir + "/r.pfm", ramp);
  std::ifstream in(dir + "/r.pfm", std::ios::binary);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_EQ(text.compare(0, 10, "Pf\n2 3\n-1\n"), 0);
  float first = 0;
  std::memcpy(&first, text.data() + 10, 4);
  EXPECT_EQ(first, 4.0f);
}

TEST(Pfm, RejectsBadHeadersAndTruncation) {
  const auto dir = temp_dir();
  write_text(dir + "/bad.pfm", "P6\n2 2\n255\n");
  auto msg = error_of([&] { read_pfm(dir + "/bad.pfm"); });
  EXPECT_NE(msg.find("not a PFM"), std::string::npos) << msg;
  write_text(dir + "/short.pfm", std::string("Pf\n4 4\n-1\n") + std::string(20, '\0'));
  msg = error_of([&] { read_pfm(dir + "/short.pfm"); });
  EXPECT_NE(msg.find("truncated"), std::string::npos) << msg;
  EXPECT_NE(msg.find("short.pfm"), std::string::npos) << msg;
  write_text(dir + "/dims.pfm", "Pf\nx 4\n-1\n");
  EXPECT_THROW(read_pfm(dir + "/dims.pfm"), core::FileError);
  // The header alone: the same checks without reading the payload.
  msg = error_of([&] { read_pfm_info(dir + "/short.pfm"); });
  EXPECT_NE(msg.find("truncated PFM data in " + dir + "/short.pfm: expected 64 bytes, found 20"), std::string::npos) << msg;
  write_pfm(dir + "/good.pfm", torch::rand({3, 5, 7}));
  const auto info = read_pfm_info(dir + "/good.pfm");
  EXPECT_EQ(info.width, 7);
  EXPECT_EQ(info.height, 5);
  EXPECT_EQ(info.channels, 3);
  EXPECT_LT(info.scale, 0);
  EXPECT_EQ(info.offset, std::string("PF\n7 5\n-1\n").size());
}

TEST(Ply, RoundTripsPointsAndColours) {
  const auto dir = temp_dir();
  PointCloud cloud{torch::rand({100, 3}) * 20 - 10, torch::randint(0, 256, {100, 3}).to(torch::kUInt8)};
  write_ply(dir + "/c.ply", cloud);
  auto back = read_ply(dir + "/c.ply");
  EXPECT_TRUE(torch::equal(back.points, cloud.points));
  EXPECT_TRUE(torch::equal(back.colors, cloud.colors));
  write_ply(dir + "/p.ply", PointCloud{cloud.points, {}});
  auto plain = read_ply(dir + "/p.ply");
  EXPECT_FALSE(plain.colors.defined());
  write_text(dir + "/a.ply",
             "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
             "property float z\nend_header\n1 2 3\n4 5 6\n");
  auto ascii = read_ply(dir + "/a.ply");
  EXPECT_FLOAT_EQ(ascii.points[1][2].item<float>(), 6.0f);
  std::filesystem::resize_file(dir + "/c.ply", std::filesystem::file_size(dir + "/c.ply") - 10);
  EXPECT_NE(error_of([&] { read_ply(dir + "/c.ply"); }).find("truncated"), std::string::npos);
}

TEST(Colormap, IsMonotonicInLuminanceAndMarksInvalidBlack) {
  auto ramp = torch::linspace(0, 1, 50).view({1, 50});
  auto rgb = apply_colormap(ramp, 0, 1, Colormap::kMagma);
  auto luminance = 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2];
  auto steps = luminance[0].slice(0, 1) - luminance[0].slice(0, 0, -1);
  EXPECT_TRUE((steps > 0).all().item<bool>());
  EXPECT_NEAR(rgb[0][0][0].item<float>(), 0.0015f, 1e-4);
  EXPECT_NEAR(rgb[1][0][49].item<float>(), 0.9914f, 1e-4);
  auto vir = apply_colormap(ramp, 0, 1, Colormap::kViridis);
  EXPECT_NEAR(vir[2][0][0].item<float>(), 0.3294f, 1e-4);
  auto depth = torch::tensor({{1.0f, 10.0f, 0.0f}});
  auto colored = colorize_depth(depth);
  EXPECT_EQ(colored.sizes(), (torch::IntArrayRef{3, 1, 3}));
  EXPECT_EQ(colored.index({torch::indexing::Slice(), 0, 2}).abs().sum().item<float>(), 0.0f);
  // Near is brighter than far.
  EXPECT_GT(colored.index({torch::indexing::Slice(), 0, 0}).sum().item<float>(),
            colored.index({torch::indexing::Slice(), 0, 1}).sum().item<float>());
}

TEST(Text, ParsesNumbersWithPositionsAndWritesAtomically) {
  EXPECT_EQ(parse_numbers(" 1 2.5e1 -3 ", "f", 1), (std::vector<double>{1, 25, -3}));
  auto msg = error_of([] { parse_numbers("1 x2 3", "calib.txt", 4); });
  EXPECT_NE(msg.find("calib.txt:4: expected a number, got 'x2'"), std::string::npos) << msg;
  EXPECT_THROW(parse_numbers("nan", "f", 1), core::FileError);
  const auto dir = temp_dir();
  write_file_atomic(dir + "/sub/a.txt", "hello");
  EXPECT_EQ(read_lines(dir + "/sub/a.txt"), (std::vector<std::string>{"hello"}));
  write_file_atomic(dir + "/sub/a.txt", "new\ncontent\n");
  EXPECT_EQ(read_lines(dir + "/sub/a.txt").size(), 2u);
  for (const auto& e : std::filesystem::directory_iterator(dir + "/sub")) {
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << "leftover temp file";
  }
  EXPECT_THROW(write_file_atomic("/proc/fusiondepth/x.txt", "x"), core::FileError);
  EXPECT_NE(error_of([] { read_lines("/nonexistent/file.txt"); }).find("/nonexistent/file.txt"),
            std::string::npos);
}

TEST(Json, WritesOneLineReadsBackAndNamesBadFiles) {
  const auto dir = temp_dir();
  const Json value = {{"b", 1}, {"a", {1.5, NAN}}, {"label", "x"}};
  write_json(dir + "/r.json", value);
  const auto lines = read_lines(dir + "/r.json");
  ASSERT_EQ(lines.size(), 1u);
  EXPECT_EQ(lines[0], "{\"b\":1,\"a\":[1.5,null],\"label\":\"x\"}");  // keys in the order they were set
  const Json back = read_json(dir + "/r.json");
  EXPECT_EQ(back.at("b"), 1);
  EXPECT_TRUE(back.at("a")[1].is_null());
  write_file_atomic(dir + "/bad.json", "{\"a\": ");
  EXPECT_NE(error_of([&] { read_json(dir + "/bad.json"); }).find(dir + "/bad.json: not valid JSON"), std::string::npos);
  EXPECT_THROW(read_json(dir + "/missing.json"), core::FileError);
}

TEST(Plot, DrawsLinesWithAxesAndRefusesBadInput) {
  ASSERT_TRUE(plotting_available()) << "gnuplot is not on the PATH (scripts/setup.sh installs gnuplot-nox)";
  const auto dir = temp_dir();
  PlotLine a, b;
  a.title = "a";
  a.x = {0, 1, 2, 3};
  a.y = {1, 0.5, NAN, 0.1};  // the NaN is left out
  b.title = "b's rate";
  b.x = {0, 3};
  b.y = {1e-4, 1e-5};
  b.right_axis = true;
  b.dashed = true;
  PlotOptions o;
  o.title = "title";
  o.xlabel = "step";
  o.ylabel = "loss";
  o.y2label = "lr";
  o.log_y2 = true;
  write_line_plot(dir + "/p/plot.png", o, {a, b});
  const auto size = read_image_size(dir + "/p/plot.png");
  EXPECT_EQ(size.width, 800);
  EXPECT_EQ(size.height, 500);
  const auto image = read_rgb(dir + "/p/plot.png");
  EXPECT_EQ(image[0][0][0].item<float>(), 1.0f);  // white background
  // Lines, axes and text are drawn: a good share of pixels is not white.
  const double drawn = (image.sum(0) < 2.9).to(torch::kFloat64).mean().item<double>();
  EXPECT_GT(drawn, 0.01);
  for (const auto& e : std::filesystem::directory_iterator(dir + "/p")) {
    EXPECT_EQ(e.path().filename().string(), "plot.png") << "leftover temporary file";
  }
  PlotLine bad = a;
  bad.y.pop_back();
  EXPECT_THROW(write_line_plot(dir + "/x.png", o, {bad}), std::invalid_argument);
  PlotLine empty;
  empty.x = {1};
  empty.y = {NAN};
  EXPECT_THROW(write_line_plot(dir + "/x.png", o, {empty}), std::invalid_argument);
  // No gnuplot: a FileError naming the file and the package, nothing written.
  const std::string path = std::getenv("PATH");
  setenv("PATH", "/nonexistent", 1);
  const auto msg = error_of([&] { write_line_plot(dir + "/nogp.png", o, {a}); });
  setenv("PATH", path.c_str(), 1);
  EXPECT_NE(msg.find(dir + "/nogp.png: gnuplot not found"), std::string::npos) << msg;
  EXPECT_FALSE(std::filesystem::exists(dir + "/nogp.png"));
}

TEST(PreviewSheet, LabelsPanelsAndDrawsColourBars) {
  const auto rgb = torch::full({3, 48, 96}, 0.5f);
  const auto depth = torch::full({48, 96}, 10.0f);
  // Side by side: panel widths add up, one bar row under them.
  PreviewSheet row(/*side_by_side=*/true);
  row.add("input", rgb);
  row.add("depth", colorize_depth(depth, 0.2), depth_scale(0.2));
  const auto a = row.image();
  EXPECT_EQ(a.sizes(), (std::vector<int64_t>{3, 48 + PreviewSheet::kBarHeight, 2 * 96}));
  // The label is written on the panel (white text on a darkened box), the rest is untouched.
  const auto corner = a.index({torch::indexing::Slice(), torch::indexing::Slice(0, 12), torch::indexing::Slice(0, 30)});
  EXPECT_GT(corner.max().item<float>(), 0.9f);
  EXPECT_LT(corner.min().item<float>(), 0.3f);
  EXPECT_NEAR(a[0][40][80].item<float>(), 0.5f, 1.0f / 255);
  // No bar under the photo (white), a gradient under the depth panel: dark far (left), bright near.
  const int y = 48 + 10;
  EXPECT_EQ(a.index({torch::indexing::Slice(), y, 50}).min().item<float>(), 1.0f);
  const auto far = a.index({torch::indexing::Slice(), y, 96 + 45}).sum().item<float>();
  const auto near = a.index({torch::indexing::Slice(), y, 2 * 96 - 10}).sum().item<float>();
  EXPECT_LT(far, near);
  // Stacked: heights add up, panels sharing a scale share one bar.
  PreviewSheet column(/*side_by_side=*/false);
  column.add("gt", colorize_depth(depth, 0.2), depth_scale(0.2));
  column.add("pred", colorize_depth(depth, 0.2), depth_scale(0.2));
  column.add("std", rgb, value_scale("std / depth", 0, 0.3));
  EXPECT_EQ(column.image().sizes(), (std::vector<int64_t>{3, 3 * 48 + PreviewSheet::kBarHeight, 96}));
  PreviewSheet plain(/*side_by_side=*/false);
  plain.add("a", rgb);
  EXPECT_EQ(plain.image().sizes(), rgb.sizes());  // no scale, no bar
  PreviewSheet mismatched(/*side_by_side=*/true);
  mismatched.add("a", rgb);
  mismatched.add("b", torch::zeros({3, 24, 96}));
  EXPECT_THROW(mismatched.image(), std::invalid_argument);
  EXPECT_THROW(PreviewSheet(true).image(), std::invalid_argument);
}

}  // namespace
}  // namespace fd::io
