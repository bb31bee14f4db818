#include "fusiondepth/config/config.h"

#include <yaml-cpp/yaml.h>

#include <cctype>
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
  v.field("root", o.root,
          "dataset folder: KITTI odometry layout (sequences/, poses/) or the DTU training layout");
  v.field("format", o.format,
          "dataset layout: kitti or dtu (dtu: MVS training only, sequence ids are scan numbers)");
  v.field("height", o.height,
          "network input height (pixels, a multiple of 32); images are resized, K scaled with them");
  v.field("width", o.width,
          "network input width (pixels, a multiple of 32); images are resized, K scaled with them");
  v.field("train_sequences", o.train_sequences,
          "two-digit training sequence ids such as 00 (dtu: scan numbers, 01 = scan1)");
  v.field("test_sequences", o.test_sequences,
          "two-digit test sequence ids, read with camera 2 (never used for validation)");
  v.field("cameras", o.cameras,
          "colour cameras of the training sequences, each a monocular sequence: [2], [3] or [2, 3]");
  v.field("val_stride", o.val_stride,
          "hold out every n-th target frame of the training sequences to validate (0 = none, or >= 2)");
  v.field("val_sequences", o.val_sequences,
          "whole sequences for validation, neither training nor test ones (instead of val_stride)");
  v.field("frame_ids", o.frame_ids,
          "frame offsets of a sample: 0 (the target) first, then the sources (dtu: only their count)");
  v.field("intrinsics", o.intrinsics,
          "camera matrix K: calib (calib.txt, scaled to the frame) or monodepth2 (its fixed KITTI K)");
  v.field("depth_dir", o.depth_dir,
          "ground-truth depth folder inside each sequence (16-bit PNG, depth*256; camera 2 only)");
  v.field("num_workers", o.num_workers, "data loader worker threads (0 to 64)");
  v.field("skip_bad_frames", o.skip_bad_frames,
          "drop unreadable frames and the samples that need them, counted on stderr (false: an error)");
}

template <typename V>
void visit(V& v, data::AugmentOptions& o) {
  v.field("jitter_probability", o.jitter_probability,
          "probability of colour jitter per sample (network input only; the loss sees the originals)");
  v.field("brightness", o.brightness, "brightness jitter: factor drawn from [1-x, 1+x], x in [0, 1)");
  v.field("contrast", o.contrast, "contrast jitter: factor drawn from [1-x, 1+x], x in [0, 1)");
  v.field("saturation", o.saturation, "saturation jitter: factor drawn from [1-x, 1+x], x in [0, 1)");
  v.field("hue", o.hue, "hue jitter: shift drawn from [-x, x], fraction of the colour circle, x in [0, 0.5]");
  v.field("flip_probability", o.flip_probability,
          "probability of a horizontal flip per sample (images, K and poses mirrored)");
}

template <typename V>
void visit(V& v, nets::DepthNetOptions& o) {
  v.field("num_layers", o.num_layers, "layers of the DepthNet's ResNet encoder: 18, 34 or 50");
  v.field("min_depth", o.min_depth, "depth at sigmoid disparity 1 (metres); also the depth range of L_mono");
  v.field("max_depth", o.max_depth, "depth at sigmoid disparity 0 (metres); also the depth range of L_mono");
  v.field("init_depth", o.init_depth,
          "initial depth of the disparity heads (metres, in the range; 0 = off), needed with gt poses");
  v.field("uncertainty", o.uncertainty,
          "uncertainty heads: log-variance of the inverse depth per scale (train_fusion needs them)");
  v.field("num_scales", o.num_scales, "output scales from full resolution down by factors of 2: 1 to 4");
  v.field("weights", o.weights,
          "optional encoder weights file (a torch.save of a ResNet state_dict); empty: random init");
}

template <typename V>
void visit(V& v, nets::CascadeMvsOptions& o) {
  v.field("num_depths", o.num_depths, "depth hypotheses per stage, coarse to fine (3 entries, each >= 2)");
  v.field("interval_ratios", o.interval_ratios,
          "per-stage hypothesis interval in units of (depth range) / 192 of the sampled quantity");
  v.field("depth_min", o.depth_min,
          "near end of the stage-1 hypothesis range (metres); every stage stays inside the range");
  v.field("depth_max", o.depth_max,
          "far end of the stage-1 hypothesis range (metres); every stage stays inside the range");
  v.field("sampling", o.sampling,
          "hypothesis spacing: inverse (uniform in 1/d, outdoor scenes) or uniform (uniform in d)");
  v.field("base_channels", o.base_channels,
          "feature pyramid base channels b: 4b, 2b, b channels at 1/4, 1/2 and full resolution");
  v.field("uncertainty", o.uncertainty,
          "uncertainty heads f_u: per-stage log-variance from the entropy (eq. 5), used by eq. 6");
}

template <typename V>
void visit(V& v, losses::MonoLossOptions& o) {
  v.field("alpha", o.alpha,
          "weight alpha of SSIM in the photometric error (L_mono and the MVSNet loss), in [0, 1]");
  v.field("smoothness", o.smoothness,
          "weight lambda of L_mono's edge-aware smoothness (scale s uses lambda / 2^s)");
  v.field("automask", o.automask,
          "auto-masking (Monodepth2) of pixels that an unwarped source explains better");
  v.field("photometric_kernel", o.photometric_kernel,
          "the photometric error's implementation (L_mono and the MVSNet loss): fused (one CPU kernel "
          "where it applies, tensor ops elsewhere) or composite (tensor ops everywhere)");
}

template <typename V>
void visit(V& v, losses::MvsLossOptions& o) {
  v.field("mvs_mode", o.mode,
          "loss of the MVSNet: self_supervised (photometric NLL, eq. 6) or supervised (GT smooth-L1)");
  v.field("mvs_stage_weights", o.stage_weights,
          "per-stage weights of the MVSNet loss, coarse to fine (one per model.mvs.num_depths entry)");
  v.field("mvs_smoothness", o.smoothness,
          "self-supervised MVSNet loss: smoothness weight on mean-normalised inverse depth (0 = off)");
}

template <typename V>
void visit(V& v, ModelConfig& o) {
  v.section("depth", "the DepthNet: ResNet encoder, Monodepth2 depth decoder and uncertainty heads",
            [&] { visit(v, o.depth); });
  v.section("mvs", "the Cascade MVSNet: cost-volume stages at 1/4, 1/2 and full resolution",
            [&] { visit(v, o.mvs); });
  v.section("pose", "where the poses come from, and the PoseNet's encoder", [&] {
    v.field("source", o.pose.source,
            "pose source: posenet (PoseNet, depth up to scale) or gt (dataset poses, metric depth)");
    v.field("num_layers", o.pose_net.num_layers, "layers of the PoseNet's ResNet encoder: 18, 34 or 50");
    v.field("weights", o.pose_net.weights,
            "optional PoseNet encoder weights (3-channel weights fill its 6 channels); empty: random");
  });
}

template <typename V>
void visit(V& v, train::TrainOptions& o) {
  v.field("out_dir", o.out_dir, "run folder for config.yaml, log.csv and the checkpoints");
  v.field("batch_size", o.batch_size, "samples per step (per process in distributed runs)");
  v.field("epochs", o.epochs, "training epochs, used when num_steps is 0");
  v.field("num_steps", o.num_steps, "training steps; 0 = train for epochs");
  v.field("lr", o.lr, "initial learning rate of the Adam optimiser");
  v.field("seed", o.seed, "random seed of initialisation, shuffling and augmentation");
  v.field("threads", o.threads, "intra-op CPU threads; 0 = all hardware threads");
  v.field("device", o.device, "compute device: auto (CUDA when available), cpu, cuda or cuda:N");
  v.field("resume", o.resume, "resume from out_dir/last.pt when it exists");
  v.field("lr_decay_at", o.lr_decay_at,
          "fraction of the steps after which the learning rate decays, in (0, 1]");
  v.field("lr_decay_factor", o.lr_decay_factor,
          "factor the learning rate is multiplied by at lr_decay_at, in (0, 1]");
  v.field("checkpoint_every", o.checkpoint_every, "write a checkpoint every N steps (0 = only at the end)");
  v.field("keep_checkpoints", o.keep_checkpoints, "how many of the newest checkpoints to keep (at least 1)");
  v.field("val_every", o.val_every,
          "validation loss every N steps (0 = never), on data.val_stride or data.val_sequences");
  v.field("val_batches", o.val_batches, "batches per validation");
  v.field("max_bad_steps", o.max_bad_steps,
          "stop after this many consecutive steps with a non-finite loss or gradient");
  v.field("autocast", o.autocast,
          "network forward passes under autocast: none or bf16 (train_mono and train_mvs only)");
}

template <typename V>
void visit(V& v, eval::EvalOptions& o) {
  v.field("max_depth", o.max_depth, "ground truth and predictions are capped at this depth (metres)");
  v.field("min_depth", o.min_depth, "ground truth below this depth is invalid (metres)");
  v.field("median_scaling", o.median_scaling,
          "per-image median scaling: auto (on where the depth is up to scale), true or false");
  v.field("coverage", o.coverage,
          "multi-view stage: fraction of pixels kept when ranked by predicted uncertainty, in (0, 1]");
  v.field("frame_stride", o.frame_stride,
          "fused evaluation and inference: use every n-th test frame (1 = all)");
}

template <typename V>
void visit(V& v, fusion::ConsistencyOptions& o) {
  v.field("max_reprojection_error", o.max_reprojection_error,
          "e1: largest round-trip (t -> s -> t) reprojection error of an agreeing view (pixels)");
  v.field("max_relative_depth_error", o.max_relative_depth_error,
          "e2: largest depth difference of an agreeing view (fraction of the target's depth)");
  v.field("min_consistent_views", o.min_consistent_views,
          "agreeing source views of its view set an observation needs (at least 1)");
  v.field("pixel_noise", o.pixel_noise,
          "matching error behind an observation's variance tau^2 (pixels, as in SVO)");
  v.field("spread_weight", o.spread_weight,
          "weight w of (x - median over view sets)^2 added to tau^2 (not in the paper; 0 = off)");
  v.field("uncertainty_weight", o.uncertainty_weight,
          "weight b: tau^2 times exp(b (U - median U)), U the MVSNet's log-variance (not in paper; 0 = off)");
}

template <typename V>
void visit(V& v, fusion::DepthFilterOptions& o) {
  v.field("a0", o.a0, "prior parameter a of the Beta distribution on the inlier ratio (eq. 10)");
  v.field("b0", o.b0, "prior parameter b of the Beta distribution on the inlier ratio (eq. 10)");
  v.field("min_inv_depth", o.min_inv_depth,
          "lower bound z_min of the uniform outlier range (inverse depth, 1/m; eq. 10)");
  v.field("outlier_range_sigmas", o.outlier_range_sigmas,
          "half-width k of the outlier range in prior standard deviations (eq. 10)");
  v.field("min_sigma", o.min_sigma, "smallest prior standard deviation sigma0 (inverse depth, 1/m)");
  v.field("max_depth_ratio", o.max_depth_ratio,
          "gate (not in paper): skip observations off the prior depth by over this factor (0 = off)");
  v.field("disagreement_weight", o.disagreement_weight,
          "weight c of (mu - mu0)^2 added to the reported variance (not in the paper; 0 = off)");
  v.field("reported_sigma", o.reported_sigma,
          "reported variance: filter (posterior) or gaussian (unfloored sigma0 with the taken taus; not in paper)");
  v.field("photometric_gate", o.photometric_gate,
          "skip observations whose reprojection error exceeds the prior depth's (not in the paper)");
  v.field("photometric_margin", o.photometric_margin,
          "photometric_gate: error an observation may exceed the prior depth's by (SSIM + L1 units)");
}

template <typename V>
void visit(V& v, Config& c, fusion::FusionOptions& o) {
  v.field("view_sets", o.view_sets,
          "source-view sets as frame offsets, one filter update each, in order (in data.frame_ids)");
  v.field("align_scale", o.align_scale,
          "median-align mono depth to inlier MVS depth before filtering: auto (posenet), true, false");
  v.field("mvs_batch", o.mvs_batch,
          "most MVSNet runs per forward (one run: one reference view with its sources)");
  v.field("nll_weight", o.nll_weight, "train_fusion: weight of the NLL term (eq. 11)");
  v.field("nll_max_depth_ratio", o.nll_max_depth_ratio,
          "train_fusion: NLL skips pixels whose fused depth is off the prior's by over this factor (0 = off)");
  v.field("training_prior", o.training_prior,
          "train_fusion: filter prior: pretrained (frozen stage-1 DepthNet) or online (trained net)");
  v.field("depth_checkpoint", o.depth_checkpoint,
          "train_fusion: the pretrained stage-1 DepthNet (train_mono's last.pt)");
  v.field("mvs_checkpoint", o.mvs_checkpoint,
          "the frozen MVSNet of train_fusion and fused evaluation (train_mvs's last.pt)");
  v.field("cache_observations", o.cache_observations,
          "train_fusion: keep the MVS observations of training frames in out_dir/observations");
  v.field("mono_frame_ids", c.fusion_mono_frame_ids,
          "train_fusion: source frame offsets of L_mono (all in data.frame_ids)");
  v.section("consistency", "multi-view consistency check of the MVS observations",
            [&] { visit(v, o.consistency); });
  v.section("filter", "the per-pixel Bayesian depth filter on inverse depth (eqs. 7-10)",
            [&] { visit(v, o.filter); });
}

template <typename V>
void visit(V& v, Config& c) {
  v.section("data", "the dataset: where it is, which sequences and cameras, the frame size", [&] {
    visit(v, c.data);
    v.section("augment", "training augmentation: colour jitter and horizontal flips",
              [&] { visit(v, c.augment); });
  });
  v.section("model", "the networks: DepthNet, Cascade MVSNet and the pose source",
            [&] { visit(v, c.model); });
  v.section("loss", "the training losses: L_mono and the MVSNet loss", [&] {
    visit(v, c.loss);
    visit(v, c.mvs_loss);
  });
  v.section("fusion", "the fusion stage: view sets, consistency check, depth filter, train_fusion inputs",
            [&] { visit(v, c, c.fusion); });
  v.section("train", "the training run: output folder, schedule, checkpoints, validation, device",
            [&] { visit(v, c.train); });
  v.section("eval", "the evaluation: depth range, median scaling, uncertainty coverage, frame stride",
            [&] { visit(v, c.eval); });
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
  void field(const std::string& name, T& value, const char* /*doc*/) {
    auto& frame = stack_.back();
    frame.seen.insert(name);
    if (frame.node.IsNull()) return;
    const YAML::Node child = frame.node[name];
    if (!child.IsDefined()) return;
    convert(child, frame.prefix + name, value);
  }

  void section(const std::string& name, const char* /*doc*/, const std::function<void()>& body) {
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
  // The shortest of %.15g..%.17g that reads back as the same double (0.2, not 0.20000000000000001).
  char buffer[64];
  for (int digits = 15; digits <= 17; ++digits) {
    std::snprintf(buffer, sizeof(buffer), "%.*g", digits, v);
    if (std::strtod(buffer, nullptr) == v) break;
  }
  // Make sure it reads back as a number with a decimal point or exponent (not an integer).
  std::string s = buffer;
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";
  return s;
}

// One value of each type the schema holds, as YAML (lists in flow style).
void emit(YAML::Emitter& out, const std::string& v) { out << YAML::DoubleQuoted << v; }
void emit(YAML::Emitter& out, int v) { out << v; }
void emit(YAML::Emitter& out, int64_t v) { out << static_cast<long long>(v); }
void emit(YAML::Emitter& out, uint64_t v) { out << static_cast<unsigned long long>(v); }
void emit(YAML::Emitter& out, double v) { out << format_double(v); }
void emit(YAML::Emitter& out, bool v) { out << (v ? "true" : "false"); }
template <typename T>
void emit(YAML::Emitter& out, const std::vector<T>& v) {
  out << YAML::Flow << YAML::BeginSeq;
  for (const auto& x : v) emit(out, x);
  out << YAML::EndSeq;
}

// The config as YAML; with docs, each key and section carries its one-line doc as a comment.
class Writer {
 public:
  Writer(YAML::Emitter& out, bool docs) : out_(out), docs_(docs) {}

  template <typename T>
  void field(const std::string& name, const T& v, const char* doc) {
    out_ << YAML::Key << name << YAML::Value;
    emit(out_, v);
    if (docs_) out_ << YAML::Comment(doc);
  }
  void section(const std::string& name, const char* doc, const std::function<void()>& body) {
    out_ << YAML::Key << name << YAML::Value;
    if (docs_) out_ << YAML::Comment(doc);
    out_ << YAML::BeginMap;
    body();
    out_ << YAML::EndMap;
  }

 private:
  YAML::Emitter& out_;
  bool docs_;
};

// The reference in Markdown: one table per section, a row per key (its full path, its value as
// YAML, its doc).
class MarkdownWriter {
 public:
  template <typename T>
  void field(const std::string& name, const T& v, const char* doc) {
    YAML::Emitter value;
    value << YAML::Flow;
    emit(value, v);
    std::string text = value.c_str();
    for (auto& ch : text) {
      if (ch == '|') ch = '/';
    }
    rows_.back().second += "| `" + prefix_ + name + "` | `" + text + "` | " + doc + " |\n";
  }
  void section(const std::string& name, const char* doc, const std::function<void()>& body) {
    const std::string outer = prefix_;
    prefix_ += name + ".";
    const std::string key = prefix_.substr(0, prefix_.size() - 1);
    std::string sentence = doc;
    if (!sentence.empty()) sentence[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(sentence[0])));
    rows_.push_back({"## `" + key + "`\n\n" + sentence + ".\n\n", ""});
    body();
    prefix_ = outer;
  }
  std::string text() const {
    std::string out;
    for (const auto& [heading, rows] : rows_) {
      if (rows.empty()) continue;  // a section that holds only sections
      out += heading + "| key | default | meaning |\n|---|---|---|\n" + rows + "\n";
    }
    return out;
  }

 private:
  std::string prefix_;
  std::vector<std::pair<std::string, std::string>> rows_;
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
  o.loss.photometric_kernel = c.loss.photometric_kernel;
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

std::string to_yaml(const Config& config, bool docs) {
  YAML::Emitter out;
  out << YAML::BeginMap;
  Writer writer(out, docs);
  visit(writer, const_cast<Config&>(config));  // the writer only reads
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

std::string reference_markdown(const Config& config) {
  MarkdownWriter writer;
  visit(writer, const_cast<Config&>(config));  // the writer only reads
  return writer.text();
}

void save_config(const std::string& path, const Config& config) {
  io::write_file_atomic(path, to_yaml(config));
}

}  // namespace fd::config
