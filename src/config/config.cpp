#include "fusiondepth/config/config.h"

#include <yaml-cpp/yaml.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <set>
#include <sstream>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/text.h"

namespace fd::config {

namespace {

// ---------------------------------------------------------------------------------------------
// The schema: one visit function per section lists its keys. Reader, Writer use the same lists,
// so a key exists in exactly one place.

template <typename V>
void visit(V& v, data::DatasetOptions& o) {
  v.field("root", o.root);
  v.field("format", o.format);
  v.field("height", o.height);
  v.field("width", o.width);
  v.field("train_sequences", o.train_sequences);
  v.field("test_sequences", o.test_sequences);
  v.field("cameras", o.cameras);
  v.field("val_stride", o.val_stride);
  v.field("val_sequences", o.val_sequences);
  v.field("frame_ids", o.frame_ids);
  v.field("intrinsics", o.intrinsics);
  v.field("depth_dir", o.depth_dir);
  v.field("num_workers", o.num_workers);
  v.field("skip_bad_frames", o.skip_bad_frames);
}

template <typename V>
void visit(V& v, data::AugmentOptions& o) {
  v.field("jitter_probability", o.jitter_probability);
  v.field("brightness", o.brightness);
  v.field("contrast", o.contrast);
  v.field("saturation", o.saturation);
  v.field("hue", o.hue);
  v.field("flip_probability", o.flip_probability);
}

template <typename V>
void visit(V& v, nets::DepthNetOptions& o) {
  v.field("num_layers", o.num_layers);
  v.field("min_depth", o.min_depth);
  v.field("max_depth", o.max_depth);
  v.field("init_depth", o.init_depth);
  v.field("uncertainty", o.uncertainty);
  v.field("num_scales", o.num_scales);
  v.field("weights", o.weights);
}

template <typename V>
void visit(V& v, nets::CascadeMvsOptions& o) {
  v.field("num_depths", o.num_depths);
  v.field("interval_ratios", o.interval_ratios);
  v.field("depth_min", o.depth_min);
  v.field("depth_max", o.depth_max);
  v.field("sampling", o.sampling);
  v.field("base_channels", o.base_channels);
  v.field("uncertainty", o.uncertainty);
}

template <typename V>
void visit(V& v, losses::MonoLossOptions& o) {
  v.field("alpha", o.alpha);
  v.field("smoothness", o.smoothness);
  v.field("automask", o.automask);
}

template <typename V>
void visit(V& v, losses::MvsLossOptions& o) {
  v.field("mvs_mode", o.mode);
  v.field("mvs_stage_weights", o.stage_weights);
  v.field("mvs_smoothness", o.smoothness);
}

template <typename V>
void visit(V& v, ModelConfig& o) {
  v.section("depth", [&] { visit(v, o.depth); });
  v.section("mvs", [&] { visit(v, o.mvs); });
  v.section("pose", [&] {
    v.field("source", o.pose.source);
    v.field("num_layers", o.pose_net.num_layers);
    v.field("weights", o.pose_net.weights);
  });
}

template <typename V>
void visit(V& v, train::TrainOptions& o) {
  v.field("out_dir", o.out_dir);
  v.field("batch_size", o.batch_size);
  v.field("epochs", o.epochs);
  v.field("num_steps", o.num_steps);
  v.field("lr", o.lr);
  v.field("seed", o.seed);
  v.field("threads", o.threads);
  v.field("device", o.device);
  v.field("resume", o.resume);
  v.field("lr_decay_at", o.lr_decay_at);
  v.field("lr_decay_factor", o.lr_decay_factor);
  v.field("checkpoint_every", o.checkpoint_every);
  v.field("keep_checkpoints", o.keep_checkpoints);
  v.field("val_every", o.val_every);
  v.field("val_batches", o.val_batches);
  v.field("max_bad_steps", o.max_bad_steps);
  v.field("autocast", o.autocast);
}

template <typename V>
void visit(V& v, eval::EvalOptions& o) {
  v.field("max_depth", o.max_depth);
  v.field("min_depth", o.min_depth);
  v.field("median_scaling", o.median_scaling);
  v.field("coverage", o.coverage);
  v.field("frame_stride", o.frame_stride);
}

template <typename V>
void visit(V& v, fusion::ConsistencyOptions& o) {
  v.field("max_reprojection_error", o.max_reprojection_error);
  v.field("max_relative_depth_error", o.max_relative_depth_error);
  v.field("min_consistent_views", o.min_consistent_views);
  v.field("pixel_noise", o.pixel_noise);
}

template <typename V>
void visit(V& v, fusion::DepthFilterOptions& o) {
  v.field("a0", o.a0);
  v.field("b0", o.b0);
  v.field("min_inv_depth", o.min_inv_depth);
  v.field("outlier_range_sigmas", o.outlier_range_sigmas);
  v.field("min_sigma", o.min_sigma);
  v.field("max_depth_ratio", o.max_depth_ratio);
  v.field("disagreement_weight", o.disagreement_weight);
}

template <typename V>
void visit(V& v, Config& c, fusion::FusionOptions& o) {
  v.field("view_sets", o.view_sets);
  v.field("align_scale", o.align_scale);
  v.field("mvs_batch", o.mvs_batch);
  v.field("nll_weight", o.nll_weight);
  v.field("training_prior", o.training_prior);
  v.field("depth_checkpoint", o.depth_checkpoint);
  v.field("mvs_checkpoint", o.mvs_checkpoint);
  v.field("cache_observations", o.cache_observations);
  v.field("mono_frame_ids", c.fusion_mono_frame_ids);
  v.section("consistency", [&] { visit(v, o.consistency); });
  v.section("filter", [&] { visit(v, o.filter); });
}

template <typename V>
void visit(V& v, Config& c) {
  v.section("data", [&] {
    visit(v, c.data);
    v.section("augment", [&] { visit(v, c.augment); });
  });
  v.section("model", [&] { visit(v, c.model); });
  v.section("loss", [&] {
    visit(v, c.loss);
    visit(v, c.mvs_loss);
  });
  v.section("fusion", [&] { visit(v, c, c.fusion); });
  v.section("train", [&] { visit(v, c.train); });
  v.section("eval", [&] { visit(v, c.eval); });
}

// ---------------------------------------------------------------------------------------------
// Scalar conversion with strict checks.

std::string scalar_text(const YAML::Node& node, const std::string& key, const char* expected) {
  FD_CHECK_ARG(node.IsScalar(), "config key '", key, "': expected ", expected, ", got a ",
               node.IsSequence() ? "list" : node.IsMap() ? "mapping" : "null value");
  return node.Scalar();
}

int64_t to_int(const std::string& text, const std::string& key) {
  char* end = nullptr;
  errno = 0;
  const long long v = std::strtoll(text.c_str(), &end, 10);
  FD_CHECK_ARG(!text.empty() && end != text.c_str() && *end == '\0' && errno != ERANGE,
               "config key '", key, "': expected an integer, got '", core::printable(text), "'");
  return v;
}

double to_double(const std::string& text, const std::string& key) {
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(text.c_str(), &end);
  FD_CHECK_ARG(!text.empty() && end != text.c_str() && *end == '\0' && errno != ERANGE &&
                   std::isfinite(v),
               "config key '", key, "': expected a number, got '", core::printable(text), "'");
  return v;
}

bool to_bool(const std::string& text, const std::string& key) {
  if (text == "true" || text == "True" || text == "TRUE") return true;
  if (text == "false" || text == "False" || text == "FALSE") return false;
  FD_CHECK_ARG(false, "config key '", key, "': expected true or false, got '", core::printable(text), "'");
  return false;
}

void convert(const YAML::Node& n, const std::string& key, std::string& out) {
  out = scalar_text(n, key, "a string");
}
void convert(const YAML::Node& n, const std::string& key, int& out) {
  const int64_t v = to_int(scalar_text(n, key, "an integer"), key);
  FD_CHECK_ARG(v >= INT32_MIN && v <= INT32_MAX, "config key '", key, "': integer out of range: ", v);
  out = static_cast<int>(v);
}
void convert(const YAML::Node& n, const std::string& key, int64_t& out) {
  out = to_int(scalar_text(n, key, "an integer"), key);
}
void convert(const YAML::Node& n, const std::string& key, uint64_t& out) {
  const std::string text = scalar_text(n, key, "a non-negative integer");
  char* end = nullptr;
  errno = 0;
  const unsigned long long v = std::strtoull(text.c_str(), &end, 10);
  FD_CHECK_ARG(!text.empty() && text[0] != '-' && end != text.c_str() && *end == '\0' && errno != ERANGE,
               "config key '", key, "': expected a non-negative integer, got '", core::printable(text), "'");
  out = v;
}
void convert(const YAML::Node& n, const std::string& key, double& out) {
  out = to_double(scalar_text(n, key, "a number"), key);
}
void convert(const YAML::Node& n, const std::string& key, bool& out) {
  out = to_bool(scalar_text(n, key, "true or false"), key);
}

// Lists: a YAML sequence, or a scalar of comma-separated items (for --set a=00,01).
template <typename T>
void convert(const YAML::Node& n, const std::string& key, std::vector<T>& out) {
  std::vector<T> values;
  auto add = [&](const YAML::Node& item, const std::string& item_key) {
    T v{};
    convert(item, item_key, v);
    values.push_back(v);
  };
  if (n.IsSequence()) {
    for (size_t i = 0; i < n.size(); ++i) add(n[i], key + "[" + std::to_string(i) + "]");
  } else if (n.IsScalar()) {
    std::stringstream stream(n.Scalar());
    std::string item;
    size_t i = 0;
    while (std::getline(stream, item, ',')) {
      const auto b = item.find_first_not_of(" \t");
      const auto e = item.find_last_not_of(" \t");
      item = b == std::string::npos ? std::string() : item.substr(b, e - b + 1);
      if (item.empty()) continue;
      add(YAML::Node(item), key + "[" + std::to_string(i++) + "]");
    }
  } else if (!n.IsNull()) {
    FD_CHECK_ARG(false, "config key '", key, "': expected a list");
  }
  out = std::move(values);
}

// ---------------------------------------------------------------------------------------------

class Reader {
 public:
  Reader(const YAML::Node& root, std::string source) : source_(std::move(source)) {
    FD_CHECK_ARG(root.IsMap() || root.IsNull(), source_, ": the config must be a mapping of sections");
    stack_.push_back({root, "", {}});
  }

  template <typename T>
  void field(const std::string& name, T& value) {
    auto& frame = stack_.back();
    frame.seen.insert(name);
    if (frame.node.IsNull()) return;
    const YAML::Node child = frame.node[name];
    if (!child.IsDefined()) return;
    convert(child, frame.prefix + name, value);
  }

  void section(const std::string& name, const std::function<void()>& body) {
    auto& frame = stack_.back();
    frame.seen.insert(name);
    YAML::Node child;
    if (!frame.node.IsNull()) child = frame.node[name];
    const std::string key = frame.prefix + name;
    if (child.IsDefined() && !child.IsNull()) {
      FD_CHECK_ARG(child.IsMap(), source_, ": config key '", key, "' must be a mapping (a section)");
    } else {
      child = YAML::Node(YAML::NodeType::Null);
    }
    stack_.push_back({child, key + ".", {}});
    body();
    check_unknown(stack_.back());
    stack_.pop_back();
  }

  void finish() { check_unknown(stack_.back()); }

 private:
  struct Frame {
    YAML::Node node;
    std::string prefix;
    std::set<std::string> seen;
  };

  void check_unknown(const Frame& frame) const {
    if (!frame.node.IsMap()) return;
    for (const auto& kv : frame.node) {
      FD_CHECK_ARG(kv.first.IsScalar(), source_, ":", kv.first.Mark().line + 1, ": config keys",
                   frame.prefix.empty() ? "" : " under '" + frame.prefix.substr(0, frame.prefix.size() - 1) + "'",
                   " must be plain names, got a ", kv.first.IsMap() ? "mapping" : "list or null", " as a key");
      const std::string name = kv.first.Scalar();
      if (frame.seen.count(name) == 0) {
        std::string known;
        for (const auto& s : frame.seen) known += (known.empty() ? "" : ", ") + s;
        FD_CHECK_ARG(false, source_, ": unknown config key '", core::printable(frame.prefix + name), "' (known here: ",
                     known, ")");
      }
    }
  }

  std::string source_;
  std::vector<Frame> stack_;
};

std::string format_double(double v) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.17g", v);
  // Make sure it reads back as a number with a decimal point or exponent (not an integer).
  std::string s = buffer;
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";
  return s;
}

class Writer {
 public:
  explicit Writer(YAML::Emitter& out) : out_(out) {}

  void field(const std::string& name, const std::string& v) {
    out_ << YAML::Key << name << YAML::Value << YAML::DoubleQuoted << v;
  }
  void field(const std::string& name, int v) { out_ << YAML::Key << name << YAML::Value << v; }
  void field(const std::string& name, int64_t v) {
    out_ << YAML::Key << name << YAML::Value << static_cast<long long>(v);
  }
  void field(const std::string& name, uint64_t v) {
    out_ << YAML::Key << name << YAML::Value << static_cast<unsigned long long>(v);
  }
  void field(const std::string& name, double v) {
    out_ << YAML::Key << name << YAML::Value << format_double(v);
  }
  void field(const std::string& name, bool v) {
    out_ << YAML::Key << name << YAML::Value << (v ? "true" : "false");
  }
  void field(const std::string& name, const std::vector<std::string>& v) {
    out_ << YAML::Key << name << YAML::Value << YAML::Flow << YAML::BeginSeq;
    for (const auto& s : v) out_ << YAML::DoubleQuoted << s;
    out_ << YAML::EndSeq;
  }
  void field(const std::string& name, const std::vector<int>& v) {
    out_ << YAML::Key << name << YAML::Value << YAML::Flow << YAML::BeginSeq;
    for (int x : v) out_ << x;
    out_ << YAML::EndSeq;
  }
  void field(const std::string& name, const std::vector<std::vector<int>>& v) {
    out_ << YAML::Key << name << YAML::Value << YAML::Flow << YAML::BeginSeq;
    for (const auto& row : v) {
      out_ << YAML::Flow << YAML::BeginSeq;
      for (int x : row) out_ << x;
      out_ << YAML::EndSeq;
    }
    out_ << YAML::EndSeq;
  }
  void field(const std::string& name, const std::vector<double>& v) {
    out_ << YAML::Key << name << YAML::Value << YAML::Flow << YAML::BeginSeq;
    for (double x : v) out_ << format_double(x);
    out_ << YAML::EndSeq;
  }
  void section(const std::string& name, const std::function<void()>& body) {
    out_ << YAML::Key << name << YAML::Value << YAML::BeginMap;
    body();
    out_ << YAML::EndMap;
  }

 private:
  YAML::Emitter& out_;
};

// Sets root[a][b][c] = value for the override "a.b.c=value".
void apply_override(YAML::Node root, const std::string& assignment) {
  const auto eq = assignment.find('=');
  FD_CHECK_ARG(eq != std::string::npos && eq > 0,
               "--set expects key.path=value, got '", assignment, "'");
  const std::string key = assignment.substr(0, eq);
  const std::string text = assignment.substr(eq + 1);
  std::vector<std::string> parts;
  std::stringstream stream(key);
  std::string part;
  while (std::getline(stream, part, '.')) {
    FD_CHECK_ARG(!part.empty(), "--set: malformed key '", key, "'");
    parts.push_back(part);
  }
  YAML::Node value;
  if (text.empty()) {
    value = YAML::Node(std::string());
  } else {
    try {
      value = YAML::Load(text);
    } catch (const YAML::Exception&) {
      value = YAML::Node(text);
    }
    if (value.IsMap() || value.IsNull()) value = YAML::Node(text);
  }
  // YAML::Node's operator= assigns through the handle; reset() rebinds it.
  YAML::Node node;
  node.reset(root);
  for (size_t i = 0; i + 1 < parts.size(); ++i) {
    if (!node[parts[i]].IsDefined() || node[parts[i]].IsNull()) {
      node[parts[i]] = YAML::Node(YAML::NodeType::Map);
    }
    YAML::Node child = node[parts[i]];
    FD_CHECK_ARG(child.IsMap(), "--set ", key, ": '", parts[i], "' is not a section");
    node.reset(child);
  }
  node[parts.back()] = value;
}

}  // namespace

train::MonoTrainerOptions mono_trainer_options(const Config& c, const std::string& resolved_yaml) {
  train::MonoTrainerOptions o;
  o.data = c.data;
  o.augment = c.augment;
  o.depth = c.model.depth;
  o.pose_net = c.model.pose_net;
  o.pose = c.model.pose;
  o.loss = c.loss;
  o.loss.min_depth = c.model.depth.min_depth;
  o.loss.max_depth = c.model.depth.max_depth;
  o.train = c.train;
  o.config_yaml = resolved_yaml;
  return o;
}

eval::MonoEvalOptions mono_eval_options(const Config& c, const std::string& checkpoint) {
  eval::MonoEvalOptions o;
  o.data = c.data;
  o.depth = c.model.depth;
  o.eval = c.eval;
  o.pose_source = c.model.pose.source;
  o.checkpoint = checkpoint;
  o.device = c.train.device;
  return o;
}

train::MvsTrainerOptions mvs_trainer_options(const Config& c, const std::string& resolved_yaml) {
  train::MvsTrainerOptions o;
  o.data = c.data;
  o.mvs = c.model.mvs;
  o.loss = c.mvs_loss;
  o.loss.alpha = c.loss.alpha;
  o.loss.uncertainty = c.model.mvs.uncertainty;
  o.train = c.train;
  o.config_yaml = resolved_yaml;
  return o;
}

eval::MvsEvalOptions mvs_eval_options(const Config& c, const std::string& checkpoint) {
  eval::MvsEvalOptions o;
  o.data = c.data;
  o.mvs = c.model.mvs;
  o.eval = c.eval;
  o.checkpoint = checkpoint;
  o.device = c.train.device;
  o.coverage = c.eval.coverage;
  return o;
}

train::FusionTrainerOptions fusion_trainer_options(const Config& c, const std::string& resolved_yaml) {
  train::FusionTrainerOptions o;
  o.data = c.data;
  o.augment = c.augment;
  o.depth = c.model.depth;
  o.pose_net = c.model.pose_net;
  o.pose = c.model.pose;
  o.mvs = c.model.mvs;
  o.loss = c.loss;
  o.loss.min_depth = c.model.depth.min_depth;
  o.loss.max_depth = c.model.depth.max_depth;
  o.fusion = c.fusion;
  o.mono_frame_ids = c.fusion_mono_frame_ids;
  o.train = c.train;
  o.config_yaml = resolved_yaml;
  return o;
}

eval::FusedEvalOptions fused_eval_options(const Config& c, const std::string& depth_checkpoint) {
  eval::FusedEvalOptions o;
  o.data = c.data;
  o.depth = c.model.depth;
  o.mvs = c.model.mvs;
  o.fusion = c.fusion;
  o.eval = c.eval;
  o.pose_source = c.model.pose.source;
  o.depth_checkpoint = depth_checkpoint;
  o.mvs_checkpoint = c.fusion.mvs_checkpoint;
  o.device = c.train.device;
  return o;
}

void Config::Check() const {
  data.Check();
  augment.Check();
  model.depth.Check();
  model.pose.Check();
  model.pose_net.Check();
  model.mvs.Check();
  loss.Check();
  mvs_loss.Check();
  fusion.Check();
  train.Check();
  eval.Check();
}

Config parse_config(const std::string& yaml_text, const std::vector<std::string>& overrides,
                    const std::string& source) {
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    FD_CHECK_ARG(false, source, ": invalid YAML at line ", e.mark.line + 1, ": ", e.msg);
  }
  if (!root.IsDefined() || root.IsNull()) root = YAML::Node(YAML::NodeType::Map);
  FD_CHECK_ARG(root.IsMap(), source, ": the config must be a mapping of sections");
  for (const auto& o : overrides) apply_override(root, o);
  Config config;
  try {
    Reader reader(root, source);
    visit(reader, config);
    reader.finish();
  } catch (const YAML::Exception& e) {
    // The reader checks node types before converting; this is the net under what it missed.
    FD_CHECK_ARG(false, source, ": invalid config at line ", e.mark.line + 1, ": ", e.msg);
  }
  config.Check();
  return config;
}

Config load_config(const std::string& path, const std::vector<std::string>& overrides) {
  std::ifstream in(path);
  FD_CHECK_FILE(in.good(), "config file not found or unreadable: ", path);
  std::stringstream buffer;
  buffer << in.rdbuf();
  return parse_config(buffer.str(), overrides, path);
}

std::string to_yaml(const Config& config) {
  YAML::Emitter out;
  out << YAML::BeginMap;
  Writer writer(out);
  visit(writer, const_cast<Config&>(config));  // the writer only reads
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

void save_config(const std::string& path, const Config& config) {
  io::write_file_atomic(path, to_yaml(config));
}

}  // namespace fd::config
