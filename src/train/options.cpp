#include "fusiondepth/train/options.h"

#include <cmath>

#include "fusiondepth/core/check.h"

namespace fd::train {

void TrainOptions::Check() const {
  FD_CHECK_ARG(!out_dir.empty(), "train.out_dir must not be empty");
  FD_CHECK_ARG(batch_size >= 1, "train.batch_size must be >= 1, got ", batch_size);
  FD_CHECK_ARG(epochs >= 1, "train.epochs must be >= 1, got ", epochs);
  FD_CHECK_ARG(num_steps >= 0, "train.num_steps must be >= 0 (0 = use epochs), got ", num_steps);
  FD_CHECK_ARG(std::isfinite(lr) && lr > 0, "train.lr must be a positive number, got ", lr);
  FD_CHECK_ARG(threads >= 0, "train.threads must be >= 0 (0 = all hardware threads), got ", threads);
  FD_CHECK_ARG(lr_decay_at > 0 && lr_decay_at <= 1, "train.lr_decay_at must be in (0,1], got ", lr_decay_at);
  FD_CHECK_ARG(lr_decay_factor > 0 && lr_decay_factor <= 1, "train.lr_decay_factor must be in (0,1], got ",
               lr_decay_factor);
  FD_CHECK_ARG(checkpoint_every >= 0, "train.checkpoint_every must be >= 0, got ", checkpoint_every);
  FD_CHECK_ARG(keep_checkpoints >= 1, "train.keep_checkpoints must be >= 1, got ", keep_checkpoints);
  FD_CHECK_ARG(val_every >= 0, "train.val_every must be >= 0, got ", val_every);
  FD_CHECK_ARG(val_batches >= 1, "train.val_batches must be >= 1, got ", val_batches);
  FD_CHECK_ARG(max_bad_steps >= 1, "train.max_bad_steps must be >= 1, got ", max_bad_steps);
  FD_CHECK_ARG(autocast == "none" || autocast == "bf16", "train.autocast must be none or bf16, got '", autocast, "'");
  FD_CHECK_ARG(is_device_spec(device), "train.device must be auto, cpu, cuda or cuda:N, got '", device, "'");
}

bool is_device_spec(const std::string& device) {
  if (device == "auto" || device == "cpu" || device == "cuda") return true;
  return device.rfind("cuda:", 0) == 0 && device.size() > 5 && device.size() < 9 &&
         device.find_first_not_of("0123456789", 5) == std::string::npos;
}

}  // namespace fd::train
