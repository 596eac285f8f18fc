// Error checking for CUDA calls and kernel launches. Every call and launch in cuda/ goes through these.
#pragma once

#include <cuda_runtime.h>

#include "fgn/error.hpp"

namespace fgn::detail::cuda {

[[noreturn]] inline void throw_cuda_error(cudaError_t e, const char* expr, const char* file, int line) {
  throw DeviceError(concat("CUDA error ", cudaGetErrorName(e), " (", cudaGetErrorString(e), ") in ", expr, " at ", file,
                           ":", line));
}

inline cudaStream_t to_stream(void* s) { return static_cast<cudaStream_t>(s); }

// Number of blocks of `threads` covering n items (at least 1).
inline unsigned grid_size(std::size_t n, unsigned threads) {
  const std::size_t b = (n + threads - 1) / threads;
  return static_cast<unsigned>(b > 0 ? b : 1);
}

}  // namespace fgn::detail::cuda

#define FGN_CUDA_CHECK(expr)                                                              \
  do {                                                                                    \
    const cudaError_t fgn_err_ = (expr);                                                  \
    if (fgn_err_ != cudaSuccess) ::fgn::detail::cuda::throw_cuda_error(fgn_err_, #expr, __FILE__, __LINE__); \
  } while (0)

// After a kernel launch: checks the launch; with FGN_CUDA_DEBUG_SYNC also waits for the kernel so a
// device fault is reported at the launch that caused it.
#if defined(FGN_CUDA_DEBUG_SYNC)
#define FGN_CUDA_CHECK_LAUNCH(stream)             \
  do {                                            \
    FGN_CUDA_CHECK(cudaGetLastError());           \
    FGN_CUDA_CHECK(cudaStreamSynchronize(stream)); \
  } while (0)
#else
#define FGN_CUDA_CHECK_LAUNCH(stream) FGN_CUDA_CHECK(cudaGetLastError())
#endif
