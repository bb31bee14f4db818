// The project's configuration: YAML -> typed option structs. This is the only place YAML is
// parsed. Unknown keys and wrong types are errors naming the key; `--set a.b=value` overrides any
// key; a resolved config written with to_yaml reads back identical.
#pragma once

#include <string>
#include <vector>

#include "fusiondepth/data/augment.h"
#include "fusiondepth/data/options.h"
#include "fusiondepth/eval/mono_eval.h"
#include "fusiondepth/eval/fusion_eval.h"
#include "fusiondepth/eval/mvs_eval.h"
#include "fusiondepth/fusion/options.h"
#include "fusiondepth/losses/mvs_loss.h"
#include "fusiondepth/train/mvs_trainer.h"
#include "fusiondepth/eval/options.h"
#include "fusiondepth/losses/photometric.h"
#include "fusiondepth/nets/options.h"
#include "fusiondepth/train/fusion_trainer.h"
#include "fusiondepth/train/mono_trainer.h"
#include "fusiondepth/train/options.h"

namespace fd::config {

struct ModelConfig {
  nets::DepthNetOptions depth;    // model.depth
  nets::PoseOptions pose;         // model.pose.source
  nets::PoseNetOptions pose_net;  // model.pose.num_layers, model.pose.weights
  nets::CascadeMvsOptions mvs;    // model.mvs
};

struct Config {
  data::DatasetOptions data;
  data::AugmentOptions augment;  // data.augment
  ModelConfig model;
  losses::MonoLossOptions loss;  // loss.alpha, loss.smoothness, loss.automask (depth range from model.depth)
  losses::MvsLossOptions mvs_loss;  // loss.mvs_mode, loss.mvs_stage_weights, loss.mvs_smoothness
  fusion::FusionOptions fusion;  // fusion.* (view sets, consistency, filter, stage-1 checkpoints)
  std::vector<int> fusion_mono_frame_ids = {-1, 1};  // fusion.mono_frame_ids: L_mono's sources
  train::TrainOptions train;
  eval::EvalOptions eval;

  // Checks every section; throws std::invalid_argument naming the key, value and rule.
  void Check() const;
};

// Parses YAML text (source names the file in messages), applies "key.path=value" overrides and
// checks the result. Values of overrides are YAML ("[00, 01]", "true", "1e-4"); list keys also
// take comma-separated items ("00,01").
Config parse_config(const std::string& yaml_text, const std::vector<std::string>& overrides = {},
                    const std::string& source = "<config>");

// Reads and parses a YAML file; a missing file is a FileError naming it.
Config load_config(const std::string& path, const std::vector<std::string>& overrides = {});

// The complete resolved config (every key, defaults included) as YAML. docs = true adds each key's
// one-line doc as a comment (fusiondepth config --defaults); the text parses back the same.
std::string to_yaml(const Config& config, bool docs = false);

// Every key of `config` as Markdown tables, one per section: full key, value, doc
// (docs/config.md is this of the defaults).
std::string reference_markdown(const Config& config);

// Writes to_yaml(config) atomically.
void save_config(const std::string& path, const Config& config);

// The option structs of each stage, from the config.
train::MonoTrainerOptions mono_trainer_options(const Config& config, const std::string& resolved_yaml);
eval::MonoEvalOptions mono_eval_options(const Config& config, const std::string& checkpoint);
train::MvsTrainerOptions mvs_trainer_options(const Config& config, const std::string& resolved_yaml);
eval::MvsEvalOptions mvs_eval_options(const Config& config, const std::string& checkpoint);
train::FusionTrainerOptions fusion_trainer_options(const Config& config, const std::string& resolved_yaml);
// depth_checkpoint: the DepthNet to fuse (train_fusion's last.pt, or train_mono's).
eval::FusedEvalOptions fused_eval_options(const Config& config, const std::string& depth_checkpoint);

}  // namespace fd::config
