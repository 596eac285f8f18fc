// Run-time choice of the compute backend.
#pragma once

#include <string>
#include <string_view>

namespace fgn {

enum class Backend { cpu, cuda };

// Where a buffer's memory lives. The CPU backend works on host memory, the CUDA backend on device memory.
enum class MemorySpace { host, device };

inline MemorySpace memory_space(Backend b) { return b == Backend::cuda ? MemorySpace::device : MemorySpace::host; }
const char* to_string(Backend b);

// True when this build contains the CUDA backend.
bool cuda_compiled();
// True when the CUDA backend is compiled in and a usable GPU is present (never throws).
bool cuda_device_available();
// "auto" (GPU when present, else CPU), "cpu" or "cuda". Asking for "cuda" without a usable GPU, or
// an unknown name, throws fgn::Error saying why.
Backend resolve_backend(std::string_view name);
// One line naming the device of a backend: the GPU's name, memory and compute capability, or the CPU
// model and thread count.
std::string device_description(Backend b);

}  // namespace fgn
