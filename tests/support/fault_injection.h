// Fault injection for the crash tests, in test programs only: with
// FUSIONDEPTH_FAULT_KILL_IN_CHECKPOINT=N in the environment, the Nth checkpoint write of the
// process writes half of its bytes to PATH.tmp.fault and then dies with SIGKILL, as a machine
// losing power mid-write would.
#pragma once

namespace fd::testing_support {

// Installs the checkpoint write hook when the variable is set; otherwise does nothing.
void install_fault_injection_from_environment();

}  // namespace fd::testing_support
