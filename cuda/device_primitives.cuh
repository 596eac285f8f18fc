// Device-wide primitives from CUB, each wrapped once around CUB's two-phase temporary-storage call.
// Temporary storage comes from the Context's scratch memory; everything is enqueued on its stream.
#pragma once

#include <cub/device/device_radix_sort.cuh>
#include <cub/device/device_reduce.cuh>
#include <cub/device/device_scan.cuh>

#include "cuda_check.cuh"
#include "fgn/context.hpp"

namespace fgn::detail::cuda {

// Number of low bits needed to hold every value below `bound`.
inline int bits_for(std::size_t bound) {
  int bits = 1;
  while (bits < 32 && (std::size_t{1} << bits) < bound) ++bits;
  return bits;
}

// Stable sort of (key, value) pairs by the low `end_bit` bits of the key.
template <class K, class V>
void sort_pairs_async(Context& ctx, const K* keys_in, K* keys_out, const V* values_in, V* values_out, std::size_t n,
                      int end_bit = static_cast<int>(sizeof(K) * 8)) {
  if (n == 0) return;
  cudaStream_t s = to_stream(ctx.stream());
  std::size_t bytes = 0;
  FGN_CUDA_CHECK(cub::DeviceRadixSort::SortPairs(nullptr, bytes, keys_in, keys_out, values_in, values_out, n, 0,
                                                 end_bit, s));
  void* temp = ctx.scratch(bytes);
  FGN_CUDA_CHECK(cub::DeviceRadixSort::SortPairs(temp, bytes, keys_in, keys_out, values_in, values_out, n, 0, end_bit, s));
}

template <class In, class Out>
void exclusive_sum_async(Context& ctx, In in, Out out, std::size_t n) {
  if (n == 0) return;
  cudaStream_t s = to_stream(ctx.stream());
  std::size_t bytes = 0;
  FGN_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(nullptr, bytes, in, out, n, s));
  void* temp = ctx.scratch(bytes);
  FGN_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(temp, bytes, in, out, n, s));
}

template <class In, class Out>
void sum_async(Context& ctx, In in, Out out, std::size_t n) {
  cudaStream_t s = to_stream(ctx.stream());
  std::size_t bytes = 0;
  FGN_CUDA_CHECK(cub::DeviceReduce::Sum(nullptr, bytes, in, out, n, s));
  void* temp = ctx.scratch(bytes);
  FGN_CUDA_CHECK(cub::DeviceReduce::Sum(temp, bytes, in, out, n, s));
}

}  // namespace fgn::detail::cuda
