#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>

#include "fusiondepth/data/dtu.h"
#include "fusiondepth/io/json.h"
#include "fusiondepth/data/synthetic.h"
#include "fusiondepth/eval/mvs_eval.h"
#include "fusiondepth/geometry/projection.h"
#include "fusiondepth/losses/mvs_loss.h"
#include "fusiondepth/nets/cas_mvsnet.h"
#include "fusiondepth/train/checkpoint.h"
#include "fusiondepth/train/mvs_trainer.h"
#include "test_utils.h"

namespace fd::train {
namespace {

using fd::testing::error_of;
using fd::testing::temp_dir;
using fd::testing::tiny_driving_dataset;

TEST(MvsLoss, NllIsMinimalWhenTheUncertaintyMatchesTheError) {
  // pho / U + log U with U = exp(s/2) is minimal at U = pho, i.e. s = 2 log pho.
  auto pho = torch::full({1, 1, 2, 2}, 0.2);
  const double best = 2 * std::log(0.2);
  auto at = [&](double s) { return losses::photometric_nll(pho, torch::full({1, 1, 2, 2}, s)).item<double>(); };
  EXPECT_LT(at(best), at(best - 0.2));
  EXPECT_LT(at(best), at(best + 0.2));
  EXPECT_NEAR(at(best), 1 + std::log(0.2), 1e-6);
  // Gradient against finite differences.
  auto s = torch::full({1, 1, 2, 2}, 0.3, torch::kFloat64).requires_grad_(true);
  auto p = torch::rand({1, 1, 2, 2}, torch::kFloat64);
  losses::photometric_nll(p, s).backward();
  const double h = 1e-6;
  auto sp = s.detach().clone(), sm = s.detach().clone();
  sp[0][0][1][1] += h;
  sm[0][0][1][1] -= h;
  const double numeric = (losses::photometric_nll(p, sp).item<double>() - losses::photometric_nll(p, sm).item<double>()) / (2 * h);
  EXPECT_NEAR(s.grad()[0][0][1][1].item<double>(), numeric, 1e-7);
}

TEST(MvsLoss, SupervisedLossVanishesAtTheGroundTruth) {
  nets::MvsOutput out;
  auto gt = torch::rand({1, 1, 16, 32}) * 10 + 1;
  for (int k = 2; k >= 0; --k) {
    nets::MvsStageOutput st;
    st.depth = torch::nn::functional::interpolate(
        gt, torch::nn::functional::InterpolateFuncOptions()
                .size(std::vector<int64_t>{16 >> k, 32 >> k})
                .mode(torch::kNearest));
    out.stages.push_back(st);
  }
  losses::MvsLossInputs in;
  in.ref_image = torch::rand({1, 3, 16, 32});
  in.gt_depth = gt;
  losses::MvsLossOptions o;
  o.mode = "supervised";
  EXPECT_NEAR(losses::mvs_loss(out, in, o).total.item<float>(), 0, 1e-7);
  in.gt_depth = gt + 1;
  EXPECT_GT(losses::mvs_loss(out, in, o).total.item<float>(), 1.0);
  o.mode = "bogus";
  EXPECT_NE(error_of([&] { losses::mvs_loss(out, in, o); }).find("loss.mvs_mode"), std::string::npos);
}

TEST(DtuDataset, ReadsTheSyntheticIndoorLayoutConsistently) {
  const auto dir = temp_dir();
  data::SyntheticOptions so;
  so.preset = "indoor";
  so.format = "dtu";
  so.sequences = {"01"};
  so.frames = 6;
  so.height = 128;
  so.width = 160;
  data::make_synthetic(dir, so);
  data::DtuOptions o;
  o.root = dir;
  o.height = 64;
  o.width = 96;
  data::DtuDataset dataset(o);
  ASSERT_EQ(dataset.size(), 6u);
  auto batch = data::collate({dataset.get(2)});
  EXPECT_EQ(batch.image(0).sizes(), (torch::IntArrayRef{1, 3, 64, 96}));
  EXPECT_EQ(batch.depth.sizes(), (torch::IntArrayRef{1, 1, 128, 160}));
  // Warping the first source into the reference with the GT depth reproduces the reference.
  namespace F = torch::nn::functional;
  auto depth = F::interpolate(batch.depth, F::InterpolateFuncOptions().size(std::vector<int64_t>{64, 96}).mode(torch::kNearest));
  auto err = [&](const torch::Tensor& d) {
    auto w = geometry::warp_to_target(batch.image(1), d, batch.inv_K, batch.K, batch.src_from_tgt(1), "zeros");
    auto mask = w.valid & (d > 0);
    return (w.image - batch.image(0)).abs().mean(1, true).masked_select(mask).mean().item<double>();
  };
  EXPECT_LT(err(depth), 0.06);
  EXPECT_GT(err(depth * 1.3), 1.3 * err(depth));
  // A malformed cam file names itself.
  fd::testing::write_text(dir + "/bad_cam.txt", "extrinsic\n1 0 0\n");
  EXPECT_NE(error_of([&] { data::read_dtu_camera(dir + "/bad_cam.txt"); }).find("bad_cam.txt"), std::string::npos);
}

// A synthetic set (train sequence 00, test 09; 6 frames of 64x192) in dir/data and the options of
// a tiny self-supervised run on it into dir/run.
MvsTrainerOptions tiny_run_options(const std::string& dir) {
  tiny_driving_dataset(dir + "/data", 6, 4);
  MvsTrainerOptions o;
  o.data.root = dir + "/data";
  o.data.height = 64;
  o.data.width = 192;
  o.data.train_sequences = {"00"};
  o.data.test_sequences = {"09"};
  o.data.num_workers = 1;
  o.mvs.num_depths = {16, 8, 4};
  o.mvs.depth_min = 1;
  o.mvs.depth_max = 100;
  o.train.out_dir = dir + "/run";
  o.train.batch_size = 2;
  o.train.num_steps = 3;
  o.train.lr = 1e-3;
  o.train.device = "cpu";
  o.train.threads = 2;
  return o;
}

// train.autocast = bf16 (the MVSNet's convolutions in bfloat16): the run trains with finite
// losses, and its first loss differs from the float32 run's on the same data and seed by rounding
// only (the loss's own inputs, the float32 warps, are unchanged).
TEST(TrainMvs, Bf16AutocastTrainsCloseToFloat32) {
  const auto dir = temp_dir();
  auto o = tiny_run_options(dir);
  o.train.num_steps = 1;
  o.train.checkpoint_every = 0;
  const auto f32 = train_mvs(o);
  o.train.out_dir = dir + "/run_bf16";
  o.train.autocast = "bf16";
  const auto bf16 = train_mvs(o);
  EXPECT_EQ(bf16.steps, 1);
  EXPECT_EQ(bf16.skipped_steps, 0);
  ASSERT_TRUE(std::isfinite(bf16.final_loss));
  EXPECT_NE(bf16.final_loss, f32.final_loss) << "autocast had no effect";
  EXPECT_NEAR(bf16.final_loss, f32.final_loss, 0.05 * std::abs(f32.final_loss));
}

TEST(TrainMvs, TinySelfSupervisedRunTrainsAndEvaluates) {
  const auto dir = temp_dir();
  const auto o = tiny_run_options(dir);
  const auto r = train_mvs(o);
  EXPECT_EQ(r.steps, 3);
  EXPECT_TRUE(std::isfinite(r.final_loss));
  eval::MvsEvalOptions eo;
  eo.data = o.data;
  eo.mvs = o.mvs;
  eo.checkpoint = r.checkpoint;
  eo.device = "cpu";
  eo.out_dir = dir + "/eval";
  const auto ev = evaluate_mvs(eo);
  EXPECT_EQ(ev.all.frames.size(), 4u);
  EXPECT_TRUE(std::isfinite(ev.all.mean.abs_rel));
  EXPECT_TRUE(std::isfinite(ev.confident.abs_rel));
  EXPECT_EQ(ev.groups.count("static_textured"), 1u);
  EXPECT_TRUE(std::filesystem::exists(dir + "/eval/frames.csv"));
  // Both rankings: the entropy's confident half, the sparsification curves (AUSE >= 0: the oracle
  // is the best ranking of each image), per-group mean uncertainty, the plots and the JSON.
  EXPECT_TRUE(std::isfinite(ev.confident_entropy.abs_rel));
  for (const auto* c : {&ev.sparsification, &ev.sparsification_entropy}) {
    EXPECT_EQ(c->frames, 4);
    for (const auto& m : eval::sparsification_metrics()) {
      EXPECT_GE(c->ause.at(m), -1e-9) << m;
      // Removing nothing evaluates every valid pixel: the curve starts at the whole image's error.
      EXPECT_NEAR(c->curve.at(m).front(), c->oracle.at(m).front(), 1e-9) << m;
    }
  }
  EXPECT_NEAR(ev.sparsification.curve.at("abs_rel").front(), ev.all.mean.abs_rel, 1e-6);
  ASSERT_EQ(ev.group_uncertainty.count("static_textured"), 1u);
  const auto& g = ev.group_uncertainty.at("static_textured");
  EXPECT_GT(g.frames, 0);
  EXPECT_TRUE(std::isfinite(g.log_var));
  // The entropy of a distribution over 4 hypotheses (the last stage) lies in [0, log 4].
  EXPECT_GE(g.entropy, 0.0);
  EXPECT_LE(g.entropy, std::log(4.0) + 1e-6);
  EXPECT_TRUE(std::filesystem::exists(dir + "/eval/sparsification_abs_rel.png"));
  EXPECT_EQ(ev.sparsification_skipped, 0);
  const auto json = eval::mvs_json(ev, false);
  // Well formed and complete: the text parses back, no non-finite number spelled out.
  const std::string text = io::json_text(json);
  EXPECT_EQ(io::Json::parse(text), json);
  for (const char* bad : {"nan", "inf"}) EXPECT_EQ(text.find(bad), std::string::npos) << bad;
  for (const char* key : {"abs_rel", "confident_entropy", "group_uncertainty", "ause", "ause_entropy", "sparsification"}) {
    EXPECT_TRUE(json.contains(key)) << key;
  }
  EXPECT_EQ(json.at("frames").get<int64_t>(), static_cast<int64_t>(ev.all.frames.size()));
}

}  // namespace
}  // namespace fd::train
