// Host side of the raw memory functions; device requests go to the CUDA runtime wrappers.
#include <cstdlib>
#include <cstring>
#include <new>

#include "fgn/detail/runtime.hpp"
#include "fgn/error.hpp"

namespace fgn::detail {

void no_cuda_backend() {
  throw Error("this build of fgn has no CUDA backend (configure with FGN_ENABLE_CUDA=ON on a machine with nvcc)");
}

namespace {
constexpr std::size_t host_alignment = 64;  // a cache line; also enough for any vector load
}

void* allocate(std::size_t bytes, MemorySpace space) {
  if (bytes == 0) return nullptr;
  if (space == MemorySpace::device) return cuda::device_allocate(bytes);
  const std::size_t rounded = (bytes + host_alignment - 1) / host_alignment * host_alignment;
  void* p = std::aligned_alloc(host_alignment, rounded);
  if (!p) throw Error(concat("out of host memory allocating ", bytes, " bytes"));
  return p;
}

void deallocate(void* ptr, MemorySpace space) noexcept {
  if (!ptr) return;
  if (space == MemorySpace::device) {
    cuda::device_free(ptr);
  } else {
    std::free(ptr);
  }
}

void copy_bytes(void* dst, MemorySpace dst_space, const void* src, MemorySpace src_space, std::size_t bytes,
                StreamHandle stream) {
  if (bytes == 0) return;
  if (dst_space == MemorySpace::host && src_space == MemorySpace::host) {
    std::memcpy(dst, src, bytes);
    return;
  }
  cuda::copy_bytes(dst, src, bytes, stream);
}

void fill_bytes(void* dst, MemorySpace space, int value, std::size_t bytes, StreamHandle stream) {
  if (bytes == 0) return;
  if (space == MemorySpace::host) {
    std::memset(dst, value, bytes);
    return;
  }
  cuda::fill_bytes(dst, value, bytes, stream);
}

}  // namespace fgn::detail
