// The RISC-V driver of scripts/riscv_check.sh: three integer training steps of every
// method (test/quant/step_digests.h), printed as "DIGEST <method> <hex>" lines, the
// lines IntTrainer.DigestsAtTheLevelInUse prints on x86 at each level.
#include <cstdio>

#include "test/quant/step_digests.h"

int main() {
  for (const auto& [mode, digest] : nanotune::quant::testing::StepDigests()) {
    std::printf("DIGEST %s %016llx\n", mode.c_str(), static_cast<unsigned long long>(digest));
  }
  return 0;
}
