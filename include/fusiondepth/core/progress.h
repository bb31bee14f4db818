// Progress reporting for long loops: on a terminal an updating line with count, rate and ETA;
// otherwise (logs, CI) a plain line at most every `plain_interval_s` seconds.
#pragma once

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <string>

namespace fd::core {

struct ProgressOptions {
  // Seconds between plain lines when the stream is not a terminal.
  double plain_interval_s = 10.0;
  // Seconds between redraws on a terminal.
  double tty_interval_s = 0.2;
  // Unit shown in the rate ("it", "img", "frames").
  std::string unit = "it";
  // Stream to write to (stderr by default).
  std::FILE* stream = stderr;
  // -1: detect with isatty; 0: plain lines; 1: terminal line.
  int force_tty = -1;
};

class Progress {
 public:
  // total = 0 means unknown (no ETA).
  Progress(std::string label, int64_t total, ProgressOptions options = {});
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  // Advances by n and redraws if due. `extra` is appended to the line (e.g. "loss 0.123").
  void step(int64_t n = 1, const std::string& extra = "");
  // Prints the final line (called by the destructor if not called before).
  void finish(const std::string& extra = "");

  int64_t count() const { return count_; }
  double elapsed_s() const;
  double rate() const;  // units per second since start
  // The line that would be printed now (without the carriage return), for tests.
  std::string line(const std::string& extra = "") const;

 private:
  void print(bool final_line, const std::string& extra);

  std::string label_;
  int64_t total_;
  ProgressOptions options_;
  bool tty_;
  bool finished_ = false;
  int64_t count_ = 0;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_print_;
};

// "1:02:03" or "02:03".
std::string format_duration(double seconds);

}  // namespace fd::core
