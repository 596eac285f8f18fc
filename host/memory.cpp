// Host side of the raw memory functions; device requests go to the CUDA runtime wrappers.
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <new>
#include <unordered_map>

#include "fgn/detail/runtime.hpp"
#include "fgn/error.hpp"

namespace fgn::detail {

void no_cuda_backend() {
  throw Error("this build of fgn has no CUDA backend (configure with FGN_ENABLE_CUDA=ON on a machine with nvcc)");
}

namespace {
constexpr std::size_t host_alignment = 64;  // a cache line; also enough for any vector load

// Sizes of the live allocations of both spaces, for allocation_stats.
struct Ledger {
  std::mutex mutex;
  std::unordered_map<void*, std::size_t> sizes;
  AllocationStats stats[2];
};
Ledger& ledger() {
  static Ledger* l = new Ledger;  // never destroyed: buffers may be freed during static destruction
  return *l;
}
int slot(MemorySpace s) { return s == MemorySpace::device ? 1 : 0; }

void record_allocation(void* p, std::size_t bytes, MemorySpace space) {
  Ledger& l = ledger();
  const std::lock_guard<std::mutex> lock(l.mutex);
  l.sizes[p] = bytes;
  AllocationStats& s = l.stats[slot(space)];
  s.current += bytes;
  if (s.current > s.peak) s.peak = s.current;
}

void record_free(void* p, MemorySpace space) noexcept {
  Ledger& l = ledger();
  const std::lock_guard<std::mutex> lock(l.mutex);
  const auto it = l.sizes.find(p);
  if (it == l.sizes.end()) return;
  l.stats[slot(space)].current -= it->second;
  l.sizes.erase(it);
}
}  // namespace

void* allocate(std::size_t bytes, MemorySpace space) {
  if (bytes == 0) return nullptr;
  void* p = nullptr;
  if (space == MemorySpace::device) {
    p = cuda::device_allocate(bytes);
  } else {
    const std::size_t rounded = (bytes + host_alignment - 1) / host_alignment * host_alignment;
    p = std::aligned_alloc(host_alignment, rounded);
    if (!p) throw Error(concat("out of host memory allocating ", bytes, " bytes"));
  }
  record_allocation(p, bytes, space);
  return p;
}

void deallocate(void* ptr, MemorySpace space) noexcept {
  if (!ptr) return;
  record_free(ptr, space);
  if (space == MemorySpace::device) {
    cuda::device_free(ptr);
  } else {
    std::free(ptr);
  }
}

AllocationStats allocation_stats(MemorySpace space) {
  Ledger& l = ledger();
  const std::lock_guard<std::mutex> lock(l.mutex);
  return l.stats[slot(space)];
}

void reset_allocation_peak(MemorySpace space) {
  Ledger& l = ledger();
  const std::lock_guard<std::mutex> lock(l.mutex);
  l.stats[slot(space)].peak = l.stats[slot(space)].current;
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
