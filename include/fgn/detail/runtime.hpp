// Raw memory and stream functions behind Buffer and Context. Implemented for the host in
// host/memory.cpp and for the device in cuda/runtime_cuda.cu (or host/cuda_stub.cpp when the build
// has no CUDA, where every device function throws fgn::Error).
#pragma once

#include <cstddef>
#include <string>

#include "fgn/backend.hpp"

namespace fgn::detail {

// Opaque stream handle: a cudaStream_t on the CUDA backend, nullptr on the CPU backend.
using StreamHandle = void*;

void* allocate(std::size_t bytes, MemorySpace space);
void deallocate(void* ptr, MemorySpace space) noexcept;

// Bytes held through allocate() in one memory space now, and the most held at once since the last
// reset_allocation_peak (for the memory estimates of fgn/memory_estimate.hpp and their tests).
struct AllocationStats {
  std::size_t current = 0, peak = 0;
};
AllocationStats allocation_stats(MemorySpace space);
void reset_allocation_peak(MemorySpace space);
// The most bytes held in one space at once since this object was made, above what was held then (it
// resets the space's peak): what the buffers made meanwhile needed, whatever an allocator's pool
// keeps back from earlier ones. In the device space a run on the CPU backend holds nothing: 0.
class AllocationPeak {
 public:
  explicit AllocationPeak(MemorySpace space) : space_(space), base_(allocation_stats(space).current) {
    reset_allocation_peak(space);
  }
  std::size_t bytes() const { return allocation_stats(space_).peak - base_; }
  double mib() const { return static_cast<double>(bytes()) / (1024.0 * 1024.0); }

 private:
  MemorySpace space_;
  std::size_t base_;
};
// Copies bytes between any two spaces. With a stream, the copy is enqueued on it (asynchronous where
// the runtime allows); without one (nullptr), the call returns when the copy is done.
void copy_bytes(void* dst, MemorySpace dst_space, const void* src, MemorySpace src_space, std::size_t bytes,
                StreamHandle stream = nullptr);
void fill_bytes(void* dst, MemorySpace space, int value, std::size_t bytes, StreamHandle stream = nullptr);

namespace cuda {
bool device_available() noexcept;
std::string device_description();
void* device_allocate(std::size_t bytes);
void device_free(void* ptr) noexcept;
void* host_pinned_allocate(std::size_t bytes);
void host_pinned_free(void* ptr) noexcept;
void copy_bytes(void* dst, const void* src, std::size_t bytes, StreamHandle stream);  // cudaMemcpyDefault
void fill_bytes(void* dst, int value, std::size_t bytes, StreamHandle stream);
StreamHandle stream_create();
void stream_destroy(StreamHandle s) noexcept;
void stream_synchronize(StreamHandle s);
// Free and total device memory in bytes.
void memory_info(std::size_t& free_bytes, std::size_t& total_bytes);

// The current device's arithmetic and memory peaks from its properties (nothing is measured).
struct DevicePeak {
  std::string name;
  int cc_major = 0, cc_minor = 0;  // compute capability
  int sm_count = 0;
  int fp32_lanes_per_sm = 0;       // FP32 units per SM for this compute capability
  double clock_mhz = 0;            // peak SM clock
  double memory_clock_mhz = 0;     // peak memory clock
  int memory_bus_bits = 0;
  double fp32_gflops = 0;          // sm_count × clock × lanes × 2 (a fused multiply-add counts 2 flops)
  double memory_gbs = 0;           // memory clock × 2 (double data rate) × bus width / 8
};
DevicePeak device_peak();
}  // namespace cuda

}  // namespace fgn::detail

namespace fgn::detail {
// Thrown where a CUDA operation is reached in a build without the CUDA backend.
[[noreturn]] void no_cuda_backend();
}  // namespace fgn::detail

// Calls a function of the CUDA backend; in a build without CUDA the call is replaced by an error,
// so dispatching code links in both builds. (A Context for Backend::cuda cannot be created in such a
// build, so this is reached only through a programming error.)
#if defined(FGN_HAVE_CUDA)
#define FGN_CUDA_CALL(...) __VA_ARGS__
#else
#define FGN_CUDA_CALL(...) ::fgn::detail::no_cuda_backend()
#endif

namespace fgn::detail::cuda {
// Events for timing stages on a stream without synchronising it.
void* event_create();
void event_destroy(void* e) noexcept;
void event_record(void* e, StreamHandle s);
// Milliseconds between two recorded events; waits for `end`.
float event_elapsed_ms(void* start, void* end);
}  // namespace fgn::detail::cuda

namespace fgn::detail::cuda {
// Stream capture into an executable CUDA graph (relaxed mode: other threads may use CUDA meanwhile).
void graph_capture_begin(StreamHandle s);
void* graph_capture_end(StreamHandle s);  // returns the instantiated graph
void graph_launch(void* exec, StreamHandle s);
void graph_destroy(void* exec) noexcept;
}  // namespace fgn::detail::cuda
