// Device-wide primitives with a CPU twin (CUB on the GPU, loops on the CPU).
#pragma once

#include <cstddef>
#include <cstdint>

#include "fgn/context.hpp"

namespace fgn::detail {

// out[i] = Σ_{k<i} in[k] for i < n; returns Σ in (synchronises).
std::uint32_t exclusive_scan(Context& ctx, const std::uint32_t* in, std::uint32_t* out, std::size_t n);

// Stable sort of (key, value) pairs by key (keys below 2^key_bits); enqueued on the GPU.
void sort_pairs(Context& ctx, const std::uint32_t* keys_in, std::uint32_t* keys_out, const std::uint32_t* values_in,
                std::uint32_t* values_out, std::size_t n, int key_bits);

// first[b] = the first position in the sorted keys whose key is >= b, for b in [0, bins] (so the
// keys equal to b are [first[b], first[b+1])). Enqueued on the GPU.
void bin_starts(Context& ctx, const std::uint32_t* sorted_keys, std::size_t n, std::uint32_t bins,
                std::uint32_t* first);

namespace cuda {
void exclusive_scan_async(Context& ctx, const std::uint32_t* in, std::uint32_t* out, std::size_t n);
void sort_pairs_async(Context& ctx, const std::uint32_t* keys_in, std::uint32_t* keys_out,
                      const std::uint32_t* values_in, std::uint32_t* values_out, std::size_t n, int key_bits);
void bin_starts_async(Context& ctx, const std::uint32_t* sorted_keys, std::size_t n, std::uint32_t bins,
                      std::uint32_t* first);
}

}  // namespace fgn::detail
