#include "fault_injection.h"

#include <csignal>
#include <cstdlib>
#include <fstream>
#include <string>

#include "fusiondepth/train/checkpoint.h"

namespace fd::testing_support {

namespace {

int kill_at_write = 0;

void die_while_writing(const std::string& path, const std::string& bytes) {
  static int writes = 0;
  if (++writes != kill_at_write) return;
  std::ofstream out(path + ".tmp.fault", std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size() / 2));
  out.flush();
  std::raise(SIGKILL);
}

}  // namespace

void install_fault_injection_from_environment() {
  const char* value = std::getenv("FUSIONDEPTH_FAULT_KILL_IN_CHECKPOINT");
  if (value == nullptr) return;
  kill_at_write = std::atoi(value);
  train::test_hooks::set_checkpoint_write_hook(die_while_writing);
}

}  // namespace fd::testing_support
