#include "test_utils.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "fusiondepth/data/synthetic.h"

namespace fd::testing {

std::string temp_dir(const std::string& suffix) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = info ? std::string(info->test_suite_name()) + "." + info->name() : "fd";
  for (auto& c : name) {
    if (c == '/') c = '_';
  }
  const auto dir = std::filesystem::path(::testing::TempDir()) / "fusiondepth_tests" / (name + suffix);
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir.string();
}

void write_text(const std::string& path, const std::string& content) {
  const std::filesystem::path p(path);
  if (p.has_parent_path()) std::filesystem::create_directories(p.parent_path());
  std::ofstream out(path, std::ios::binary);
  out << content;
}

std::string tiny_driving_dataset(const std::string& dir, int frames, int seed) {
  data::SyntheticOptions so;
  so.sequences = {"00", "09"};
  so.frames = frames;
  so.height = 64;
  so.width = 192;
  so.seed = static_cast<uint64_t>(seed);
  so.velodyne = false;
  data::make_synthetic(dir, so);
  return dir;
}

}  // namespace fd::testing
