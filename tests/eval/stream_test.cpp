// Streaming inference and its inputs: the voxel grid, video files, frame sources, and fused
// inference on a video against the same frames read from the image folder.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <unistd.h>
#include <vector>

#include "fusiondepth/api/depth_estimator.h"
#include "fusiondepth/config/config.h"
#include "fusiondepth/data/frame_source.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/data/synthetic.h"
#include "fusiondepth/eval/stream_infer.h"
#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/geometry/voxel_grid.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/npy.h"
#include "fusiondepth/io/ply.h"
#include "fusiondepth/io/preview.h"
#include "fusiondepth/io/point_render.h"
#include "fusiondepth/io/video.h"
#include "fusiondepth/nets/cas_mvsnet.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/train/checkpoint.h"
#include "test_utils.h"

namespace fd::eval {
namespace {

namespace fs = std::filesystem;
using fd::testing::error_of;
using fd::testing::temp_dir;

bool contains(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

TEST(VoxelGrid, AveragesPointsAndColoursPerVoxel) {
  geometry::VoxelGrid grid(0.5);
  // Two points in voxel (0,0,0), one in (2,0,0), one NaN (ignored), one at -0.1 (voxel -1).
  const double nan = std::nan("");
  auto p = torch::tensor(std::vector<double>{0.1, 0.1, 0.1, 0.3, 0.2, 0.4, 1.1, 0.0, 0.0, nan, 0.0, 0.0, -0.1, 0.0, 0.0})
               .reshape({5, 3});
  auto c = torch::tensor({0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.0, 1.0, 0.0}).reshape({5, 3});
  grid.add(p, c);
  EXPECT_EQ(grid.size(), 3);
  EXPECT_EQ(grid.points_added(), 4);
  const auto cloud = grid.cloud();
  ASSERT_EQ(cloud.points.sizes(), (std::vector<int64_t>{3, 3}));
  // First-hit order: (0,0,0) first, its mean (0.2, 0.15, 0.25), mid-grey.
  EXPECT_NEAR(cloud.points[0][0].item<float>(), 0.2f, 1e-6);
  EXPECT_NEAR(cloud.points[0][1].item<float>(), 0.15f, 1e-6);
  EXPECT_NEAR(cloud.points[0][2].item<float>(), 0.25f, 1e-6);
  EXPECT_EQ(cloud.colors[0][0].item<uint8_t>(), 128);
  EXPECT_EQ(cloud.colors[1][0].item<uint8_t>(), 255);
  EXPECT_NEAR(cloud.points[2][0].item<float>(), -0.1f, 1e-6);
  // A second batch into an existing voxel moves its mean.
  grid.add(torch::tensor({1.3f, 0.0f, 0.0f}).reshape({1, 3}), torch::tensor({1.0f, 0.0f, 0.0f}).reshape({1, 3}));
  EXPECT_EQ(grid.size(), 3);
  EXPECT_NEAR(grid.cloud().points[1][0].item<float>(), 1.2f, 1e-6);
  EXPECT_TRUE(contains(error_of([] { geometry::VoxelGrid g(0.0); }), "voxel size"));
}

TEST(PointRender, ProjectsWithTheZBufferAndFramesTheCloud) {
  io::PointCloud cloud;
  // A red point 10 m ahead on the axis, a green one right behind it (hidden), a blue one 1 m
  // right of the axis at 5 m.
  cloud.points = torch::tensor({0.0f, 0.0f, 10.0f, 0.0f, 0.0f, 12.0f, 1.0f, 0.0f, 5.0f}).reshape({3, 3});
  cloud.colors = torch::tensor({255, 0, 0, 0, 255, 0, 0, 0, 255}, torch::kUInt8).reshape({3, 3});
  io::PointRenderOptions o;
  o.width = 100;
  o.height = 50;
  o.fov_x_deg = 90.0;  // f = 50 px
  o.splat = 1;
  const auto image = io::render_points(cloud, torch::eye(4, torch::kFloat64), o);
  ASSERT_EQ(image.sizes(), (std::vector<int64_t>{3, 50, 100}));
  // Centre pixel (49.5, 24.5) rounds to (50, 25) (lround of .5 goes away from zero): red wins.
  EXPECT_FLOAT_EQ(image[0][25][50].item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(image[1][25][50].item<float>(), 0.0f);
  // Blue at u = 50 * 1/5 + 49.5 = 59.5 -> 60.
  EXPECT_FLOAT_EQ(image[2][25][60].item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(image[0][25][60].item<float>(), 0.0f);
  // Everything else is background.
  EXPECT_NEAR(image.sum().item<double>(), 3.0 * 100 * 50 - 4.0, 1e-3);

  // The chase view sees a ground grid ahead of a forward-looking camera entirely.
  auto xs = torch::linspace(-10, 10, 21), zs = torch::linspace(5, 40, 36);
  auto grid = torch::stack(torch::meshgrid({xs, zs}, "ij"), -1).reshape({-1, 2});
  io::PointCloud ground;
  ground.points = torch::stack({grid.select(1, 0), torch::full({grid.size(0)}, 1.5), grid.select(1, 1)}, 1);
  io::PointRenderOptions vo;
  vo.width = 200;
  vo.height = 120;
  vo.splat = 1;
  const auto view = io::chase_view(ground, torch::tensor({0.0, 0.0, 1.0}), torch::tensor({0.0, 1.0, 0.0}), 35.0, vo);
  const auto shot = io::render_points(ground, view, vo);
  // Every point is in front of the view and inside the frame (the grid is uniform, so its
  // 5th-95th percentile box is nearly all of it: allow the last 5 %).
  const auto inv = torch::inverse(view);
  const auto cam = (torch::matmul(inv.slice(0, 0, 3).slice(1, 0, 3), ground.points.to(torch::kFloat64).t()) +
                    inv.slice(0, 0, 3).slice(1, 3, 4));
  const double f = 0.5 * vo.width / std::tan(0.5 * vo.fov_x_deg * M_PI / 180.0);
  const auto z = cam[2];
  EXPECT_GT(z.min().item<double>(), 0.0);
  const auto u = f * cam[0] / z + 0.5 * vo.width - 0.5, v = f * cam[1] / z + 0.5 * vo.height - 0.5;
  const auto inside = (u >= 0) & (u <= vo.width - 1.0) & (v >= 0) & (v <= vo.height - 1.0);
  EXPECT_GT(inside.to(torch::kFloat64).mean().item<double>(), 0.9);
  // ... and it is not a speck: the points span a good part of the width.
  EXPECT_GT((u.max() - u.min()).item<double>(), 0.4 * vo.width);
  // Looking down at the ground: near rows low in the image, far rows high.
  EXPECT_GT(v.index({ground.points.select(1, 2) < 6}).mean().item<double>(),
            v.index({ground.points.select(1, 2) > 39}).mean().item<double>());
  // Most points get their own pixel (far rows merge under perspective).
  EXPECT_GT((shot[0] < 0.99).sum().item<int64_t>(), ground.points.size(0) / 2);
}

TEST(Video, WritesAndReadsBackMotionJpegFrames) {
  const auto path = temp_dir() + "/clip.avi";
  std::vector<torch::Tensor> frames;
  {
    io::VideoWriter writer(path, 5.0);
    for (int i = 0; i < 6; ++i) {
      // Smooth content (JPEG-friendly): a gradient that moves with i.
      auto x = torch::linspace(0, 1, 96).reshape({1, 1, 96}).expand({3, 64, 96});
      auto y = torch::linspace(0, 1, 64).reshape({1, 64, 1}).expand({3, 64, 96});
      auto f = (0.5 * x + 0.3 * y + 0.03 * i).clamp(0, 1).contiguous();
      f[1] = f[1] * 0.7;
      frames.push_back(f);
      writer.write(f);
    }
    EXPECT_TRUE(contains(error_of([&] { writer.write(torch::zeros({3, 32, 32})); }), "the first was 96x64"));
    writer.close();
  }
  io::VideoReader reader(path);
  EXPECT_EQ(reader.frame_count(), 6);
  EXPECT_NEAR(reader.fps(), 5.0, 1e-6);
  torch::Tensor rgb;
  io::ImageSize native;
  int n = 0;
  while (reader.read(rgb, 0, 0, &native)) {
    ASSERT_LT(n, 6);
    EXPECT_EQ(native.width, 96);
    EXPECT_EQ(native.height, 64);
    EXPECT_LT((rgb - frames[static_cast<size_t>(n)]).abs().mean().item<double>(), 0.02) << "frame " << n;
    ++n;
  }
  EXPECT_EQ(n, 6);
  EXPECT_TRUE(contains(error_of([] { io::VideoReader r("/nonexistent/clip.avi"); }), "/nonexistent/clip.avi"));
  const auto text = temp_dir("_text") + "/not_a_video.avi";
  fd::testing::write_text(text, "hello");
  EXPECT_TRUE(contains(error_of([&] { io::VideoReader r(text); }), "cannot open the video"));
}

// A tiny synthetic sequence, its frames encoded as a video, and random-weight checkpoints.
struct StreamFixture : ::testing::Test {
  static void SetUpTestSuite() {
    // Per process: ctest runs the fixture's tests in parallel processes.
    dir = new std::string(temp_dir("_stream_fixture_" + std::to_string(::getpid())));
    data::SyntheticOptions so;
    so.sequences = {"09"};
    so.frames = 7;
    so.height = 64;
    so.width = 128;
    so.seed = 11;
    so.velodyne = false;
    data::make_synthetic(*dir + "/data", so);
    io::VideoWriter writer(*dir + "/seq.avi", 10.0);
    for (int f = 0; f < 7; ++f) {
      writer.write(io::read_rgb(*dir + "/data/sequences/09/image_2/" + data::frame_name(f) + ".png"));
    }
    writer.close();

    torch::manual_seed(5);
    nets::DepthNetOptions d;
    d.init_depth = 10;
    d.min_depth = 0.5;
    d.max_depth = 80;
    nets::DepthNet depth(d);
    train::save_checkpoint(*dir + "/depth.pt", {{"depth", depth.get()}}, nullptr, {});
    nets::CascadeMvsOptions m;
    m.num_depths = {16, 8, 4};
    nets::CascadeMvsNet mvs(m);
    train::save_checkpoint(*dir + "/mvs.pt", {{"mvs", mvs.get()}}, nullptr, {});
  }
  static void TearDownTestSuite() {
    delete dir;
    dir = nullptr;
  }

  static StreamInferOptions options(const std::string& mode) {
    StreamInferOptions o;
    o.mode = mode;
    o.model.data.root = *dir + "/data";
    o.model.data.height = 64;
    o.model.data.width = 128;
    o.model.data.frame_ids = {0, -1, 1, -2, 2};
    o.model.depth.init_depth = 10;
    o.model.depth.min_depth = 0.5;
    o.model.depth.max_depth = 80;
    o.model.mvs.num_depths = {16, 8, 4};
    o.model.pose_source = "gt";
    o.model.fusion.consistency.max_relative_depth_error = 0.5;  // random weights agree with little
    o.model.fusion.consistency.max_reprojection_error = 4;
    o.model.depth_checkpoint = *dir + "/depth.pt";
    o.model.mvs_checkpoint = *dir + "/mvs.pt";
    o.model.device = "cpu";
    return o;
  }
  static data::FrameSourceOptions source(const std::string& input) {
    data::FrameSourceOptions s;
    s.input = input;
    s.height = 64;
    s.width = 128;
    return s;
  }
  static std::string* dir;
};
std::string* StreamFixture::dir = nullptr;

TEST_F(StreamFixture, FrameSourcesReadFoldersSequencesAndVideosWithCalibAndPoses) {
  const auto seq = *dir + "/data/sequences/09";
  auto s = data::open_frame_source(source(seq));
  EXPECT_EQ(s->kind(), "sequence");
  EXPECT_EQ(s->size_hint(), 7);
  EXPECT_TRUE(s->has_poses());
  data::Frame f;
  ASSERT_TRUE(s->next(f));
  EXPECT_EQ(f.name, "000000");
  EXPECT_EQ(f.image.sizes(), (std::vector<int64_t>{3, 64, 128}));
  ASSERT_TRUE(s->K().defined());
  // K as the dataset reader computes it, and poses of camera 2.
  data::DatasetOptions d;
  d.root = *dir + "/data";
  d.height = 64;
  d.width = 128;
  d.frame_ids = {0};
  data::KittiReadOptions read;
  read.require_poses = true;
  data::KittiOdometry dataset(d, {"09"}, read);
  const auto sample = dataset.get(0);
  EXPECT_TRUE(torch::allclose(s->K(), sample.K));
  EXPECT_TRUE(torch::allclose(f.pose, sample.poses[0]));

  // The same frames from the video, with calib and poses given as files.
  auto vo = source(*dir + "/seq.avi");
  vo.calib = seq + "/calib.txt";
  vo.poses = *dir + "/data/poses/09.txt";
  auto v = data::open_frame_source(vo);
  EXPECT_EQ(v->kind(), "video");
  EXPECT_EQ(v->size_hint(), 7);
  data::Frame g;
  ASSERT_TRUE(v->next(g));
  EXPECT_EQ(g.name, "000000");
  EXPECT_TRUE(torch::allclose(v->K(), s->K()));
  EXPECT_TRUE(torch::allclose(g.pose, f.pose));
  EXPECT_LT((g.image - f.image).abs().mean().item<double>(), 0.03);
  int n = 1;
  while (v->next(g)) ++n;
  EXPECT_EQ(n, 7);

  // A plain folder has no calibration or poses unless given.
  auto i = data::open_frame_source(source(seq + "/image_2"));
  EXPECT_EQ(i->kind(), "images");
  EXPECT_FALSE(i->has_poses());
  ASSERT_TRUE(i->next(f));
  EXPECT_FALSE(i->K().defined());

  // Bad inputs name the file.
  auto missing = source(*dir + "/seq.avi");
  missing.poses = *dir + "/nope.txt";
  EXPECT_TRUE(contains(error_of([&] { data::open_frame_source(missing); }), "nope.txt"));
  const auto short_poses = *dir + "/short_poses.txt";
  fd::testing::write_text(short_poses, "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1 0\n");
  auto shorter = source(seq + "/image_2");
  shorter.poses = short_poses;
  EXPECT_TRUE(contains(error_of([&] { data::open_frame_source(shorter); }), "2 poses for 7 images"));
  auto video_short = source(*dir + "/seq.avi");
  video_short.poses = short_poses;
  auto vs = data::open_frame_source(video_short);
  const auto msg = error_of([&] {
    while (vs->next(g)) {
    }
  });
  EXPECT_TRUE(contains(msg, "short_poses.txt: 2 poses, but the input has frame 2")) << msg;
  EXPECT_TRUE(contains(error_of([&] { data::open_frame_source(source(*dir + "/depth.pt")); }), "not a video"));
}

TEST_F(StreamFixture, FusedInferenceOnAVideoMatchesTheImageFolder) {
  auto o = options("fused");
  o.ply = true;
  o.voxel_size = 0.2;
  const auto out_seq = *dir + "/out_seq";
  auto seq = data::open_frame_source(source(*dir + "/data/sequences/09"));
  const auto a = infer_stream(*seq, out_seq, o);
  EXPECT_EQ(a.frames, 7);
  EXPECT_EQ(a.fused_frames, 3);  // frames 2, 3, 4 have t-2 .. t+2
  EXPECT_EQ(a.latency_frames, 2);
  EXPECT_GT(a.seconds_per_frame, 0);

  auto vo = source(*dir + "/seq.avi");
  vo.calib = *dir + "/data/sequences/09/calib.txt";
  vo.poses = *dir + "/data/poses/09.txt";
  o.preview_video = *dir + "/previews.avi";
  const auto out_video = *dir + "/out_video";
  auto video = data::open_frame_source(vo);
  const auto b = infer_stream(*video, out_video, o);
  EXPECT_EQ(b.frames, 7);
  EXPECT_EQ(b.fused_frames, 3);
  for (int f = 0; f < 7; ++f) {
    const auto name = data::frame_name(f);
    const auto da = io::read_depth_png(out_seq + "/" + name + ".png");
    const auto db = io::read_depth_png(out_video + "/" + name + ".png");
    ASSERT_EQ(db.sizes(), da.sizes());
    EXPECT_EQ(da.size(1), 128);
    // Same depth up to the video's JPEG compression.
    EXPECT_LT(((db - da).abs() / da.clamp_min(0.1)).mean().item<double>(), 0.05) << name;
    EXPECT_TRUE(fs::exists(out_video + "/" + name + "_std.png"));
    const auto preview = io::read_rgb(out_video + "/" + name + "_preview.png");
    // input | depth | uncertainty, the colour bars of depth and uncertainty under them
    EXPECT_EQ(preview.sizes(), (std::vector<int64_t>{3, 64 + io::PreviewSheet::kBarHeight, 3 * 128}));
  }
  // The preview video has every frame.
  io::VideoReader previews(*dir + "/previews.avi");
  EXPECT_EQ(previews.frame_count(), 7);
  // The point cloud: refined points only, at most one per voxel.
  const auto cloud = io::read_ply(out_video + "/fused_points.ply");
  EXPECT_EQ(cloud.points.size(0), b.ply_points);
  EXPECT_GT(b.ply_points, 0);
  EXPECT_TRUE(fs::exists(out_video + "/fused_points_view.png"));
  EXPECT_LE(b.ply_points, b.ply_input_points);
  std::ifstream csv(out_video + "/frames.csv");
  std::string line;
  std::getline(csv, line);
  EXPECT_EQ(line, "index,name,fused,refined_fraction,scale,seconds");
  int rows = 0;
  while (std::getline(csv, line)) ++rows;
  EXPECT_EQ(rows, 7);
}

// One row of frames.csv: index, name, fused, refined_fraction, scale, seconds.
struct CsvRow {
  int index = 0;
  int fused = 0;
  double refined = 0, scale = 0;
};

std::vector<CsvRow> read_frames_csv(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  std::vector<CsvRow> rows;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    size_t start = 0;
    for (size_t end; (end = line.find(',', start)) != std::string::npos; start = end + 1) {
      cells.push_back(line.substr(start, end - start));
    }
    cells.push_back(line.substr(start));
    EXPECT_EQ(cells.size(), 6u) << line;
    if (cells.size() != 6) continue;
    rows.push_back({std::stoi(cells[0]), std::stoi(cells[2]), std::stod(cells[3]), std::stod(cells[4])});
  }
  return rows;
}

TEST_F(StreamFixture, ScaleAlignedFramesWithoutInliersTakeTheNearestScaleInOrder) {
  auto o = options("fused");
  o.model.pose_source = "posenet";  // fusion.align_scale: auto -> aligned
  ASSERT_TRUE(o.model.align_scale());
  auto seq = data::open_frame_source(source(*dir + "/data/sequences/09"));
  const auto r = infer_stream(*seq, *dir + "/out_aligned", o);
  EXPECT_EQ(r.frames, 7);
  const auto rows = read_frames_csv(*dir + "/out_aligned/frames.csv");
  ASSERT_EQ(rows.size(), 7u);
  for (int i = 0; i < 7; ++i) EXPECT_EQ(rows[static_cast<size_t>(i)].index, i) << "rows in frame order";
  // Fused frames with inliers carry their own scale; every other frame the nearest earlier one's,
  // or for the first frames the first such frame's.
  int first = -1;
  for (int i = 0; i < 7; ++i) {
    if (rows[static_cast<size_t>(i)].fused && rows[static_cast<size_t>(i)].refined > 0) {
      first = i;
      break;
    }
  }
  ASSERT_GE(first, 2) << "no fused frame with inliers";
  EXPECT_NE(rows[static_cast<size_t>(first)].scale, 1.0);
  double current = rows[static_cast<size_t>(first)].scale;
  for (int i = 0; i < 7; ++i) {
    const auto& row = rows[static_cast<size_t>(i)];
    if (row.fused && row.refined > 0) current = row.scale;
    EXPECT_NEAR(row.scale, current, 1e-6 * std::abs(current)) << "frame " << i;
  }
  // The edge frames' depth is the DepthNet's times that scale (same network, same image).
  auto mono = options("mono");
  auto plain = data::open_frame_source(source(*dir + "/data/sequences/09"));
  infer_stream(*plain, *dir + "/out_unaligned", mono);
  const auto a = io::read_depth_png(*dir + "/out_aligned/000000.png");
  const auto b = io::read_depth_png(*dir + "/out_unaligned/000000.png");
  const auto valid = (a > 0) & (b > 0) & (a < 250) & (b < 250);
  EXPECT_NEAR(torch::median((a / b).index({valid})).item<double>(), rows[0].scale, 0.01 * rows[0].scale);
}

TEST_F(StreamFixture, FusedModeNeedsPosesAndMonoModeRunsWithoutThem) {
  auto plain = data::open_frame_source(source(*dir + "/data/sequences/09/image_2"));
  const auto msg = error_of([&] { infer_stream(*plain, *dir + "/out_plain", options("fused")); });
  EXPECT_TRUE(contains(msg, "needs intrinsics")) << msg;
  auto o = options("mono");
  o.format = "npy";
  o.preview_video = *dir + "/mono_previews.avi";
  auto video = data::open_frame_source(source(*dir + "/seq.avi"));
  const auto r = infer_stream(*video, *dir + "/out_mono", o);
  EXPECT_EQ(r.frames, 7);
  EXPECT_EQ(r.fused_frames, 0);
  EXPECT_EQ(r.latency_frames, 0);
  EXPECT_TRUE(fs::exists(*dir + "/out_mono/000006.npy"));
  EXPECT_TRUE(fs::exists(*dir + "/out_mono/000006_std.npy"));
  auto ply = options("mono");
  ply.ply = true;
  EXPECT_TRUE(contains(error_of([&] { ply.Check(); }), "--ply needs --mode fused"));
}

// fd::DepthEstimator over a run folder gives what `infer` writes: the DepthNet's depth through
// estimate(), the fused depth of a frame through fuse() and through stream().
TEST_F(StreamFixture, DepthEstimatorGivesInfersDepthsAndNamesBadWindows) {
  const auto o = options("fused");
  config::Config c;
  c.data = o.model.data;
  c.model.depth = o.model.depth;
  c.model.mvs = o.model.mvs;
  c.model.pose.source = "gt";
  c.fusion = o.model.fusion;
  c.fusion.mvs_checkpoint = "mvs.pt";  // relative: found beside the run folder, where training ran
  c.train.device = "cpu";
  const auto run = *dir + "/estimator_run";
  fs::create_directories(run);
  config::save_config(run + "/config.yaml", c);
  fs::copy_file(*dir + "/depth.pt", run + "/last.pt", fs::copy_options::overwrite_existing);
  auto estimator = DepthEstimator::from_run(run);
  EXPECT_EQ(estimator.height(), 64);
  EXPECT_EQ(estimator.width(), 128);
  ASSERT_TRUE(estimator.can_fuse());
  EXPECT_EQ(estimator.window_offsets(), (std::vector<int>{-2, -1, 1, 2}));

  // The reference: infer's NPY outputs (native size = network size here).
  auto npy = o;
  npy.format = "npy";
  npy.previews = false;
  auto seq = data::open_frame_source(source(*dir + "/data/sequences/09"));
  infer_stream(*seq, *dir + "/out_estimator_ref", npy);
  auto mono = options("mono");
  mono.format = "npy";
  mono.previews = false;
  seq = data::open_frame_source(source(*dir + "/data/sequences/09"));
  infer_stream(*seq, *dir + "/out_estimator_mono", mono);

  auto source_of = estimator.open(*dir + "/data/sequences/09");
  std::vector<data::Frame> frames(7);
  for (auto& f : frames) ASSERT_TRUE(source_of->next(f));
  const auto m = estimator.estimate(frames[3].image);
  EXPECT_FALSE(m.fused);
  EXPECT_TRUE(torch::allclose(m.depth, io::read_npy(*dir + "/out_estimator_mono/000003.npy"), 1e-5, 1e-6));
  ASSERT_TRUE(m.inv_depth_std.defined());
  EXPECT_TRUE(torch::allclose(m.depth_std(), m.inv_depth_std * m.depth * m.depth));
  // Any image size: resized to the network's first.
  EXPECT_EQ(estimator.estimate(torch::rand({3, 50, 70})).depth.sizes(), (std::vector<int64_t>{64, 128}));

  Window window;
  window.K = source_of->K().slice(0, 0, 3).slice(1, 0, 3);  // [3,3] is taken as well as [4,4]
  for (int off : {0, -2, -1, 1, 2}) window.add(off, frames[3 + off].image, frames[3 + off].pose);
  const auto fused = estimator.fuse(window);
  EXPECT_TRUE(fused.fused);
  EXPECT_TRUE(torch::allclose(fused.depth, io::read_npy(*dir + "/out_estimator_ref/000003.npy"), 1e-5, 1e-6));
  EXPECT_GT(fused.refined.sum().item<int64_t>(), 0);

  int64_t n = 0, n_fused = 0;
  auto again = estimator.open(*dir + "/data/sequences/09");
  EXPECT_EQ(estimator.stream(*again, [&](const data::Frame& f, const DepthResult& r) {
    ++n;
    n_fused += r.fused ? 1 : 0;
    if (f.index == 3) EXPECT_TRUE(torch::allclose(r.depth, fused.depth, 1e-6, 1e-7));
  }), 7);
  EXPECT_EQ(n, 7);
  EXPECT_EQ(n_fused, 3);

  auto missing = window;
  missing.images.erase(-2);
  EXPECT_TRUE(contains(error_of([&] { estimator.fuse(missing); }), "no frame at offset -2")) << error_of([&] { estimator.fuse(missing); });
  auto small = window;
  small.images[1] = torch::rand({3, 32, 64});
  EXPECT_TRUE(contains(error_of([&] { estimator.fuse(small); }), "must be [3,64,128]"));
  EXPECT_TRUE(contains(error_of([&] { estimator.estimate(torch::rand({64, 128})); }), "must be [3,H,W]"));
  EXPECT_TRUE(contains(error_of([&] { DepthEstimator::from_run(*dir + "/data"); }), "not a run folder"));
  // Without an MVSNet: estimate works, fuse says what is missing.
  c.fusion.mvs_checkpoint = "";
  config::save_config(run + "/config.yaml", c);
  auto mono_only = DepthEstimator::from_run(run);
  EXPECT_FALSE(mono_only.can_fuse());
  EXPECT_TRUE(contains(error_of([&] { mono_only.fuse(window); }), "needs an MVSNet"));
}

}  // namespace
}  // namespace fd::eval
