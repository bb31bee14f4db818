#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "fusiondepth/config/config.h"
#include "fusiondepth/core/check.h"
#include "test_utils.h"

namespace fd::config {
namespace {

using fd::testing::error_of;

TEST(Config, DefaultsAreValid) {
  Config config;
  EXPECT_NO_THROW(config.Check());
  EXPECT_NO_THROW(parse_config(""));
}

TEST(Config, ReadsTypedValuesAndKeepsSequenceIdsAsStrings) {
  const auto c = parse_config(R"(
data:
  root: /data/kitti
  height: 96
  width: 320
  train_sequences: [00, 01, 07]
  test_sequences: ["09", "10"]
  frame_ids: [0, -1, 1, -2, 2]
model:
  pose:
    source: gt
train:
  lr: 1e-4
  num_steps: 1500
  resume: true
  seed: 42
eval:
  max_depth: 80
  median_scaling: "false"
)");
  EXPECT_EQ(c.data.root, "/data/kitti");
  EXPECT_EQ(c.data.height, 96);
  EXPECT_EQ(c.data.train_sequences, (std::vector<std::string>{"00", "01", "07"}));
  EXPECT_EQ(c.data.test_sequences, (std::vector<std::string>{"09", "10"}));
  EXPECT_EQ(c.data.frame_ids, (std::vector<int>{0, -1, 1, -2, 2}));
  EXPECT_EQ(c.model.pose.source, "gt");
  EXPECT_DOUBLE_EQ(c.train.lr, 1e-4);
  EXPECT_EQ(c.train.num_steps, 1500);
  EXPECT_TRUE(c.train.resume);
  EXPECT_EQ(c.train.seed, 42u);
  EXPECT_DOUBLE_EQ(c.eval.max_depth, 80.0);
  EXPECT_EQ(c.eval.median_scaling, "false");
}

TEST(Config, UnknownKeysAreErrorsNamingTheKey) {
  auto msg = error_of([] { parse_config("data:\n  rooot: x\n", {}, "my.yaml"); });
  EXPECT_NE(msg.find("unknown config key 'data.rooot'"), std::string::npos) << msg;
  EXPECT_NE(msg.find("my.yaml"), std::string::npos) << msg;
  msg = error_of([] { parse_config("trian:\n  lr: 1\n"); });
  EXPECT_NE(msg.find("unknown config key 'trian'"), std::string::npos) << msg;
  msg = error_of([] { parse_config("model:\n  pose:\n    sauce: gt\n"); });
  EXPECT_NE(msg.find("'model.pose.sauce'"), std::string::npos) << msg;
}

TEST(Config, WrongTypesAreErrorsNamingTheKey) {
  auto msg = error_of([] { parse_config("data:\n  height: abc\n"); });
  EXPECT_NE(msg.find("'data.height': expected an integer, got 'abc'"), std::string::npos) << msg;
  msg = error_of([] { parse_config("train:\n  lr: fast\n"); });
  EXPECT_NE(msg.find("'train.lr': expected a number"), std::string::npos) << msg;
  msg = error_of([] { parse_config("train:\n  resume: maybe\n"); });
  EXPECT_NE(msg.find("'train.resume': expected true or false"), std::string::npos) << msg;
  msg = error_of([] { parse_config("data:\n  frame_ids: [0, x]\n"); });
  EXPECT_NE(msg.find("'data.frame_ids[1]'"), std::string::npos) << msg;
  msg = error_of([] { parse_config("data: 5\n"); });
  EXPECT_NE(msg.find("'data' must be a mapping"), std::string::npos) << msg;
  msg = error_of([] { parse_config("data:\n  root: [a, b]\n"); });
  EXPECT_NE(msg.find("'data.root': expected a string, got a list"), std::string::npos) << msg;
  msg = error_of([] { parse_config("data: [unclosed\n"); });
  EXPECT_NE(msg.find("invalid YAML"), std::string::npos) << msg;
}

TEST(Config, InvalidValuesAreRejectedByCheck) {
  EXPECT_NE(error_of([] { parse_config("data:\n  height: 100\n"); }).find("data.height"), std::string::npos);
  EXPECT_NE(error_of([] { parse_config("data:\n  train_sequences: [7]\n"); }).find("two-digit"),
            std::string::npos);
  EXPECT_NE(error_of([] { parse_config("data:\n  frame_ids: [-1, 0]\n"); }).find("data.frame_ids"),
            std::string::npos);
  EXPECT_NE(error_of([] { parse_config("model:\n  pose:\n    source: imu\n"); }).find("model.pose.source"),
            std::string::npos);
  EXPECT_NE(error_of([] { parse_config("train:\n  batch_size: 0\n"); }).find("train.batch_size"),
            std::string::npos);
  EXPECT_NE(error_of([] { parse_config("train:\n  device: tpu\n"); }).find("train.device"), std::string::npos);
  EXPECT_NE(error_of([] { parse_config("eval:\n  max_depth: -1\n"); }).find("eval.max_depth"),
            std::string::npos);
  EXPECT_NO_THROW(parse_config("train:\n  device: cuda:1\n"));
  EXPECT_NE(error_of([] { parse_config("model:\n  depth:\n    num_layers: 20\n"); }).find("model.depth.num_layers"),
            std::string::npos);
  EXPECT_NE(error_of([] { parse_config("model:\n  pose:\n    num_layers: 7\n"); }).find("model.pose.num_layers"),
            std::string::npos);
  EXPECT_NE(error_of([] { parse_config("loss:\n  alpha: 1.5\n"); }).find("loss.alpha"), std::string::npos);
  EXPECT_NE(error_of([] { parse_config("data:\n  augment:\n    flip_probability: 2\n"); }).find("flip_probability"),
            std::string::npos);
  EXPECT_NE(error_of([] { parse_config("train:\n  lr_decay_at: 0\n"); }).find("train.lr_decay_at"),
            std::string::npos);
  EXPECT_NE(error_of([] { parse_config("data:\n  augment:\n    flip: 1\n"); }).find("'data.augment.flip'"),
            std::string::npos);
}

TEST(Config, SetOverridesAnyKey) {
  const auto c = parse_config("data:\n  height: 96\n",
                              {"data.height=192", "data.train_sequences=00,01,02",
                               "data.test_sequences=[09, 10]", "model.pose.source=gt",
                               "train.lr=2e-4", "train.out_dir=/tmp/a:b", "eval.median_scaling=true"});
  EXPECT_EQ(c.data.height, 192);
  EXPECT_EQ(c.data.train_sequences, (std::vector<std::string>{"00", "01", "02"}));
  EXPECT_EQ(c.data.test_sequences, (std::vector<std::string>{"09", "10"}));
  EXPECT_EQ(c.model.pose.source, "gt");
  EXPECT_DOUBLE_EQ(c.train.lr, 2e-4);
  EXPECT_EQ(c.train.out_dir, "/tmp/a:b");
  EXPECT_EQ(c.eval.median_scaling, "true");
  auto msg = error_of([] { parse_config("", {"data.hieght=1"}); });
  EXPECT_NE(msg.find("'data.hieght'"), std::string::npos) << msg;
  msg = error_of([] { parse_config("", {"novalue"}); });
  EXPECT_NE(msg.find("key.path=value"), std::string::npos) << msg;
}

TEST(Config, ResolvedConfigRoundTrips) {
  const auto a = parse_config("", {"data.root=/x y/z", "data.train_sequences=00,07", "train.lr=3.3e-5",
                                   "train.seed=18446744073709551615", "train.num_steps=12",
                                   "eval.min_depth=0.1", "data.frame_ids=0,1,-1,2"});
  const std::string text = to_yaml(a);
  const auto b = parse_config(text, {}, "resolved");
  EXPECT_EQ(to_yaml(b), text);
  EXPECT_EQ(b.data.root, "/x y/z");
  EXPECT_EQ(b.data.train_sequences, a.data.train_sequences);
  EXPECT_EQ(b.train.lr, a.train.lr);  // exact: 17 significant digits
  EXPECT_EQ(b.train.seed, a.train.seed);
  EXPECT_EQ(b.eval.min_depth, a.eval.min_depth);
  EXPECT_EQ(b.data.frame_ids, a.data.frame_ids);
  // Every section and contract key is written out.
  for (const char* key : {"data:", "root:", "height:", "train_sequences:", "frame_ids:", "model:",
                          "pose:", "source:", "train:", "out_dir:", "num_steps:", "resume:", "eval:",
                          "max_depth:", "median_scaling:"}) {
    EXPECT_NE(text.find(key), std::string::npos) << key;
  }
  const auto dir = fd::testing::temp_dir();
  save_config(dir + "/config.yaml", a);
  EXPECT_EQ(to_yaml(load_config(dir + "/config.yaml")), text);
}

TEST(Config, FusionSectionRoundTripsAndChecksViewSets) {
  const auto a = parse_config("fusion:\n  view_sets: [[-1, 1], [-3, 2, 1]]\n  consistency:\n    max_relative_depth_error: 0.01\n",
                              {"fusion.filter.a0=5", "fusion.mono_frame_ids=-1,1"});
  EXPECT_EQ(a.fusion.view_sets, (std::vector<std::vector<int>>{{-1, 1}, {-3, 2, 1}}));
  EXPECT_EQ(a.fusion.consistency.max_relative_depth_error, 0.01);
  EXPECT_EQ(a.fusion.filter.a0, 5.0);
  const auto text = to_yaml(a);
  EXPECT_EQ(to_yaml(parse_config(text, {}, "resolved")), text);
  const auto b = parse_config("", {"fusion.view_sets=[[-2, 2]]"});
  EXPECT_EQ(b.fusion.view_sets, (std::vector<std::vector<int>>{{-2, 2}}));
  auto msg = error_of([] { parse_config("fusion:\n  view_sets: [[0, 1]]\n"); });
  EXPECT_NE(msg.find("fusion.view_sets[0]"), std::string::npos) << msg;
  msg = error_of([] { parse_config("fusion:\n  filter:\n    c0: 1\n"); });
  EXPECT_NE(msg.find("fusion.filter.c0"), std::string::npos) << msg;
}

TEST(Config, ShippedConfigsParse) {
  const char* source = std::getenv("FD_SOURCE_DIR");
  ASSERT_NE(source, nullptr) << "FD_SOURCE_DIR is set by ctest";
  int count = 0;
  for (const auto& entry : std::filesystem::recursive_directory_iterator(std::string(source) + "/configs")) {
    if (entry.path().extension() != ".yaml") continue;
    EXPECT_NO_THROW(load_config(entry.path().string())) << entry.path();
    ++count;
  }
  EXPECT_GE(count, 2);
}

TEST(ConfigReference, DefaultsWithDocsParseBackAndEveryKeyHasADoc) {
  const Config defaults;
  const std::string plain = to_yaml(defaults);
  const std::string documented = to_yaml(defaults, /*docs=*/true);
  EXPECT_EQ(to_yaml(parse_config(documented, {}, "defaults")), plain);
  // Every key line of the plain YAML is in the documented one, followed by a comment.
  std::stringstream lines(plain);
  std::string line;
  int keys = 0;
  while (std::getline(lines, line)) {
    if (line.back() == ':') continue;  // a section
    ++keys;
    const auto at = documented.find(line + "  # ");
    EXPECT_NE(at, std::string::npos) << "no doc for: " << line;
  }
  EXPECT_GT(keys, 80);
  // The Markdown reference: one row per key, each with a doc.
  const std::string md = reference_markdown(defaults);
  int rows = 0;
  for (size_t at = md.find("\n| `"); at != std::string::npos; at = md.find("\n| `", at + 1)) ++rows;
  EXPECT_EQ(rows, keys);
  EXPECT_NE(md.find("| `fusion.filter.a0` | `"), std::string::npos);
  EXPECT_EQ(md.find("|  |"), std::string::npos) << "a key without a doc";
}

TEST(ConfigReference, DocsConfigMdIsTheGeneratedReference) {
  const char* source = std::getenv("FD_SOURCE_DIR");
  ASSERT_NE(source, nullptr) << "FD_SOURCE_DIR is set by ctest";
  const std::string path = std::string(source) + "/docs/config.md";
  std::ifstream in(path);
  ASSERT_TRUE(in.good()) << path;
  std::stringstream buffer;
  buffer << in.rdbuf();
  const std::string text = buffer.str();
  const std::string marker = "<!-- generated: fusiondepth config --defaults --markdown -->\n";
  const auto at = text.find(marker);
  ASSERT_NE(at, std::string::npos) << path << " lacks the marker line " << marker;
  EXPECT_EQ(text.substr(at + marker.size()), "\n" + reference_markdown(Config{}))
      << path << " is out of date: regenerate the part after the marker with fusiondepth config --defaults --markdown";
}

TEST(Config, MissingFileNamesThePath) {
  const auto msg = error_of([] { load_config("/nonexistent/cfg.yaml"); });
  EXPECT_NE(msg.find("/nonexistent/cfg.yaml"), std::string::npos) << msg;
}

}  // namespace
}  // namespace fd::config
