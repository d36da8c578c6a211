#include "core/nn/internal/kernel_table.h"

#include <atomic>
#include <cassert>

namespace nanotune::nn {
namespace {

const KernelTable& TableOf(Isa isa) {
  switch (isa) {
    case Isa::kAvx512: return Avx512KernelTable();
    case Isa::kAvx2: return Avx2KernelTable();
    case Isa::kPortable: break;
  }
  return PortableKernelTable();
}

std::atomic<const KernelTable*>& Active() {
  static std::atomic<const KernelTable*> active{&TableOf(ActiveIsa())};
  return active;
}

}  // namespace

const KernelTable& Kernels() { return *Active().load(std::memory_order_relaxed); }

const KernelTable* KernelsFor(Isa isa) {
  if (static_cast<int>(isa) > static_cast<int>(DetectedIsa())) return nullptr;
  return &TableOf(isa);
}

void SetKernelsForTesting(Isa isa) {
  const KernelTable* table = KernelsFor(isa);
  assert(table != nullptr && "this CPU cannot run that level");
  Active().store(table, std::memory_order_relaxed);
}

}  // namespace nanotune::nn
