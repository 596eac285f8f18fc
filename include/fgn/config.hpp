// Compile-time configuration shared by host and device code.
#pragma once

// FGN_HD marks a function that is compiled for both the CPU and the GPU: each formula of the
// method is written once as such an inline function and called by the CPU loops and the CUDA kernels.
#if defined(__CUDACC__)
#define FGN_HD __host__ __device__
#define FGN_FORCEINLINE __forceinline__
#else
#define FGN_HD
#define FGN_FORCEINLINE inline
#endif

namespace fgn {

inline constexpr const char* version_string = "0.1.0";

}  // namespace fgn
