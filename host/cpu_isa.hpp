// The vector instruction sets the CPU backend's inner loops are compiled for (the nn kernels, the
// neighbour walk), the widest one the CPU supports chosen at run time. Every loop computes the same
// numbers with each of them, to the last bit; tests cap the choice to compare them.
#pragma once

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define FGN_CPU_X86 1
// Functions compiled for one instruction set (with their always-inline callees).
#define FGN_TARGET_AVX2 __attribute__((target("avx2")))
#define FGN_TARGET_AVX512 __attribute__((target("avx512f")))
#else
#define FGN_CPU_X86 0
#endif

namespace fgn::detail::cpu {

// `generic` is the 16-byte vectors every x86-64 (SSE2) and AArch64 (NEON) CPU has.
enum class Isa { generic, avx2, avx512 };
const char* to_string(Isa isa);
// The widest instruction set this CPU (and its operating system) supports.
Isa best_isa();
// The instruction set the loops use: best_isa() unless capped.
Isa isa_in_use();
// Caps the loops at `isa` (at most best_isa()); returns the one now in use.
Isa cap_isa(Isa isa);

}  // namespace fgn::detail::cpu
