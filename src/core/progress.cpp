#include "fusiondepth/core/progress.h"

#include <unistd.h>

#include <cmath>
#include <utility>

namespace fd::core {

std::string format_duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "--:--";
  const auto total = static_cast<int64_t>(std::llround(seconds));
  const int64_t h = total / 3600, m = (total / 60) % 60, s = total % 60;
  char buffer[32];
  if (h > 0) {
    std::snprintf(buffer, sizeof(buffer), "%lld:%02lld:%02lld", static_cast<long long>(h),
                  static_cast<long long>(m), static_cast<long long>(s));
  } else {
    std::snprintf(buffer, sizeof(buffer), "%02lld:%02lld", static_cast<long long>(m),
                  static_cast<long long>(s));
  }
  return buffer;
}

Progress::Progress(std::string label, int64_t total, ProgressOptions options)
    : label_(std::move(label)), total_(total), options_(std::move(options)) {
  tty_ = options_.force_tty >= 0 ? options_.force_tty == 1
                                 : (options_.stream != nullptr && isatty(fileno(options_.stream)));
  start_ = std::chrono::steady_clock::now();
  last_print_ = start_;
}

Progress::~Progress() {
  if (!finished_) finish();
}

double Progress::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

double Progress::rate() const {
  const double t = elapsed_s();
  return t > 0 ? static_cast<double>(count_) / t : 0.0;
}

std::string Progress::line(const std::string& extra) const {
  const double r = rate();
  char buffer[256];
  if (total_ > 0) {
    const double eta = r > 0 ? static_cast<double>(total_ - count_) / r : NAN;
    std::snprintf(buffer, sizeof(buffer), "%s %lld/%lld (%.0f%%) %.2f %s/s elapsed %s ETA %s",
                  label_.c_str(), static_cast<long long>(count_), static_cast<long long>(total_),
                  100.0 * static_cast<double>(count_) / static_cast<double>(total_), r,
                  options_.unit.c_str(), format_duration(elapsed_s()).c_str(),
                  format_duration(eta).c_str());
  } else {
    std::snprintf(buffer, sizeof(buffer), "%s %lld %.2f %s/s elapsed %s", label_.c_str(),
                  static_cast<long long>(count_), r, options_.unit.c_str(),
                  format_duration(elapsed_s()).c_str());
  }
  std::string out = buffer;
  if (!extra.empty()) out += "  " + extra;
  return out;
}

void Progress::print(bool final_line, const std::string& extra) {
  if (options_.stream == nullptr) return;
  const std::string text = line(extra);
  if (tty_) {
    std::fprintf(options_.stream, "\r\033[K%s%s", text.c_str(), final_line ? "\n" : "");
  } else {
    std::fprintf(options_.stream, "%s\n", text.c_str());
  }
  std::fflush(options_.stream);
  last_print_ = std::chrono::steady_clock::now();
}

void Progress::step(int64_t n, const std::string& extra) {
  count_ += n;
  const double since =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - last_print_).count();
  const double interval = tty_ ? options_.tty_interval_s : options_.plain_interval_s;
  if (since >= interval) print(false, extra);
}

void Progress::finish(const std::string& extra) {
  if (finished_) return;
  finished_ = true;
  print(true, extra);
}

}  // namespace fd::core
