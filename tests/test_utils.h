// Shared test helpers.
#pragma once

#include <string>

namespace fd::testing {

// A fresh, empty directory for the running test (removed and recreated on each call).
std::string temp_dir(const std::string& suffix = "");

// Writes `content` to `path` (creating folders).
void write_text(const std::string& path, const std::string& content);

// A tiny synthetic driving set in `dir`: sequences 00 (train) and 09 (test), `frames` frames each,
// 64x192 (divisible by the networks' stride 32), scene seed `seed`, no velodyne. Returns `dir`.
std::string tiny_driving_dataset(const std::string& dir, int frames, int seed);

// Runs `fn` and returns the message of the exception it throws ("" when it does not throw).
template <typename F>
std::string error_of(F&& fn) {
  try {
    fn();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

}  // namespace fd::testing
