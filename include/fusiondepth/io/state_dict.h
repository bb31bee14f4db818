// PyTorch state_dict files: what Python's torch.save(model.state_dict(), path) writes (the
// ImageNet weights torchvision publishes) and torch::pickle_save of a dict of tensors.
#pragma once

#include <torch/types.h>

#include <map>
#include <string>
#include <vector>

namespace fd::io {

// Reads a state_dict file: one written by Python's torch.save(model.state_dict(), path) (zip
// format, PyTorch >= 1.6; the OrderedDict that Python's state_dict() returns is supported), or by
// torch::pickle_save of a dict of tensors. Non-tensor entries are skipped. Throws
// fd::core::FileError naming the path when the file is missing, unreadable or not a dict.
std::map<std::string, torch::Tensor> read_state_dict(const std::string& path);

// The same for the file's bytes; `path` names them in errors.
std::map<std::string, torch::Tensor> read_state_dict(const std::vector<char>& bytes, const std::string& path);

}  // namespace fd::io
