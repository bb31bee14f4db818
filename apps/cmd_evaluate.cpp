#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <string>

#include "commands.h"
#include "fusiondepth/config/config.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/eval/evaluate.h"
#include "fusiondepth/io/json.h"
#include "fusiondepth/io/text.h"

namespace fd::apps {
namespace {

// {"label": label, ...json}: the row's name first, as the table prints it.
io::Json labelled(const std::string& label, const io::Json& json) {
  io::Json out = {{"label", label}};
  out.update(json);
  return out;
}

}  // namespace

Runner add_evaluate(CLI::App& app) {
  struct Args {
    std::string pred_dir, gt_dir, json, csv, config, mode, checkpoint, out_dir;
    std::vector<std::string> overrides;
    std::string label;
    bool constant_baseline = false, overwrite = false;
    eval::DepthErrorOptions metrics;
  };
  auto args = std::make_shared<Args>();
  app.footer(
      "Examples:\n"
      "  fusiondepth evaluate --config configs/synthetic/mono.yaml --mode mono --json runs/mono.json\n"
      "  fusiondepth evaluate --config configs/synthetic/fusion.yaml --mode fused --json runs/fused.json\n"
      "  fusiondepth evaluate --pred-dir runs/infer_09 --gt-dir data/synthetic/sequences/09/depth_2 --median-scaling\n"
      "Prints the paper's table (Abs Rel, Sq Rel, RMSE, RMSE log, d<1.25^k), one row per pixel group where the\n"
      "data has labels; --mode mono/mvs/fused also write frames.csv, previews and sparsification plots in --out-dir.");
  app.add_option("--pred-dir", args->pred_dir, "Predicted depth: NNNNNN.png (16-bit) or NNNNNN.npy")
      ->group("Evaluating depth maps (--pred-dir or --constant-baseline)");
  app.add_option("--gt-dir", args->gt_dir, "Ground-truth depth: NNNNNN.png (16-bit, depth*256)")
      ->group("Evaluating depth maps (--pred-dir or --constant-baseline)");
  app.add_flag("--median-scaling", args->metrics.median_scaling, "Per-image median scaling")
      ->group("Metrics");
  app.add_option("--min-depth", args->metrics.min_depth, "Minimum valid depth (m)")->capture_default_str()
      ->group("Metrics");
  app.add_option("--max-depth", args->metrics.max_depth, "Maximum depth / cap (m)")->capture_default_str()
      ->group("Metrics");
  app.add_flag("--constant-baseline", args->constant_baseline,
               "Evaluate the per-image constant-depth baseline (median GT depth) instead of --pred-dir")
      ->group("Evaluating depth maps (--pred-dir or --constant-baseline)");
  app.add_option("--label", args->label, "Row label of the printed table")->group("Output");
  app.add_option("--json", args->json, "Write the metrics as JSON")->group("Output");
  app.add_option("--csv", args->csv, "Write per-frame metrics as CSV")
      ->group("Evaluating depth maps (--pred-dir or --constant-baseline)");
  app.add_option("--config", args->config, "Config of a trained model (with --mode)")
      ->group("Evaluating a trained model (--config, --mode)");
  app.add_option("--mode", args->mode, "mono | mvs | fused")
      ->group("Evaluating a trained model (--config, --mode)");
  app.add_option("--checkpoint", args->checkpoint, "Checkpoint (default: train.out_dir/last.pt)")
      ->group("Evaluating a trained model (--config, --mode)");
  app.add_option("--out-dir", args->out_dir, "Per-frame CSV and previews (default: train.out_dir/eval_MODE)")
      ->group("Evaluating a trained model (--config, --mode)");
  app.add_option("--set", args->overrides, "Override a config key: key.path=value (repeatable)")
      ->group("Evaluating a trained model (--config, --mode)");
  app.add_flag("--overwrite", args->overwrite,
               "Write over what an earlier evaluation left: the --json and --csv files and the --out-dir folder")
      ->group("Output");
  CLI::App* cli = &app;
  return [=] {
    // Nothing an earlier evaluation wrote is replaced without --overwrite.
    for (const auto* file : {&args->json, &args->csv}) {
      if (!file->empty()) refuse_to_overwrite("evaluate", *file, args->overwrite, "a file");
    }
    if (!args->config.empty() || !args->mode.empty()) {
      FD_CHECK_ARG(!args->config.empty() && !args->mode.empty(), "evaluate needs both --config and --mode");
      FD_CHECK_ARG(args->mode == "mono" || args->mode == "mvs" || args->mode == "fused", "evaluate --mode ",
                   args->mode, ": expected mono, mvs or fused");
      // The flags of evaluating a --pred-dir apply to a config too, as the eval keys they stand for;
      // --gt-dir and --csv have no meaning here (GT comes from data.depth_dir, per-frame CSVs go
      // to --out-dir) and are refused rather than ignored.
      FD_CHECK_ARG(cli->count("--gt-dir") == 0, "evaluate --config reads the ground truth from each test sequence's "
                   "data.depth_dir; --gt-dir is for --pred-dir");
      FD_CHECK_ARG(cli->count("--csv") == 0, "evaluate --config writes its per-frame CSV into --out-dir (frames.csv); "
                   "--csv is for --pred-dir");
      FD_CHECK_ARG(!args->constant_baseline, "evaluate --constant-baseline needs --gt-dir, not --config");
      auto overrides = args->overrides;
      if (cli->count("--min-depth") > 0) overrides.push_back(fd::core::str_cat("eval.min_depth=", args->metrics.min_depth));
      if (cli->count("--max-depth") > 0) overrides.push_back(fd::core::str_cat("eval.max_depth=", args->metrics.max_depth));
      if (args->metrics.median_scaling) overrides.push_back("eval.median_scaling=true");
      const auto config = config::load_config(args->config, overrides);
      core::set_num_threads(config.train.threads);
      const std::string checkpoint =
          args->checkpoint.empty() ? config.train.out_dir + "/last.pt" : args->checkpoint;
      const std::string out_dir = args->out_dir.empty() ? config.train.out_dir + "/eval_" + args->mode : args->out_dir;
      refuse_to_overwrite("evaluate", out_dir, args->overwrite, "files (an earlier evaluation's?)");
      const std::string label = args->label.empty() ? args->mode : args->label;
      eval::DepthErrors mean;
      size_t frames = 0;
      bool median = false;
      std::string report;
      io::Json json;
      eval::GroupErrors groups;
      if (args->mode == "mono") {
        auto o = config::mono_eval_options(config, checkpoint);
        o.out_dir = out_dir;
        const auto r = eval::evaluate_mono(o);
        mean = r.errors.mean;
        frames = r.errors.frames.size();
        median = r.median_scaling;
        json = eval::mono_json(r);
        groups = r.groups;
        report = fd::core::str_cat("frames: ", frames, ", skipped (no valid GT): ", r.errors.skipped_no_gt,
                                   ", median scaling: ", median ? "on" : "off", ", ",
                                   static_cast<int>(1000 * r.seconds_per_frame), " ms/frame");
      } else if (args->mode == "fused") {
        auto o = config::fused_eval_options(config, checkpoint);
        o.out_dir = out_dir;
        const auto r = eval::evaluate_fused(o);
        mean = r.fused.mean;
        frames = r.fused.frames.size();
        median = r.median_scaling;
        groups = r.groups;
        json = eval::fused_json(r);
        const std::string fs = fd::core::str_cat(" [", r.fused_scaling(), "]");
        const std::string ms = fd::core::str_cat(" [", r.mono_scaling(), "]");
        report = fd::core::str_cat(
            "frames: ", frames, ", scaling: fused ", r.fused_scaling(), ", DepthNet alone ", r.mono_scaling(),
            ", MVSNet metric; scale alignment: ",
            r.aligned ? fd::core::str_cat("on (mean factor ", r.mean_scale, ")") : std::string("off"),
            r.unaligned_frames > 0
                ? fd::core::str_cat(" (", r.unaligned_frames, " frames without observations median-scaled instead)")
                : std::string(),
            ", inlier observations per frame: ", static_cast<int64_t>(r.inliers_per_frame),
            r.gated_per_frame > 0
                ? fd::core::str_cat(" (", static_cast<int64_t>(r.gated_per_frame),
                                    " more gated by the depth ratio or the photometric gate)")
                : std::string(),
            ", refined pixels: ",
            100 * r.refined_fraction, "%, ", static_cast<int>(1000 * r.seconds_mvs), " ms MVS + ",
            static_cast<int>(1000 * r.seconds_fusion), " ms fusion per frame\n",
            eval::table_row(r.mono, "  same DepthNet alone" + ms), "\n",
            eval::table_row(r.mvs, "  MVSNet alone [metric]"), "\n", "on the refined pixels only:\n",
            eval::table_row(r.fused_refined, "  fused" + fs), "\n", eval::table_row(r.mono_refined, "  DepthNet" + ms),
            "\n", eval::table_row(r.mvs_refined, "  MVSNet [metric]"), "\n",
            "filter inputs (medians over the inlier observations, inverse depth 1/m): prior sigma0 ",
            r.filter_inputs.prior_sigma, " (true error ", r.filter_inputs.prior_error, "), observation tau ",
            r.filter_inputs.tau, " (true error ", r.filter_inputs.observation_error, "), |x - mu0| ",
            r.filter_inputs.innovation, "; ", 100 * r.filter_inputs.outside_outlier_range,
            "% of the observations outside [z_min, z_max]; RMS true error of the prior ",
            r.filter_inputs.prior_error_rms, ", of the observations ", r.filter_inputs.observation_error_rms, "\n",
            "AUSE abs_rel / rmse / 1-a1: before refinement ", r.before.ause.at("abs_rel"), " / ",
            r.before.ause.at("rmse"), " / ", r.before.ause.at("one_minus_a1"), ", after ", r.after.ause.at("abs_rel"),
            " / ", r.after.ause.at("rmse"), " / ", r.after.ause.at("one_minus_a1"));
      } else {
        auto o = config::mvs_eval_options(config, checkpoint);
        o.out_dir = out_dir;
        const auto r = eval::evaluate_mvs(o);
        mean = r.all.mean;
        frames = r.all.frames.size();
        median = o.eval.median_scaling == "true";
        json = eval::mvs_json(r, median);
        groups = r.groups;
        // "abs_rel / rmse / 1-a1" of an AUSE or AURG map; nan where a curve has no frame.
        const auto three = [](const std::map<std::string, double>& m) {
          const auto at = [&](const char* key) { return m.count(key) ? m.at(key) : std::nan(""); };
          return fd::core::str_cat(at("abs_rel"), " / ", at("rmse"), " / ", at("one_minus_a1"));
        };
        report = fd::core::str_cat(
            "frames: ", frames, ", median scaling: ", median ? "on" : "off", ", ",
            static_cast<int>(1000 * r.seconds_per_frame), " ms/frame; the ", static_cast<int>(100 * r.coverage),
            "% most confident pixels: abs_rel ", r.confident.abs_rel, ", rmse ", r.confident.rmse, ", a1 ",
            r.confident.a1, " (ranked by the entropy alone: abs_rel ", r.confident_entropy.abs_rel, ", rmse ",
            r.confident_entropy.rmse, ", a1 ", r.confident_entropy.a1, ")\n",
            "AUSE abs_rel / rmse / 1-a1: uncertainty ", three(r.sparsification.ause), ", entropy ",
            three(r.sparsification_entropy.ause), "; AURG ", three(r.sparsification.aurg), ", entropy ",
            three(r.sparsification_entropy.aurg),
            r.sparsification_skipped > 0
                ? fd::core::str_cat(" (", r.sparsification_skipped, " rankings left out: not finite)")
                : std::string());
        for (const auto& [group, g] : r.group_uncertainty) {
          report += fd::core::str_cat("\nmean uncertainty on ", group, ": log-variance ", g.log_var, ", entropy ",
                                      g.entropy, " nats");
        }
      }
      std::printf("%s\n%s\n%s\n", eval::table_header().c_str(), eval::table_row(mean, label).c_str(), report.c_str());
      for (const auto& [group, e] : groups) {
        std::printf("%s\n", eval::table_row(e, "  " + label + ": " + group).c_str());
      }
      if (!args->json.empty()) io::write_json(args->json, labelled(label, json));
      return 0;
    }
    FD_CHECK_ARG(args->overrides.empty(), "evaluate --set needs --config and --mode (evaluating --pred-dir or "
                 "--constant-baseline against --gt-dir reads no config)");
    FD_CHECK_ARG(cli->count("--checkpoint") == 0 && cli->count("--out-dir") == 0,
                 "evaluate --checkpoint and --out-dir need --config and --mode (evaluating --pred-dir or "
                 "--constant-baseline writes only --json and --csv)");
    FD_CHECK_ARG(!args->gt_dir.empty(), "evaluate needs --gt-dir");
    FD_CHECK_ARG(args->constant_baseline != !args->pred_dir.empty(),
                 "evaluate needs exactly one of --pred-dir and --constant-baseline");
    if (args->constant_baseline) args->metrics.median_scaling = true;
    const auto result =
        args->constant_baseline
            ? eval::evaluate_constant_baseline(args->gt_dir, args->metrics)
            : eval::evaluate_directories(args->pred_dir, args->gt_dir, args->metrics);
    const std::string label = !args->label.empty()        ? args->label
                              : args->constant_baseline ? "constant (median GT)"
                                                        : "predictions";
    std::printf("%s\n%s\n", eval::table_header().c_str(), eval::table_row(result.mean, label).c_str());
    std::printf("frames: %zu, skipped (no valid GT): %lld, median scaling: %s\n",
                result.frames.size(), static_cast<long long>(result.skipped_no_gt),
                args->metrics.median_scaling ? "on" : "off");
    if (!args->json.empty()) {
      io::write_json(args->json, labelled(label, eval::errors_json(result.mean, static_cast<int64_t>(result.frames.size()),
                                                                   args->metrics.median_scaling)));
    }
    if (!args->csv.empty()) eval::write_frame_csv(args->csv, result.frames);
    return 0;
  };
}

}  // namespace fd::apps
