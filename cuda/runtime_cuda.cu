// CUDA runtime wrappers behind Buffer and Context (see include/fgn/detail/runtime.hpp).
#include <cuda_runtime.h>

#include <string>

#include "cuda_check.cuh"
#include "fgn/detail/runtime.hpp"

namespace fgn::detail::cuda {

bool device_available() noexcept {
  int n = 0;
  const cudaError_t e = cudaGetDeviceCount(&n);
  if (e != cudaSuccess) {
    cudaGetLastError();  // clear the sticky "no device / no driver" state
    return false;
  }
  return n > 0;
}

std::string device_description() {
  int dev = 0;
  FGN_CUDA_CHECK(cudaGetDevice(&dev));
  cudaDeviceProp p{};
  FGN_CUDA_CHECK(cudaGetDeviceProperties(&p, dev));
  int driver = 0;
  cudaDriverGetVersion(&driver);
  return concat(p.name, ", ", p.totalGlobalMem / (1024 * 1024), " MiB, sm_", p.major, p.minor, ", ",
                p.multiProcessorCount, " SMs, driver CUDA ", driver / 1000, ".", (driver % 1000) / 10);
}

void* device_allocate(std::size_t bytes) {
  void* p = nullptr;
  const cudaError_t e = cudaMalloc(&p, bytes);
  if (e != cudaSuccess) {
    cudaGetLastError();
    std::size_t free_b = 0, total_b = 0;
    cudaMemGetInfo(&free_b, &total_b);
    throw DeviceError(concat("GPU memory allocation of ", bytes / (1024.0 * 1024.0), " MiB failed (",
                             cudaGetErrorString(e), "); free ", free_b / (1024.0 * 1024.0), " of ",
                             total_b / (1024.0 * 1024.0), " MiB"));
  }
  return p;
}

void device_free(void* ptr) noexcept { cudaFree(ptr); }

void* host_pinned_allocate(std::size_t bytes) {
  void* p = nullptr;
  FGN_CUDA_CHECK(cudaMallocHost(&p, bytes));
  return p;
}

void host_pinned_free(void* ptr) noexcept { cudaFreeHost(ptr); }

void copy_bytes(void* dst, const void* src, std::size_t bytes, StreamHandle stream) {
  if (stream) {
    FGN_CUDA_CHECK(cudaMemcpyAsync(dst, src, bytes, cudaMemcpyDefault, to_stream(stream)));
  } else {
    FGN_CUDA_CHECK(cudaMemcpy(dst, src, bytes, cudaMemcpyDefault));
  }
}

void fill_bytes(void* dst, int value, std::size_t bytes, StreamHandle stream) {
  if (stream) {
    FGN_CUDA_CHECK(cudaMemsetAsync(dst, value, bytes, to_stream(stream)));
  } else {
    FGN_CUDA_CHECK(cudaMemset(dst, value, bytes));
  }
}

StreamHandle stream_create() {
  if (!device_available()) throw Error("no usable CUDA GPU: cannot create a CUDA context");
  cudaStream_t s = nullptr;
  // A blocking stream: plain (stream-less) copies on the legacy default stream wait for its work.
  FGN_CUDA_CHECK(cudaStreamCreate(&s));
  return s;
}

void stream_destroy(StreamHandle s) noexcept { cudaStreamDestroy(to_stream(s)); }

void stream_synchronize(StreamHandle s) { FGN_CUDA_CHECK(cudaStreamSynchronize(to_stream(s))); }

void memory_info(std::size_t& free_bytes, std::size_t& total_bytes) {
  FGN_CUDA_CHECK(cudaMemGetInfo(&free_bytes, &total_bytes));
}

namespace {
// FP32 units per SM: 64 on Volta, Turing and the A100 (cc 7.x, 8.0), 128 on the other Ampere,
// Ada, Hopper and Blackwell parts (cc 8.6, 8.7, 8.9, 9.0, 10.x, 12.x).
int fp32_lanes_per_sm(int major, int minor) {
  if (major < 8) return 64;
  if (major == 8 && minor == 0) return 64;
  return 128;
}
}  // namespace

DevicePeak device_peak() {
  int dev = 0;
  FGN_CUDA_CHECK(cudaGetDevice(&dev));
  cudaDeviceProp p{};
  FGN_CUDA_CHECK(cudaGetDeviceProperties(&p, dev));
  // Clocks through the attributes: cudaDeviceProp's clock fields are deprecated (gone in CUDA 13).
  int clock_khz = 0, memory_clock_khz = 0, bus_bits = 0, sms = 0;
  FGN_CUDA_CHECK(cudaDeviceGetAttribute(&clock_khz, cudaDevAttrClockRate, dev));
  FGN_CUDA_CHECK(cudaDeviceGetAttribute(&memory_clock_khz, cudaDevAttrMemoryClockRate, dev));
  FGN_CUDA_CHECK(cudaDeviceGetAttribute(&bus_bits, cudaDevAttrGlobalMemoryBusWidth, dev));
  FGN_CUDA_CHECK(cudaDeviceGetAttribute(&sms, cudaDevAttrMultiProcessorCount, dev));
  DevicePeak d;
  d.name = p.name;
  d.cc_major = p.major;
  d.cc_minor = p.minor;
  d.sm_count = sms;
  d.fp32_lanes_per_sm = fp32_lanes_per_sm(p.major, p.minor);
  d.clock_mhz = clock_khz / 1000.0;
  d.memory_clock_mhz = memory_clock_khz / 1000.0;
  d.memory_bus_bits = bus_bits;
  d.fp32_gflops = static_cast<double>(sms) * d.fp32_lanes_per_sm * 2.0 * (clock_khz * 1e3) / 1e9;
  d.memory_gbs = 2.0 * (memory_clock_khz * 1e3) * (bus_bits / 8.0) / 1e9;
  return d;
}

}  // namespace fgn::detail::cuda

namespace fgn::detail::cuda {

void* event_create() {
  cudaEvent_t e = nullptr;
  FGN_CUDA_CHECK(cudaEventCreate(&e));
  return e;
}

void event_destroy(void* e) noexcept { cudaEventDestroy(static_cast<cudaEvent_t>(e)); }

void event_record(void* e, StreamHandle s) { FGN_CUDA_CHECK(cudaEventRecord(static_cast<cudaEvent_t>(e), to_stream(s))); }

float event_elapsed_ms(void* start, void* end) {
  FGN_CUDA_CHECK(cudaEventSynchronize(static_cast<cudaEvent_t>(end)));
  float ms = 0.f;
  FGN_CUDA_CHECK(cudaEventElapsedTime(&ms, static_cast<cudaEvent_t>(start), static_cast<cudaEvent_t>(end)));
  return ms;
}

}  // namespace fgn::detail::cuda

namespace fgn::detail::cuda {

void graph_capture_begin(StreamHandle s) {
  FGN_CUDA_CHECK(cudaStreamBeginCapture(to_stream(s), cudaStreamCaptureModeRelaxed));
}

void* graph_capture_end(StreamHandle s) {
  cudaGraph_t graph = nullptr;
  FGN_CUDA_CHECK(cudaStreamEndCapture(to_stream(s), &graph));
  cudaGraphExec_t exec = nullptr;
  const cudaError_t e = cudaGraphInstantiate(&exec, graph, 0);
  cudaGraphDestroy(graph);
  FGN_CUDA_CHECK(e);
  return exec;
}

void graph_launch(void* exec, StreamHandle s) {
  FGN_CUDA_CHECK(cudaGraphLaunch(static_cast<cudaGraphExec_t>(exec), to_stream(s)));
}

void graph_destroy(void* exec) noexcept { cudaGraphExecDestroy(static_cast<cudaGraphExec_t>(exec)); }

}  // namespace fgn::detail::cuda
