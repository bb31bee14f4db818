#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>

#include "fusiondepth/data/augment.h"
#include "fusiondepth/data/synthetic.h"
#include "fusiondepth/eval/mono_eval.h"
#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/geometry/projection.h"
#include "fusiondepth/geometry/se3.h"
#include "fusiondepth/io/text.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/train/checkpoint.h"
#include "fusiondepth/train/mono_trainer.h"
#include "test_utils.h"
#include "train/tiny_mono.h"

namespace fd::train {
namespace {

using fd::testing::error_of;
using fd::testing::temp_dir;
using fd::testing::tiny_dataset;
using fd::testing::tiny_options;

TEST(Augment, ColorJitterIdentityAndHsvRoundTrip) {
  auto images = torch::rand({2, 3, 6, 7});
  auto ones = torch::ones({2}), zeros = torch::zeros({2});
  EXPECT_TRUE(torch::allclose(data::color_jitter(images, ones, ones, ones, zeros), images, 1e-5, 1e-5));
  EXPECT_TRUE(torch::allclose(data::color_jitter(images, ones, ones, ones, ones), images, 1e-4, 1e-4));
  auto darker = data::color_jitter(images, torch::full({2}, 0.5), ones, ones, zeros);
  EXPECT_TRUE(torch::allclose(darker, images * 0.5, 1e-5, 1e-5));
  // A hue shift keeps the brightness (max channel) and changes the colours.
  auto shifted = data::color_jitter(images, ones, ones, ones, torch::full({2}, 0.25));
  EXPECT_TRUE(torch::allclose(std::get<0>(shifted.max(1)), std::get<0>(images.max(1)), 1e-5, 1e-5));
  EXPECT_GT((shifted - images).abs().mean().item<float>(), 0.05);
}

// Flipping the images, K and poses must give the mirrored warp: warp(flip) == flip(warp).
TEST(Augment, FlipMirrorsImagesIntrinsicsAndPosesConsistently) {
  const int64_t h = 16, w = 24;
  data::Batch batch;
  batch.frame_ids = {0, 1};
  batch.images = {torch::rand({1, 3, h, w}), torch::rand({1, 3, h, w})};
  batch.K = geometry::make_intrinsics(20, 20, 10.3, 7.6).unsqueeze(0);
  batch.inv_K = torch::linalg_inv(batch.K);
  auto aa = torch::tensor({{0.02, -0.05, 0.01}}, torch::kFloat64);
  batch.poses = {torch::eye(4, torch::kFloat64).unsqueeze(0),
                 geometry::pose_from_axis_angle(aa, torch::tensor({{0.4, 0.1, 0.8}}, torch::kFloat64))};
  batch.sequences = {"00"};
  batch.frames = {0};
  data::AugmentOptions o;
  o.flip_probability = 1.0;
  o.jitter_probability = 0.0;
  data::Rng rng(1);
  auto flipped = data::augment(batch, o, rng);
  EXPECT_TRUE(torch::equal(flipped.batch.image(0), batch.image(0).flip({3})));
  EXPECT_NEAR(flipped.batch.K[0][0][2].item<float>(), w - 1 - 10.3, 1e-5);
  auto depth = 5.0 + torch::rand({1, 1, h, w}) * 3;
  auto warp = geometry::warp_to_target(batch.image(1), depth, batch.inv_K, batch.K, batch.src_from_tgt(1));
  auto warp_f = geometry::warp_to_target(flipped.batch.image(1), depth.flip({3}), flipped.batch.inv_K,
                                         flipped.batch.K, flipped.batch.src_from_tgt(1));
  EXPECT_TRUE(torch::allclose(warp_f.image, warp.image.flip({3}), 1e-4, 1e-4));
  // Without flips nothing changes, and the same RNG state gives the same decisions.
  o.flip_probability = 0;
  data::Rng a(5), b(5);
  auto none = data::augment(batch, o, a);
  EXPECT_TRUE(torch::equal(none.batch.image(1), batch.image(1)));
  EXPECT_EQ(a.state(), (data::augment(batch, o, b), b.state()));
}

std::vector<std::string> loss_column(const std::string& log) {
  std::vector<std::string> losses;
  const auto lines = io::read_lines(log);
  for (size_t i = 1; i < lines.size(); ++i) {
    const auto a = lines[i].find(','), b = lines[i].find(',', a + 1), c = lines[i].find(',', b + 1);
    losses.push_back(lines[i].substr(b + 1, c - b - 1));
  }
  return losses;
}

TEST(TrainMono, OverfitsOneTinyBatch) {
  const auto dir = temp_dir();
  auto o = tiny_options(tiny_dataset(dir + "/data"), dir + "/run");
  o.augment.flip_probability = 0;
  o.augment.jitter_probability = 0;
  // The 8-frame sequence has 6 samples: batch 6 is the same single batch every step.
  o.train.batch_size = 6;
  o.train.num_steps = 25;
  o.train.lr = 3e-4;
  o.train.lr_decay_at = 1.0;
  o.train.checkpoint_every = 0;
  const auto r = train_mono(o);
  EXPECT_EQ(r.steps, 25);
  const auto losses = loss_column(dir + "/run/log.csv");
  ASSERT_EQ(losses.size(), 25u);
  const double first = std::stod(losses.front()), final_loss = std::stod(losses.back());
  EXPECT_LT(final_loss, 0.85 * first) << "first " << first << " last " << final_loss;
}

// train.autocast = bf16: the networks run in bfloat16, the loss stays float32 and finite, the
// weights and the optimiser state stay float32.
TEST(TrainMono, Bf16AutocastTrainsInFloat32Weights) {
  const auto dir = temp_dir();
  auto o = tiny_options(tiny_dataset(dir + "/data"), dir + "/run");
  o.train.num_steps = 2;
  o.train.checkpoint_every = 0;
  o.train.autocast = "bf16";
  const auto r = train_mono(o);
  EXPECT_EQ(r.steps, 2);
  EXPECT_EQ(r.skipped_steps, 0);
  EXPECT_TRUE(std::isfinite(r.final_loss));
  nets::DepthNet net(o.depth);
  NamedModules named{{"depth", net.get()}};
  load_checkpoint(dir + "/run/last.pt", named, nullptr);
  for (const auto& p : net->parameters()) ASSERT_EQ(p.scalar_type(), torch::kFloat32);
  o.train.autocast = "fp16";
  EXPECT_NE(error_of([&] { o.Check(); }).find("train.autocast must be none or bf16"), std::string::npos);
}

TEST(TrainMono, CheckpointResumeIsExactAndEvaluates) {
  const auto dir = temp_dir();
  const auto root = tiny_dataset(dir + "/data");
  auto full = tiny_options(root, dir + "/full");
  full.train.num_steps = 4;
  train_mono(full);
  auto part = tiny_options(root, dir + "/part");
  part.train.num_steps = 2;
  train_mono(part);
  EXPECT_TRUE(std::filesystem::exists(dir + "/part/last.pt"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/part/ckpt_2.pt"));
  part.train.num_steps = 4;
  part.train.resume = true;
  const auto resumed = train_mono(part);
  EXPECT_EQ(resumed.steps, 4);
  EXPECT_EQ(loss_column(dir + "/part/log.csv"), loss_column(dir + "/full/log.csv"));
  {
    // Bit-exact weights after resume.
    nets::DepthNet a(full.depth), b(full.depth);
    NamedModules na{{"depth", a.get()}}, nb{{"depth", b.get()}};
    load_checkpoint(dir + "/full/last.pt", na, nullptr);
    load_checkpoint(dir + "/part/last.pt", nb, nullptr);
    auto pa = a->parameters(), pb = b->parameters();
    ASSERT_EQ(pa.size(), pb.size());
    for (size_t i = 0; i < pa.size(); ++i) ASSERT_TRUE(torch::equal(pa[i], pb[i])) << "parameter " << i;
  }
  EXPECT_TRUE(std::filesystem::exists(dir + "/part/ckpt_2.pt"));
  // keep_checkpoints = 2: ckpt_2 and ckpt_4 remain.
  EXPECT_TRUE(std::filesystem::exists(dir + "/part/ckpt_4.pt"));

  eval::MonoEvalOptions eo;
  eo.data = full.data;
  eo.depth = full.depth;
  eo.pose_source = "gt";
  eo.checkpoint = dir + "/full/last.pt";
  eo.device = "cpu";
  eo.out_dir = dir + "/eval";
  eo.previews = 2;
  const auto ev = eval::evaluate_mono(eo);
  EXPECT_FALSE(ev.median_scaling);
  EXPECT_EQ(ev.errors.frames.size(), 8u);
  EXPECT_TRUE(std::isfinite(ev.errors.mean.abs_rel));
  EXPECT_GT(ev.errors.mean.abs_rel, 0);
  EXPECT_TRUE(std::filesystem::exists(dir + "/eval/frames.csv"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/eval/previews/09_000000.png"));

  // Inference on a folder of images writes depth at the input resolution.
  eval::InferOptions io_;
  io_.depth = full.depth;
  io_.checkpoint = eo.checkpoint;
  io_.device = "cpu";
  io_.height = 64;
  io_.width = 192;
  EXPECT_EQ(eval::infer_mono_folder(root + "/sequences/09/image_2", dir + "/infer", io_), 8);
  EXPECT_TRUE(std::filesystem::exists(dir + "/infer/000003.png"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/infer/000003_preview.png"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/infer/000003_std.png"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/infer/frames.csv"));

  // A checkpoint of another architecture is rejected with the path.
  nets::DepthNetOptions other = full.depth;
  other.num_layers = 34;
  nets::DepthNet net(other);
  NamedModules named{{"depth", net.get()}};
  auto msg = error_of([&] { load_checkpoint(eo.checkpoint, named, nullptr); });
  EXPECT_NE(msg.find(eo.checkpoint), std::string::npos) << msg;
  NamedModules missing{{"mvs", net.get()}};
  msg = error_of([&] { load_checkpoint(eo.checkpoint, missing, nullptr); });
  EXPECT_NE(msg.find("no 'mvs' network"), std::string::npos) << msg;
}

}  // namespace
}  // namespace fd::train
