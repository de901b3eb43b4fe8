#include "core/kernels/omp_wait.h"

#include <unistd.h>

#include <cstdlib>

namespace pup::kernels {

void prefer_passive_omp_wait(char** argv) {
  if (argv == nullptr || argv[0] == nullptr) return;
  if (std::getenv("OMP_WAIT_POLICY") != nullptr || std::getenv("GOMP_SPINCOUNT") != nullptr) return;
  if (setenv("OMP_WAIT_POLICY", "PASSIVE", 1) != 0) return;
  execv("/proc/self/exe", argv);
  // Still here: exec failed. Keep running; the variable set now only reaches child processes.
}

}  // namespace pup::kernels
