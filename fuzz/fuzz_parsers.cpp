// libFuzzer target for the parsers of everything a user hands us: KITTI calib.txt, poses and
// times.txt, PFM, NPY, PNG headers, DTU cameras and pair files, PyTorch state_dict files (the
// ImageNet weights users download), and YAML configs. The target is chosen by FD_FUZZ_TARGET
// (calib, poses, times, pfm, npy, png, dtu_cam, dtu_pair, state_dict, config).
//
// The contract checked: malformed input throws fd::core::FileError (or std::invalid_argument for a
// config) with a message; anything else (a crash, a sanitizer report, another exception type, a
// LibTorch error, an empty message) is a finding. Configs also round-trip: to_yaml of what was
// parsed parses back to the same YAML.
//
// Built twice: with clang -fsanitize=fuzzer,address,undefined by scripts/fuzz.sh, and with the
// normal build plus replay_main.cpp, which runs the committed corpus (fuzz/corpus/TARGET, crashes
// found earlier included) as a ctest.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>

#include "fusiondepth/config/config.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/data/dtu.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/npy.h"
#include "fusiondepth/io/pfm.h"
#include "fusiondepth/io/state_dict.h"

namespace {

std::string g_target;
std::string g_file;

[[noreturn]] void finding(const std::string& what) {
  std::fprintf(stderr, "fuzz_parsers(%s): %s\n", g_target.c_str(), what.c_str());
  std::abort();
}

void write_input(const uint8_t* data, size_t size) {
  std::ofstream out(g_file, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  out.close();
  if (!out) finding("cannot write the input file " + g_file);
}

void run_config(const uint8_t* data, size_t size) {
  // Bytes before the first NUL are the YAML; lines after it are --set overrides.
  const std::string input(reinterpret_cast<const char*>(data), size);
  const size_t nul = input.find('\0');
  const std::string yaml = input.substr(0, nul);
  std::vector<std::string> overrides;
  if (nul != std::string::npos) {
    size_t at = nul + 1;
    while (at <= input.size() && overrides.size() < 8) {
      const size_t end = std::min(input.find('\n', at), input.size());
      overrides.push_back(input.substr(at, end - at));
      at = end + 1;
    }
  }
  fd::config::Config config;
  try {
    config = fd::config::parse_config(yaml, overrides, "fuzz.yaml");
  } catch (const std::invalid_argument& e) {
    if (std::strlen(e.what()) == 0) finding("empty error message");
    return;
  } catch (const fd::core::FileError& e) {
    if (std::strlen(e.what()) == 0) finding("empty error message");
    return;
  }
  const std::string once = fd::config::to_yaml(config);
  std::string twice;
  try {
    twice = fd::config::to_yaml(fd::config::parse_config(once, {}, "roundtrip.yaml"));
  } catch (const std::exception& e) {
    finding(std::string("a parsed config does not parse back: ") + e.what() + "\n" + once);
  }
  if (once != twice) finding("config round trip differs:\n" + once + "\n---\n" + twice);
}

void run_file_parser() {
  if (g_target == "calib") {
    fd::data::read_calibration(g_file);
  } else if (g_target == "poses") {
    fd::data::read_poses(g_file);
  } else if (g_target == "times") {
    fd::data::read_times(g_file);
  } else if (g_target == "pfm") {
    const auto info = fd::io::read_pfm_info(g_file);
    const auto image = fd::io::read_pfm(g_file);  // must agree with the header-only reader
    if (image.size(-1) != info.width || image.size(-2) != info.height) finding("read_pfm and read_pfm_info disagree");
  } else if (g_target == "npy") {
    fd::io::read_npy(g_file);
  } else if (g_target == "png") {
    fd::io::read_png_info(g_file);
  } else if (g_target == "dtu_cam") {
    fd::data::read_dtu_camera(g_file);
  } else if (g_target == "dtu_pair") {
    fd::data::read_dtu_pairs(g_file);
  } else if (g_target == "state_dict") {
    fd::io::read_state_dict(g_file);
  } else {
    std::fprintf(stderr, "FD_FUZZ_TARGET must be one of calib, poses, times, pfm, npy, png, dtu_cam, "
                         "dtu_pair, state_dict, config; got '%s'\n", g_target.c_str());
    std::exit(2);
  }
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  const char* target = std::getenv("FD_FUZZ_TARGET");
  g_target = target != nullptr ? target : "";
  const char* shm = "/dev/shm";
  const std::string dir = std::filesystem::is_directory(shm) ? shm : std::filesystem::temp_directory_path().string();
  g_file = dir + "/fd_fuzz_" + std::to_string(::getpid()) + "_" + g_target;
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (g_target == "config") {
    run_config(data, size);
    return 0;
  }
  write_input(data, size);
  try {
    run_file_parser();
  } catch (const fd::core::FileError& e) {
    const std::string what = e.what();
    if (what.empty()) finding("empty error message");
    // The message must name the file it is about.
    if (what.find(g_file) == std::string::npos) finding("error message without the path: " + what);
  }
  return 0;
}
