#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>

#include "fusiondepth/core/check.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/data/velodyne.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/text.h"
#include "test_utils.h"

namespace fd::data {
namespace {

using fd::testing::error_of;
using fd::testing::temp_dir;
using fd::testing::write_text;
namespace fs = std::filesystem;

constexpr double kFx = 100, kCx = 31.5, kCy = 15.5, kBaseline2 = 0.06;

std::string calib_text(bool with_tr = true, int p2_numbers = 12) {
  char p2[256];
  std::snprintf(p2, sizeof(p2), "P2: %g 0 %g %g 0 %g %g 0 0 0 1 0", kFx, kCx, kFx * kBaseline2, kFx, kCy);
  std::string p2s = p2;
  if (p2_numbers < 12) p2s = p2s.substr(0, p2s.rfind(' '));
  std::string text = "P0: 100 0 31.5 0 0 100 15.5 0 0 0 1 0\nP1: 100 0 31.5 -54 0 100 15.5 0 0 0 1 0\n" +
                     p2s + "\nP3: 100 0 31.5 -48 0 100 15.5 0 0 0 1 0\n";
  if (with_tr) text += "Tr: 0 -1 0 0 0 0 -1 -0.08 1 0 0 -0.27\n";
  return text;
}

// A tiny sequence: `frames` 64x32 images, the camera moving 1 m forward per frame.
void make_sequence(const std::string& root, const std::string& id, int frames, bool depth = true) {
  const std::string dir = sequence_dir(root, id);
  write_text(dir + "/calib.txt", calib_text());
  std::string times, poses;
  for (int f = 0; f < frames; ++f) {
    times += std::to_string(0.1 * f) + "\n";
    poses += "1 0 0 0 0 1 0 0 0 0 1 " + std::to_string(f) + "\n";
    auto image = torch::full({3, 32, 64}, f / 10.0);
    io::write_rgb(dir + "/image_2/" + frame_name(f) + ".png", image);
    if (depth) io::write_depth_png(dir + "/depth_2/" + frame_name(f) + ".png", torch::full({32, 64}, 5.0 + f));
  }
  write_text(dir + "/times.txt", times);
  write_text(root + "/poses/" + id + ".txt", poses);
}

DatasetOptions tiny_options(const std::string& root) {
  DatasetOptions o;
  o.root = root;
  o.height = 32;
  o.width = 32;
  o.frame_ids = {0, -1, 1};
  return o;
}

TEST(KittiCalibration, ParsesRowsIntrinsicsAndCameraOffset) {
  const auto dir = temp_dir();
  write_text(dir + "/calib.txt", calib_text());
  const auto calib = read_calibration(dir + "/calib.txt");
  auto K = calib.K(2);
  EXPECT_DOUBLE_EQ(K[0][0].item<double>(), kFx);
  EXPECT_DOUBLE_EQ(K[1][2].item<double>(), kCy);
  // T_cam2_from_cam0 is a translation of P2[0,3]/P2[0,0] = +0.06 m along x.
  EXPECT_NEAR(calib.cam0_from_cam(2)[0][3].item<double>(), -kBaseline2, 1e-12);
  EXPECT_NEAR(calib.cam0_from_cam(1)[0][3].item<double>(), 0.54, 1e-12);
  EXPECT_DOUBLE_EQ(calib.Tr[2][0].item<double>(), 1.0);
  EXPECT_DOUBLE_EQ(calib.Tr[3][3].item<double>(), 1.0);
}

TEST(KittiCalibration, MalformedFilesNameTheFileAndLine) {
  const auto dir = temp_dir();
  write_text(dir + "/short.txt", calib_text(true, 11));
  auto msg = error_of([&] { read_calibration(dir + "/short.txt"); });
  EXPECT_NE(msg.find("short.txt:3: row P2 must have 12 numbers"), std::string::npos) << msg;
  write_text(dir + "/notr.txt", calib_text(false));
  msg = error_of([&] { read_calibration(dir + "/notr.txt"); });
  EXPECT_NE(msg.find("missing row 'Tr:'"), std::string::npos) << msg;
  write_text(dir + "/text.txt", "P2: 1 2 three\n");
  msg = error_of([&] { read_calibration(dir + "/text.txt"); });
  EXPECT_NE(msg.find("text.txt:1: expected a number, got 'three'"), std::string::npos) << msg;
  msg = error_of([&] { read_calibration(dir + "/missing.txt"); });
  EXPECT_NE(msg.find("missing.txt"), std::string::npos) << msg;
}

TEST(KittiPoses, ReadsMatricesAndRejectsShortLines) {
  const auto dir = temp_dir();
  write_text(dir + "/p.txt", "1 0 0 1 0 1 0 2 0 0 1 3\n1 0 0 4 0 1 0 5 0 0 1 6\n");
  auto poses = read_poses(dir + "/p.txt");
  ASSERT_EQ(poses.sizes(), (torch::IntArrayRef{2, 4, 4}));
  EXPECT_DOUBLE_EQ(poses[1][2][3].item<double>(), 6.0);
  EXPECT_DOUBLE_EQ(poses[0][3][3].item<double>(), 1.0);
  write_text(dir + "/bad.txt", "1 0 0 1 0 1 0 2 0 0 1 3\n1 0 0 4 0 1 0 5 0 0 1\n");
  auto msg = error_of([&] { read_poses(dir + "/bad.txt"); });
  EXPECT_NE(msg.find("bad.txt:2: a pose line must have 12 numbers"), std::string::npos) << msg;
  write_text(dir + "/nan.txt", "1 0 0 1 0 1 0 2 0 0 1 x\n");
  EXPECT_NE(error_of([&] { read_poses(dir + "/nan.txt"); }).find("nan.txt:1"), std::string::npos);
}

TEST(KittiOdometry, SkipsFramesWhoseNeighboursAreOutsideAndLoadsSamples) {
  const auto root = temp_dir();
  make_sequence(root, "00", 5);
  make_sequence(root, "03", 4);
  KittiReadOptions read;
  read.load_depth = true;
  KittiOdometry dataset(tiny_options(root), {"00", "03"}, read);
  // 00: frames 1..3, 03: frames 1..2.
  ASSERT_EQ(dataset.size(), 5u);
  EXPECT_EQ(dataset.items()[0].frame, 1);
  EXPECT_EQ(dataset.items()[2].frame, 3);
  EXPECT_EQ(dataset.items()[3].frame, 1);
  auto s = dataset.get(1);  // sequence 00, frame 2
  EXPECT_EQ(s.sequence, "00");
  EXPECT_EQ(s.frame, 2);
  ASSERT_EQ(s.images.size(), 3u);
  EXPECT_EQ(s.images[0].sizes(), (torch::IntArrayRef{3, 32, 32}));
  EXPECT_NEAR(s.images[s.slot(-1)].mean().item<float>(), 0.1f, 0.003f);
  EXPECT_NEAR(s.images[s.slot(1)].mean().item<float>(), 0.3f, 0.003f);
  // GT depth stays at its native size.
  EXPECT_EQ(s.depth.sizes(), (torch::IntArrayRef{1, 32, 64}));
  EXPECT_FLOAT_EQ(s.depth[0][0][0].item<float>(), 7.0f);
  // K from P2, scaled from 64x32 to 32x32 (pixel-centre convention).
  EXPECT_NEAR(s.K[0][0].item<float>(), kFx * 0.5, 1e-4);
  EXPECT_NEAR(s.K[1][1].item<float>(), kFx, 1e-4);
  EXPECT_NEAR(s.K[0][2].item<float>(), (kCx + 0.5) * 0.5 - 0.5, 1e-4);
  // Camera-2 poses: world_from_cam0 * cam0_from_cam2.
  auto pose = s.poses[0];
  EXPECT_DOUBLE_EQ(pose[2][3].item<double>(), 2.0);
  EXPECT_NEAR(pose[0][3].item<double>(), -kBaseline2, 1e-12);
}

// Both colour cameras: each sequence is read once per camera, camera 3 from image_3 with P3's K and
// world_from_cam0 * cam0_from_cam3 (x + 0.48 m in this calib, camera 2: x - 0.06 m); the samples
// say their camera; GT depth exists for camera 2 only.
TEST(KittiOdometry, ReadsBothCamerasWithTheirOwnIntrinsicsAndPoses) {
  const auto root = temp_dir();
  make_sequence(root, "00", 6);
  const auto dir = sequence_dir(root, "00");
  std::string calib = calib_text();
  calib.replace(calib.find("P3: 100 0 31.5"), 14, "P3: 100 0 29.5");
  write_text(dir + "/calib.txt", calib);
  for (int f = 0; f < 6; ++f) io::write_rgb(dir + "/image_3/" + frame_name(f) + ".png", torch::full({3, 32, 64}, 0.9));
  const auto o = tiny_options(root);
  KittiReadOptions read;
  read.cameras = {2, 3};
  KittiOdometry both(o, {"00"}, read);
  KittiOdometry left(o, {"00"});
  ASSERT_EQ(left.size(), 4u);
  ASSERT_EQ(both.size(), 8u);
  int seen[4] = {0, 0, 0, 0};
  for (size_t i = 0; i < both.size(); ++i) {
    const auto s = both.get(i);
    ASSERT_TRUE(s.camera == 2 || s.camera == 3);
    ++seen[s.camera];
    const auto t = s.poses[0].index({torch::indexing::Slice(0, 3), 3});
    const double x = s.camera == 2 ? -kBaseline2 : 0.48;
    EXPECT_NEAR(t[0].item<double>(), x, 1e-9) << "camera " << s.camera;
    EXPECT_NEAR(t[2].item<double>(), s.frame, 1e-9);
    // cx scales with the image about pixel centres, (cx + 0.5) * 32 / 64 - 0.5: P2's 31.5 -> 15.5,
    // P3's 29.5 -> 14.5.
    EXPECT_NEAR(s.K[0][2].item<double>(), s.camera == 2 ? 15.5 : 14.5, 1e-5);
    EXPECT_NEAR(s.images[0].mean().item<double>(), s.camera == 2 ? s.frame / 10.0 : 0.9, 0.01);
  }
  EXPECT_EQ(seen[2], 4);
  EXPECT_EQ(seen[3], 4);
  KittiReadOptions depth = read;
  depth.load_depth = true;
  const auto msg = error_of([&] { KittiOdometry d(o, {"00"}, depth); });
  EXPECT_NE(msg.find("exists for camera 2 only"), std::string::npos) << msg;
  read.cameras = {3};
  fs::remove(dir + "/image_3/000004.png");
  const auto missing = error_of([&] { KittiOdometry d(o, {"00"}, read); });
  EXPECT_NE(missing.find("image_3"), std::string::npos) << missing;
}

// data.val_stride = N holds out the target frames f % N == N - 1 of the training sequences: the
// training and validation splits are disjoint and together every sample; without a stride both
// are the whole set. Bad cameras and strides are refused naming the key.
TEST(KittiOdometry, ValidationSplitHoldsOutEveryNthFrame) {
  const auto root = temp_dir();
  make_sequence(root, "00", 23, /*depth=*/false);
  auto o = tiny_options(root);
  using Split = KittiReadOptions::Split;
  EXPECT_EQ(KittiOdometry(o, {"00"}, training_read_options(o, Split::kTrain, true)).size(), 21u);
  o.val_stride = 5;
  KittiOdometry train(o, {"00"}, training_read_options(o, Split::kTrain, true));
  KittiOdometry val(o, {"00"}, training_read_options(o, Split::kValidation, true));
  KittiOdometry all(o, {"00"});
  ASSERT_EQ(all.size(), 21u);  // frames 1..21 have t-1 and t+1
  ASSERT_EQ(val.size(), 4u);
  EXPECT_EQ(train.size(), 17u);
  std::vector<int> held;
  for (const auto& item : val.items()) held.push_back(item.frame);
  EXPECT_EQ(held, (std::vector<int>{4, 9, 14, 19}));
  for (const auto& item : train.items()) {
    EXPECT_NE(item.frame % 5, 4) << item.frame;
  }
  auto bad = tiny_options(root);
  bad.val_stride = 1;
  EXPECT_NE(error_of([&] { bad.Check(); }).find("data.val_stride"), std::string::npos);
  bad = tiny_options(root);
  bad.cameras = {4};
  EXPECT_NE(error_of([&] { bad.Check(); }).find("data.cameras"), std::string::npos);
  bad.cameras = {2, 2};
  EXPECT_NE(error_of([&] { bad.Check(); }).find("must not repeat camera 2"), std::string::npos);
}

TEST(KittiOdometry, Monodepth2FixedIntrinsicsByConfig) {
  const auto root = temp_dir();
  make_sequence(root, "00", 3, false);
  auto options = tiny_options(root);
  options.intrinsics = "monodepth2";
  KittiOdometry dataset(options, {"00"});
  EXPECT_NEAR(dataset.get(0).K[0][0].item<float>(), 0.58 * 32, 1e-4);
}

TEST(KittiOdometry, ValidatesTheDatasetUpFront) {
  const auto root = temp_dir();
  make_sequence(root, "00", 4);
  const std::string dir = sequence_dir(root, "00");
  // Missing sequence.
  auto msg = error_of([&] { KittiOdometry(tiny_options(root), {"05"}); });
  EXPECT_NE(msg.find("sequences/05"), std::string::npos) << msg;
  // Poses file with too few lines.
  write_text(root + "/poses/00.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n");
  msg = error_of([&] { KittiOdometry(tiny_options(root), {"00"}); });
  EXPECT_NE(msg.find("poses/00.txt: 1 poses but"), std::string::npos) << msg;
  // Missing poses are fine unless required.
  std::filesystem::remove(root + "/poses/00.txt");
  EXPECT_NO_THROW(KittiOdometry(tiny_options(root), {"00"}));
  KittiReadOptions need_poses;
  need_poses.require_poses = true;
  msg = error_of([&] { KittiOdometry(tiny_options(root), {"00"}, need_poses); });
  EXPECT_NE(msg.find("poses file not found"), std::string::npos) << msg;
  // An image missing from image_2.
  make_sequence(root, "01", 4);
  std::filesystem::remove(sequence_dir(root, "01") + "/image_2/000002.png");
  msg = error_of([&] { KittiOdometry(tiny_options(root), {"01"}); });
  EXPECT_NE(msg.find("image_2: 3 images but"), std::string::npos) << msg;
  // Missing GT depth when requested.
  make_sequence(root, "02", 4);
  std::filesystem::remove(sequence_dir(root, "02") + "/depth_2/000003.png");
  KittiReadOptions depth;
  depth.load_depth = true;
  msg = error_of([&] { KittiOdometry(tiny_options(root), {"02"}, depth); });
  EXPECT_NE(msg.find("depth_2/000003.png"), std::string::npos) << msg;
  // Calib with a short row.
  make_sequence(root, "04", 4);
  write_text(sequence_dir(root, "04") + "/calib.txt", calib_text(true, 11));
  msg = error_of([&] { KittiOdometry(tiny_options(root), {"04"}); });
  EXPECT_NE(msg.find("04/calib.txt:3"), std::string::npos) << msg;
  // A sequence too short for the frame offsets.
  make_sequence(root, "06", 2);
  msg = error_of([&] { KittiOdometry(tiny_options(root), {"06"}); });
  EXPECT_NE(msg.find("neighbours"), std::string::npos) << msg;
}

// Found up front from the PNG headers, before any sample is read; and if a file changes after
// the dataset was opened, get() still names it.
TEST(KittiOdometry, ImageOfTheWrongSizeIsNamed) {
  const auto root = temp_dir();
  make_sequence(root, "00", 4);
  const auto path = sequence_dir(root, "00") + "/image_2/000002.png";
  const auto good = torch::rand({3, 32, 64});
  io::write_rgb(path, torch::rand({3, 30, 64}));
  auto msg = error_of([&] { KittiOdometry(tiny_options(root), {"00"}); });
  EXPECT_NE(msg.find("image " + path + " is 64x30 but 000000.png of the sequence is 64x32"), std::string::npos) << msg;
  io::write_rgb(path, good);
  KittiOdometry dataset(tiny_options(root), {"00"});
  io::write_rgb(path, torch::rand({3, 30, 64}));
  msg = error_of([&] { dataset.get(0); });  // frame 1 uses frame 2
  EXPECT_NE(msg.find("000002.png: image is 64x30"), std::string::npos) << msg;
}

// data.skip_bad_frames: a bad frame is dropped with every sample that needs it, instead of an error.
TEST(KittiOdometry, SkipBadFramesDropsTheSamplesThatNeedThem) {
  const auto root = temp_dir();
  make_sequence(root, "00", 7);  // samples: targets 1..5
  const auto dir = sequence_dir(root, "00") + "/image_2/";
  write_text(dir + "000000.png", "");                    // used only by target 1
  io::write_rgb(dir + "000004.png", torch::rand({3, 30, 64}));  // used by targets 3, 4, 5
  auto o = tiny_options(root);
  EXPECT_NE(error_of([&] { KittiOdometry(o, {"00"}); }).find(dir + "000000.png is empty"), std::string::npos);
  o.skip_bad_frames = true;
  KittiOdometry dataset(o, {"00"});
  ASSERT_EQ(dataset.size(), 1u);
  EXPECT_EQ(dataset.get(0).frame, 2);
  // Nothing usable at all is still an error.
  for (int f = 0; f < 7; ++f) write_text(dir + frame_name(f) + ".png", "x");
  EXPECT_NE(error_of([&] { KittiOdometry(o, {"00"}); }).find("no readable image"), std::string::npos);
}

TEST(Image, PngInfoReadsHeadersAndRejectsTruncatedOrForeignFiles) {
  const auto dir = temp_dir();
  io::write_rgb(dir + "/rgb.png", torch::rand({3, 5, 7}));
  io::write_depth_png(dir + "/depth.png", torch::full({4, 6}, 2.0));
  const auto rgb = io::read_png_info(dir + "/rgb.png");
  EXPECT_EQ(rgb.width, 7);
  EXPECT_EQ(rgb.height, 5);
  EXPECT_EQ(rgb.bit_depth, 8);
  EXPECT_EQ(rgb.channels, 3);
  const auto depth = io::read_png_info(dir + "/depth.png");
  EXPECT_EQ(depth.bit_depth, 16);
  EXPECT_EQ(depth.channels, 1);
  std::string content;
  {
    std::ifstream in(dir + "/rgb.png", std::ios::binary);
    content.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  io::write_file_atomic(dir + "/cut.png", content.substr(0, content.size() - 5));
  io::write_file_atomic(dir + "/empty.png", "");
  io::write_file_atomic(dir + "/text.png", "hello, not a png at all, but long enough to have a header");
  EXPECT_NE(error_of([&] { io::read_png_info(dir + "/cut.png"); }).find(dir + "/cut.png is truncated"), std::string::npos);
  EXPECT_NE(error_of([&] { io::read_png_info(dir + "/empty.png"); }).find("is empty"), std::string::npos);
  EXPECT_NE(error_of([&] { io::read_png_info(dir + "/text.png"); }).find("is not a PNG file"), std::string::npos);
  EXPECT_NE(error_of([&] { io::read_png_info(dir + "/none.png"); }).find("file not found"), std::string::npos);
}

TEST(Collate, StacksSamplesAndComputesRelativePoses) {
  const auto root = temp_dir();
  make_sequence(root, "00", 5);
  KittiOdometry dataset(tiny_options(root), {"00"});
  auto batch = collate({dataset.get(0), dataset.get(2)});
  EXPECT_EQ(batch.size(), 2);
  EXPECT_EQ(batch.image(1).sizes(), (torch::IntArrayRef{2, 3, 32, 32}));
  EXPECT_TRUE(torch::allclose(torch::bmm(batch.K, batch.inv_K), torch::eye(4).expand({2, 4, 4}), 1e-5, 1e-5));
  // The camera moves +1 m in z per frame: a target point is 1 m closer in frame +1.
  auto rel = batch.src_from_tgt(1);
  EXPECT_NEAR(rel[0][2][3].item<float>(), -1.0f, 1e-6);
  EXPECT_NEAR(batch.src_from_tgt(-1)[1][2][3].item<float>(), 1.0f, 1e-6);
  EXPECT_EQ(batch.frames, (std::vector<int>{1, 3}));
}

}  // namespace
}  // namespace fd::data

#include "fusiondepth/data/synthetic.h"
#include "fusiondepth/geometry/projection.h"

namespace fd::data {
namespace {

// The renderer, the reader and the geometry agree on every convention (K, pixel centres, camera-2
// poses): warping frame t+1 into t with the GT depth reproduces t on static textured pixels, and a
// wrong depth does not.
TEST(KittiOdometry, ReadsSyntheticDataWhoseGeometryIsConsistent) {
  const auto root = temp_dir();
  SyntheticOptions so;
  so.sequences = {"00"};
  so.frames = 6;
  so.height = 96;
  so.width = 320;
  so.seed = 1;
  so.velodyne = false;
  make_synthetic(root, so);
  DatasetOptions options;
  options.root = root;
  options.height = 96;
  options.width = 320;
  options.frame_ids = {0, 1};
  KittiReadOptions read;
  read.load_depth = true;
  read.require_poses = true;
  KittiOdometry dataset(options, {"00"}, read);
  ASSERT_EQ(dataset.size(), 5u);
  auto batch = collate({dataset.get(2)});
  const auto labels = io::read_gray_u8(sequence_dir(root, "00") + "/label_2/000002.png");
  auto static_textured = (labels == static_cast<int>(SyntheticLabel::kRoad)) |
                         (labels == static_cast<int>(SyntheticLabel::kSidewalk)) |
                         (labels == static_cast<int>(SyntheticLabel::kFacade)) |
                         (labels == static_cast<int>(SyntheticLabel::kParkedCar));
  auto error_with = [&](const torch::Tensor& depth) {
    auto warp = geometry::warp_to_target(batch.image(1), depth, batch.inv_K, batch.K, batch.src_from_tgt(1));
    auto err = (warp.image - batch.image(0)).abs().mean(1)[0];  // [H,W]
    auto mask = static_textured & warp.valid[0][0] & (batch.depth[0][0] > 0);
    EXPECT_GT(mask.sum().item<int64_t>(), 2000);
    return err.masked_select(mask).mean().item<double>();
  };
  const double good = error_with(batch.depth);
  const double bad = error_with(batch.depth * 0.7);
  EXPECT_LT(good, 0.03);
  EXPECT_GT(bad, 2 * good);
}

}  // namespace
}  // namespace fd::data
