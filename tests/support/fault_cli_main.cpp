// The fusiondepth program with fault injection (tests/support/fault_injection.h): what the crash
// tests (fault_test.sh) run instead of the shipped binary.
#include "../../apps/commands.h"
#include "fault_injection.h"

int main(int argc, char** argv) {
  fd::testing_support::install_fault_injection_from_environment();
  return fd::apps::run_cli(argc, argv);
}
