#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/progress.h"
#include "fusiondepth/core/runtime.h"
#include "test_utils.h"

namespace fd::core {
namespace {

TEST(Check, ThrowsWithTheOffendingValue) {
  const int value = 7;
  try {
    FD_CHECK_ARG(value < 5, "value must be < 5, got ", value);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "value must be < 5, got 7");
  }
  EXPECT_THROW(FD_CHECK(false, "x"), std::runtime_error);
  EXPECT_THROW(FD_CHECK_FILE(false, "missing: ", "/a/b"), FileError);
  EXPECT_NO_THROW(FD_CHECK(true, "never"));
}

TEST(Progress, LineShowsCountRateAndEta) {
  ProgressOptions options;
  options.stream = nullptr;
  options.unit = "img";
  Progress progress("train", 100, options);
  progress.step(25);
  const std::string line = progress.line("loss 0.5");
  EXPECT_NE(line.find("train 25/100 (25%)"), std::string::npos) << line;
  EXPECT_NE(line.find("img/s"), std::string::npos) << line;
  EXPECT_NE(line.find("ETA"), std::string::npos) << line;
  EXPECT_NE(line.find("loss 0.5"), std::string::npos) << line;
  EXPECT_EQ(progress.count(), 25);
}

TEST(Progress, PlainModeWritesWholeLinesAndTtyModeRedraws) {
  const auto dir = fd::testing::temp_dir();
  const std::string path = dir + "/progress.txt";
  {
    std::FILE* f = std::fopen(path.c_str(), "w");
    ProgressOptions options;
    options.stream = f;
    options.force_tty = 0;
    options.plain_interval_s = 0.0;  // every step prints
    Progress progress("gen", 3, options);
    for (int i = 0; i < 3; ++i) progress.step();
    progress.finish();
    std::fclose(f);
  }
  std::string text;
  {
    std::FILE* f = std::fopen(path.c_str(), "r");
    char buffer[4096];
    const size_t n = std::fread(buffer, 1, sizeof(buffer), f);
    text.assign(buffer, n);
    std::fclose(f);
  }
  EXPECT_EQ(text.find('\r'), std::string::npos);
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 4);  // 3 steps + final line
  EXPECT_NE(text.find("gen 3/3 (100%)"), std::string::npos) << text;
  {
    std::FILE* f = std::fopen(path.c_str(), "w");
    ProgressOptions options;
    options.stream = f;
    options.force_tty = 1;
    options.tty_interval_s = 0.0;
    Progress progress("gen", 2, options);
    progress.step();
    progress.step();
    progress.finish();
    std::fclose(f);
  }
  std::FILE* f = std::fopen(path.c_str(), "r");
  char buffer[4096];
  const size_t n = std::fread(buffer, 1, sizeof(buffer), f);
  std::fclose(f);
  text.assign(buffer, n);
  EXPECT_EQ(std::count(text.begin(), text.end(), '\r'), 3);
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 1);
}

TEST(Progress, FormatDuration) {
  EXPECT_EQ(format_duration(0), "00:00");
  EXPECT_EQ(format_duration(75), "01:15");
  EXPECT_EQ(format_duration(3723), "1:02:03");
  EXPECT_EQ(format_duration(-1), "--:--");
}

TEST(Runtime, ThreadCountDefaultsToHardwareThreads) {
  EXPECT_EQ(set_num_threads(0), hardware_threads());
  EXPECT_EQ(torch::get_num_threads(), hardware_threads());
  EXPECT_EQ(set_num_threads(1), 1);
  EXPECT_EQ(torch::get_num_threads(), 1);
  EXPECT_THROW(set_num_threads(-1), std::invalid_argument);
  set_num_threads(2);
}

TEST(Runtime, NativeBf16FromCpuinfoFlags) {
  const std::string zen3 =
      "processor\t: 0\nvendor_id\t: AuthenticAMD\nflags\t\t: fpu sse2 avx avx2 fma bmi2\n\n"
      "processor\t: 1\nflags\t\t: fpu sse2 avx avx2 fma bmi2\n";
  const std::string sapphire = "processor\t: 0\nflags\t\t: avx2 avx512f avx512_bf16 avx512_fp16 amx_tile\n";
  const std::string amx_only = "flags\t: avx2 amx_bf16 amx_tile\n";
  EXPECT_FALSE(cpuinfo_has_native_bf16(zen3));
  EXPECT_TRUE(cpuinfo_has_native_bf16(sapphire));
  EXPECT_TRUE(cpuinfo_has_native_bf16(amx_only));
  // Whole flags only: a flag that merely contains the name, or the name outside a flags line.
  EXPECT_FALSE(cpuinfo_has_native_bf16("flags\t: avx512_bf16x\nmodel name\t: avx512_bf16\n"));
  EXPECT_FALSE(cpuinfo_has_native_bf16(""));
  // This machine: an answer where /proc/cpuinfo has x86 "flags" lines (not on ARM, which lists
  // "Features"), consistent with its text.
  const auto here = cpu_has_native_bf16();
  std::ifstream in("/proc/cpuinfo");
  std::ostringstream text;
  if (in) text << in.rdbuf();
  if (text.str().find("flags") != std::string::npos) {
    ASSERT_TRUE(here.has_value());
    EXPECT_EQ(*here, cpuinfo_has_native_bf16(text.str()));
  } else {
    EXPECT_FALSE(here.has_value());
  }
}

TEST(Runtime, SeedingMakesRandomTensorsRepeat) {
  seed_everything(123);
  auto a = torch::rand({5});
  seed_everything(123);
  auto b = torch::rand({5});
  EXPECT_TRUE(torch::equal(a, b));
}

}  // namespace
}  // namespace fd::core
