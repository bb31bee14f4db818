#include "fusiondepth/core/signals.h"

#include <csignal>

#include <atomic>
#include <mutex>

namespace fd::core {

namespace {

std::atomic<int> g_signal{0};
std::mutex g_mutex;
int g_depth = 0;
struct sigaction g_old_int, g_old_term;

extern "C" void on_stop_signal(int signal) {
  g_signal.store(signal);
  // SA_RESETHAND has restored the default action: a second signal terminates the process.
}

}  // namespace

StopGuard::StopGuard() {
  std::lock_guard<std::mutex> lock(g_mutex);
  if (g_depth++ > 0) return;
  g_signal.store(0);
  struct sigaction action {};
  action.sa_handler = on_stop_signal;
  sigemptyset(&action.sa_mask);
  action.sa_flags = SA_RESETHAND | SA_RESTART;
  sigaction(SIGINT, &action, &g_old_int);
  sigaction(SIGTERM, &action, &g_old_term);
  // A signal ignored by whoever started us (SIGINT of a background job, nohup) stays ignored.
  if (g_old_int.sa_handler == SIG_IGN) sigaction(SIGINT, &g_old_int, nullptr);
  if (g_old_term.sa_handler == SIG_IGN) sigaction(SIGTERM, &g_old_term, nullptr);
}

StopGuard::~StopGuard() {
  std::lock_guard<std::mutex> lock(g_mutex);
  if (--g_depth > 0) return;
  sigaction(SIGINT, &g_old_int, nullptr);
  sigaction(SIGTERM, &g_old_term, nullptr);
}

int stop_signal() { return g_signal.load(); }

std::string signal_name(int signal) {
  if (signal == SIGINT) return "SIGINT";
  if (signal == SIGTERM) return "SIGTERM";
  return "signal " + std::to_string(signal);
}

}  // namespace fd::core
