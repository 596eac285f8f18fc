// Device runtime functions of a build without CUDA: every call explains that there is no CUDA backend.
#include <string>

#include "fgn/detail/runtime.hpp"
#include "fgn/error.hpp"

namespace fgn::detail::cuda {

namespace {
[[noreturn]] void no_cuda() { no_cuda_backend(); }
}  // namespace

bool device_available() noexcept { return false; }
std::string device_description() { return "no CUDA backend in this build"; }
void* device_allocate(std::size_t) { no_cuda(); }
void device_free(void*) noexcept {}
void* host_pinned_allocate(std::size_t) { no_cuda(); }
void host_pinned_free(void*) noexcept {}
void copy_bytes(void*, const void*, std::size_t, StreamHandle) { no_cuda(); }
void fill_bytes(void*, int, std::size_t, StreamHandle) { no_cuda(); }
StreamHandle stream_create() { no_cuda(); }
void stream_destroy(StreamHandle) noexcept {}
void stream_synchronize(StreamHandle) { no_cuda(); }
void memory_info(std::size_t&, std::size_t&) { no_cuda(); }
DevicePeak device_peak() { no_cuda(); }
void* event_create() { no_cuda(); }
void event_destroy(void*) noexcept {}
void event_record(void*, StreamHandle) { no_cuda(); }
float event_elapsed_ms(void*, void*) { no_cuda(); }
void graph_capture_begin(StreamHandle) { no_cuda(); }
void* graph_capture_end(StreamHandle) { no_cuda(); }
void graph_launch(void*, StreamHandle) { no_cuda(); }
void graph_destroy(void*) noexcept {}

}  // namespace fgn::detail::cuda
