// Graceful stop on SIGINT/SIGTERM for long runs. While a StopGuard lives, the first SIGINT or
// SIGTERM only sets a flag that the training loop polls between steps (it then finishes the step,
// writes a checkpoint and throws Interrupted); a second one gets the default action (the process
// dies at once, the last complete checkpoint stays valid).
#pragma once

#include <stdexcept>
#include <string>

namespace fd::core {

// Thrown after a graceful stop; main turns it into exit code 128 + signal (130 SIGINT, 143 SIGTERM),
// the shell convention, so schedulers see the run as not finished.
class Interrupted : public std::runtime_error {
 public:
  Interrupted(const std::string& message, int signal) : std::runtime_error(message), signal_(signal) {}
  int signal() const { return signal_; }

 private:
  int signal_;
};

// Installs the handlers for its lifetime and restores the previous ones afterwards. Nests.
class StopGuard {
 public:
  StopGuard();
  ~StopGuard();
  StopGuard(const StopGuard&) = delete;
  StopGuard& operator=(const StopGuard&) = delete;
};

// The signal number received since the outermost StopGuard was installed, or 0.
int stop_signal();

// "SIGINT", "SIGTERM" or "signal N".
std::string signal_name(int signal);

}  // namespace fd::core
