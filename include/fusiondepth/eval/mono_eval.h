// Evaluation and inference of a trained DepthNet (the monocular stage).
#pragma once

#include <string>
#include <vector>

#include "fusiondepth/data/options.h"
#include "fusiondepth/eval/evaluate.h"
#include "fusiondepth/eval/groups.h"
#include "fusiondepth/eval/options.h"
#include "fusiondepth/nets/options.h"

namespace fd::eval {

struct MonoEvalOptions {
  data::DatasetOptions data;   // test_sequences, resolution, root
  nets::DepthNetOptions depth;  // must match the checkpoint
  EvalOptions eval;
  std::string pose_source = "posenet";  // decides median scaling when eval.median_scaling = auto
  std::string checkpoint;               // a train_mono checkpoint (last.pt)
  std::string device = "auto";
  std::string out_dir;                  // per-frame CSV and previews go here ("" = none)
  int previews = 4;                     // colour-mapped RGB | GT | prediction images written

  // Resolved median-scaling flag.
  bool median_scaling() const;
};

struct MonoEvalResult {
  EvaluationResult errors;
  bool median_scaling = false;
  double seconds_per_frame = 0;
  GroupErrors groups;  // per label group (synthetic data with label_2), empty otherwise
};

// Predicts every frame of data.test_sequences at the training resolution, resizes the predicted
// inverse depth to the GT resolution (as Monodepth2's evaluation), and computes the table.
MonoEvalResult evaluate_mono(const MonoEvalOptions& options);

// JSON of a monocular evaluation: errors_json of every frame, then "groups".
io::Json mono_json(const MonoEvalResult& result);

struct InferOptions {
  nets::DepthNetOptions depth;
  std::string checkpoint;
  std::string device = "auto";
  int height = 192, width = 640;  // network input resolution
  std::string format = "png";     // depth output: "png" (16-bit, depth*256) or "npy" (float metres)
  bool previews = true;           // colour-mapped depth PNGs beside the outputs
};

// Runs the DepthNet on every .png/.jpg image of input_dir (sorted by name) and writes
// out_dir/NAME.{png,npy} at the input image's own resolution (+ NAME_depth.png previews).
// Returns the number of images.
int64_t infer_mono_folder(const std::string& input_dir, const std::string& out_dir,
                          const InferOptions& options);

}  // namespace fd::eval
