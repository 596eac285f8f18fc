#include "cpu_isa.hpp"

#include <atomic>

namespace fgn::detail::cpu {

namespace {
std::atomic<int> current{-1};  // −1: not chosen yet
}

const char* to_string(Isa isa) {
  switch (isa) {
    case Isa::avx512: return "avx512";
    case Isa::avx2: return "avx2";
    case Isa::generic: break;
  }
  return "generic";
}

Isa best_isa() {
#if FGN_CPU_X86
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx512f")) return Isa::avx512;
  if (__builtin_cpu_supports("avx2")) return Isa::avx2;
#endif
  return Isa::generic;
}

Isa isa_in_use() {
  int v = current.load(std::memory_order_relaxed);
  if (v < 0) {
    v = static_cast<int>(best_isa());
    current.store(v, std::memory_order_relaxed);
  }
  return static_cast<Isa>(v);
}

Isa cap_isa(Isa isa) {
  const Isa best = best_isa();
  const Isa used = static_cast<int>(isa) <= static_cast<int>(best) ? isa : best;
  current.store(static_cast<int>(used), std::memory_order_relaxed);
  return used;
}

}  // namespace fgn::detail::cpu
