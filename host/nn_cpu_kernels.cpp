// Vector kernels of the CPU graph-network operations (nn_cpu_kernels.hpp).
//
// Each kernel is a template over the vector width V (lanes of T) and is instantiated once per
// instruction set inside a function compiled for that set (the target attribute); the templates
// are always inlined into it, so their vector code is generated for that set. Vectors are GCC/Clang
// vector extensions, loaded and stored with memcpy (no alignment assumed).
#include "nn_cpu_kernels.hpp"

#include <algorithm>
#include <cstring>

#include "cpu_isa.hpp"

#define FGN_KERNEL inline __attribute__((always_inline))

namespace fgn::nn::cpu {

namespace {

template <class T, int V>
struct VecOf {
  typedef T type __attribute__((vector_size(V * sizeof(T))));
};
template <class T, int V>
using Vec = typename VecOf<T, V>::type;

// Lanes of T in the widest vector (64 bytes): the packed stride is a multiple of it.
template <class T>
constexpr std::uint32_t widest_lanes = 64 / sizeof(T);

// Lanes of T in a vector of 16, 32 or 64 bytes (generic, AVX2, AVX-512).
template <class T, int Bytes>
constexpr int lanes = Bytes / static_cast<int>(sizeof(T));

// ----- dense layer -------------------------------------------------------------------------------
// A tile is R rows by NV vectors of outputs, its accumulators held in registers; each step of the
// inner loop loads NV weight vectors and broadcasts one input of each row.

// Rows of a tile and the most output vectors per tile: R NV accumulators, NV weight vectors and a
// product or two must fit the vector registers (16 below AVX-512, 32 with it), and the R row
// pointers the general-purpose ones.
template <int Regs>
constexpr int tile_rows = Regs == 32 ? 8 : 4;
template <int Regs>
constexpr std::uint32_t tile_vectors = Regs == 32 ? 3 : 2;

// Outputs [o0, o0 + NV V) of rows [r, min(r + R, r1)) (the last vector may reach past the outputs;
// rows past r1 repeat row r1 − 1 and are not stored).
template <class T, int V, int NV, int R>
FGN_KERNEL void dense_tile(const DenseArgs<T>& p, std::int64_t r, std::int64_t r1, std::uint32_t o0) {
  using Vt = Vec<T, V>;
  const PackedWeights<T>& pw = *p.w;
  const std::size_t stride = pw.stride;
  const int rows = static_cast<int>(std::min<std::int64_t>(R, r1 - r));
  Vt acc[R][NV];
  for (int i = 0; i < R; ++i)
    for (int j = 0; j < NV; ++j) acc[i][j] = Vt{};
  const T* wk = pw.p.data() + o0;
  const T* in[R];
  for (int i = 0; i < R; ++i) in[i] = p.a + static_cast<std::size_t>(r + std::min(i, rows - 1)) * p.lda;
  for (std::uint32_t k = 0; k < p.ca; ++k, wk += stride) {
    Vt wv[NV];
    for (int j = 0; j < NV; ++j) std::memcpy(&wv[j], wk + j * V, sizeof(Vt));
    for (int i = 0; i < R; ++i) {
      const T s = in[i][k];
      for (int j = 0; j < NV; ++j) acc[i][j] += s * wv[j];
    }
  }
  if (p.cb > 0) {  // the second input (no row pointers into a null b)
    for (int i = 0; i < R; ++i) in[i] = p.b + static_cast<std::size_t>(r + std::min(i, rows - 1)) * p.ldb;
    for (std::uint32_t k = 0; k < p.cb; ++k, wk += stride) {
      Vt wv[NV];
      for (int j = 0; j < NV; ++j) std::memcpy(&wv[j], wk + j * V, sizeof(Vt));
      for (int i = 0; i < R; ++i) {
        const T s = in[i][k];
        for (int j = 0; j < NV; ++j) acc[i][j] += s * wv[j];
      }
    }
  }
  const std::uint32_t out = pw.outputs;
  for (int j = 0; j < NV; ++j) {
    const std::uint32_t o = o0 + static_cast<std::uint32_t>(j) * V;
    const std::uint32_t width = std::min<std::uint32_t>(V, out - o);
    Vt bias{};
    if (p.bias) {
      T lanes_b[V] = {};
      std::copy(p.bias + o, p.bias + o + width, lanes_b);
      std::memcpy(&bias, lanes_b, sizeof(Vt));
    }
    for (int i = 0; i < rows; ++i) {
      Vt y = acc[i][j];
      if (p.bias) y = y + bias;
      if (p.relu) y = y > T(0) ? y : Vt{};
      const std::size_t row = static_cast<std::size_t>(r + i);
      T* yo = p.y + row * p.ldy + o;
      const T* ro = p.residual ? p.residual + row * p.ldr + o : nullptr;
      if (width == V) {
        if (ro) {
          Vt rv;
          std::memcpy(&rv, ro, sizeof(Vt));
          y = rv + y;
        }
        std::memcpy(yo, &y, sizeof(Vt));
      } else {
        T lanes_y[V];
        std::memcpy(lanes_y, &y, sizeof(Vt));
        for (std::uint32_t l = 0; l < width; ++l) yo[l] = ro ? ro[l] + lanes_y[l] : lanes_y[l];
      }
    }
  }
}

// Rows [r0, r1) in tiles of R rows; the outputs in blocks of at most tile_vectors vectors, as even
// as possible, each block over all the rows of a group of tiles whose inputs stay in cache.
template <class T, int V, int Regs>
FGN_KERNEL void dense_isa(const DenseArgs<T>& p, std::int64_t r0, std::int64_t r1) {
  constexpr int R = tile_rows<Regs>;
  constexpr std::int64_t group = 64;
  const std::uint32_t vectors = (p.w->outputs + V - 1) / V;
  const std::uint32_t blocks = (vectors + tile_vectors<Regs> - 1) / tile_vectors<Regs>;
  const std::uint32_t per_block = (vectors + blocks - 1) / blocks;
  for (std::int64_t g = r0; g < r1; g += group) {
    const std::int64_t ge = std::min(r1, g + group);
    for (std::uint32_t j = 0; j < vectors; j += per_block) {
      const std::uint32_t nv = std::min(vectors - j, per_block), o0 = j * V;
      for (std::int64_t r = g; r < ge; r += R) {
        if constexpr (tile_vectors<Regs> >= 3) {
          if (nv == 3) {
            dense_tile<T, V, 3, R>(p, r, ge, o0);
            continue;
          }
        }
        if (nv == 2) {
          dense_tile<T, V, 2, R>(p, r, ge, o0);
        } else {
          dense_tile<T, V, 1, R>(p, r, ge, o0);
        }
      }
    }
  }
}

// ----- sums over edges ---------------------------------------------------------------------------

// Columns [c0, c0 + NV V) of row i: acc = Σ_e (w[e] ·) x[row(e)], then out = acc (/ ws).
// Weighted: row(e) = src[e]; unweighted: row(e) = e.
template <class T, int V, int NV, bool Weighted>
FGN_KERNEL void edge_sum_chunk(const std::uint32_t* src, const T* w, std::uint32_t begin, std::uint32_t end,
                               const T* x, std::uint32_t c, std::uint32_t c0, T ws, T* out) {
  using Vt = Vec<T, V>;
  Vt acc[NV];
  for (int j = 0; j < NV; ++j) acc[j] = Vt{};
  for (std::uint32_t e = begin; e < end; ++e) {
    const T* xs = x + static_cast<std::size_t>(Weighted ? src[e] : e) * c + c0;
    for (int j = 0; j < NV; ++j) {
      Vt xv;
      std::memcpy(&xv, xs + j * V, sizeof(Vt));
      if constexpr (Weighted) {
        acc[j] += w[e] * xv;
      } else {
        acc[j] += xv;
      }
    }
  }
  for (int j = 0; j < NV; ++j) {
    if constexpr (Weighted) acc[j] /= ws;
    std::memcpy(out + c0 + j * V, &acc[j], sizeof(Vt));
  }
}

// All columns of row i: chunks of NVmax vectors, then single vectors, then the last lanes one by one.
template <class T, int V, int NVmax, bool Weighted>
FGN_KERNEL void edge_sum_row(const std::uint32_t* src, const T* w, std::uint32_t begin, std::uint32_t end,
                             const T* x, std::uint32_t c, T ws, T* out) {
  std::uint32_t c0 = 0;
  for (; c0 + NVmax * V <= c; c0 += NVmax * V)
    edge_sum_chunk<T, V, NVmax, Weighted>(src, w, begin, end, x, c, c0, ws, out);
  for (; c0 + V <= c; c0 += V) edge_sum_chunk<T, V, 1, Weighted>(src, w, begin, end, x, c, c0, ws, out);
  if (c0 == c) return;
  for (std::uint32_t k = c0; k < c; ++k) out[k] = T(0);
  for (std::uint32_t e = begin; e < end; ++e) {
    const T* xs = x + static_cast<std::size_t>(Weighted ? src[e] : e) * c;
    for (std::uint32_t k = c0; k < c; ++k) {
      if constexpr (Weighted) {
        out[k] += w[e] * xs[k];
      } else {
        out[k] += xs[k];
      }
    }
  }
  if constexpr (Weighted)
    for (std::uint32_t k = c0; k < c; ++k) out[k] /= ws;
}

template <class T, int V, int NVmax>
FGN_KERNEL void weighted_mean_isa(const std::uint32_t* offsets, const std::uint32_t* src, const T* w, const T* x,
                                  std::uint32_t c, T* m, std::size_t ldm, T* wsum, std::int64_t r0, std::int64_t r1) {
  for (std::int64_t i = r0; i < r1; ++i) {
    const std::uint32_t begin = offsets[i], end = offsets[i + 1];
    T ws = 0;
    for (std::uint32_t e = begin; e < end; ++e) ws += w[e];
    if (wsum) wsum[i] = ws;
    if (!m) continue;
    T* mi = m + static_cast<std::size_t>(i) * ldm;
    if (ws == T(0)) {
      std::fill(mi, mi + c, T(0));
      continue;
    }
    edge_sum_row<T, V, NVmax, true>(src, w, begin, end, x, c, ws, mi);
  }
}

template <class T, int V, int NVmax>
FGN_KERNEL void segment_sum_isa(const std::uint32_t* offsets, const T* x, std::uint32_t c, T* y, std::int64_t r0,
                                std::int64_t r1) {
  for (std::int64_t i = r0; i < r1; ++i)
    edge_sum_row<T, V, NVmax, false>(nullptr, nullptr, offsets[i], offsets[i + 1], x, c, T(0),
                                     y + static_cast<std::size_t>(i) * c);
}

// ----- one entry point per instruction set ---------------------------------------------------------

// Generic: 16-byte vectors, 16 registers.
template <class T>
void dense_generic(const DenseArgs<T>& p, std::int64_t r0, std::int64_t r1) {
  dense_isa<T, lanes<T, 16>, 16>(p, r0, r1);
}
template <class T>
void weighted_mean_generic(const std::uint32_t* offsets, const std::uint32_t* src, const T* w, const T* x,
                           std::uint32_t c, T* m, std::size_t ldm, T* wsum, std::int64_t r0, std::int64_t r1) {
  weighted_mean_isa<T, lanes<T, 16>, 8>(offsets, src, w, x, c, m, ldm, wsum, r0, r1);
}
template <class T>
void segment_sum_generic(const std::uint32_t* offsets, const T* x, std::uint32_t c, T* y, std::int64_t r0,
                         std::int64_t r1) {
  segment_sum_isa<T, lanes<T, 16>, 8>(offsets, x, c, y, r0, r1);
}

#if FGN_CPU_X86
template <class T>
FGN_TARGET_AVX2 void dense_avx2(const DenseArgs<T>& p, std::int64_t r0, std::int64_t r1) {
  dense_isa<T, lanes<T, 32>, 16>(p, r0, r1);
}
template <class T>
FGN_TARGET_AVX512 void dense_avx512(const DenseArgs<T>& p, std::int64_t r0, std::int64_t r1) {
  dense_isa<T, lanes<T, 64>, 32>(p, r0, r1);
}
template <class T>
FGN_TARGET_AVX2 void weighted_mean_avx2(const std::uint32_t* offsets, const std::uint32_t* src, const T* w,
                                        const T* x, std::uint32_t c, T* m, std::size_t ldm, T* wsum, std::int64_t r0,
                                        std::int64_t r1) {
  weighted_mean_isa<T, lanes<T, 32>, 8>(offsets, src, w, x, c, m, ldm, wsum, r0, r1);
}
template <class T>
FGN_TARGET_AVX512 void weighted_mean_avx512(const std::uint32_t* offsets, const std::uint32_t* src, const T* w,
                                            const T* x, std::uint32_t c, T* m, std::size_t ldm, T* wsum,
                                            std::int64_t r0, std::int64_t r1) {
  weighted_mean_isa<T, lanes<T, 64>, 4>(offsets, src, w, x, c, m, ldm, wsum, r0, r1);
}
template <class T>
FGN_TARGET_AVX2 void segment_sum_avx2(const std::uint32_t* offsets, const T* x, std::uint32_t c, T* y,
                                      std::int64_t r0, std::int64_t r1) {
  segment_sum_isa<T, lanes<T, 32>, 8>(offsets, x, c, y, r0, r1);
}
template <class T>
FGN_TARGET_AVX512 void segment_sum_avx512(const std::uint32_t* offsets, const T* x, std::uint32_t c, T* y,
                                          std::int64_t r0, std::int64_t r1) {
  segment_sum_isa<T, lanes<T, 64>, 4>(offsets, x, c, y, r0, r1);
}
#endif

}  // namespace

template <class T>
void PackedWeights<T>::pack(const T* m, std::size_t input_step, std::size_t output_step, std::uint32_t num_inputs,
                            std::uint32_t num_outputs) {
  inputs = num_inputs;
  outputs = num_outputs;
  stride = (num_outputs + widest_lanes<T> - 1) / widest_lanes<T> * widest_lanes<T>;
  p.assign(static_cast<std::size_t>(inputs) * stride, T(0));
  for (std::uint32_t k = 0; k < inputs; ++k)
    for (std::uint32_t o = 0; o < outputs; ++o)
      p[static_cast<std::size_t>(k) * stride + o] = m[k * input_step + o * output_step];
}

template <class T>
void dense_rows(const DenseArgs<T>& args, std::int64_t r0, std::int64_t r1) {
  if (r0 >= r1 || args.w->outputs == 0) return;
  switch (fgn::detail::cpu::isa_in_use()) {
#if FGN_CPU_X86
    case fgn::detail::cpu::Isa::avx512: dense_avx512(args, r0, r1); return;
    case fgn::detail::cpu::Isa::avx2: dense_avx2(args, r0, r1); return;
#endif
    default: dense_generic(args, r0, r1); return;
  }
}

template <class T>
void weighted_mean_rows(const std::uint32_t* offsets, const std::uint32_t* src, const T* w, const T* x, std::uint32_t c,
                        T* m, std::size_t ldm, T* wsum, std::int64_t r0, std::int64_t r1) {
  switch (fgn::detail::cpu::isa_in_use()) {
#if FGN_CPU_X86
    case fgn::detail::cpu::Isa::avx512: weighted_mean_avx512(offsets, src, w, x, c, m, ldm, wsum, r0, r1); return;
    case fgn::detail::cpu::Isa::avx2: weighted_mean_avx2(offsets, src, w, x, c, m, ldm, wsum, r0, r1); return;
#endif
    default: weighted_mean_generic(offsets, src, w, x, c, m, ldm, wsum, r0, r1); return;
  }
}

template <class T>
void segment_sum_rows(const std::uint32_t* offsets, const T* x, std::uint32_t c, T* y, std::int64_t r0,
                      std::int64_t r1) {
  switch (fgn::detail::cpu::isa_in_use()) {
#if FGN_CPU_X86
    case fgn::detail::cpu::Isa::avx512: segment_sum_avx512(offsets, x, c, y, r0, r1); return;
    case fgn::detail::cpu::Isa::avx2: segment_sum_avx2(offsets, x, c, y, r0, r1); return;
#endif
    default: segment_sum_generic(offsets, x, c, y, r0, r1); return;
  }
}

#define FGN_NN_CPU_INSTANTIATE(T)                                                                                    \
  template struct PackedWeights<T>;                                                                                  \
  template void dense_rows<T>(const DenseArgs<T>&, std::int64_t, std::int64_t);                                      \
  template void weighted_mean_rows<T>(const std::uint32_t*, const std::uint32_t*, const T*, const T*, std::uint32_t, \
                                      T*, std::size_t, T*, std::int64_t, std::int64_t);                             \
  template void segment_sum_rows<T>(const std::uint32_t*, const T*, std::uint32_t, T*, std::int64_t, std::int64_t);

FGN_NN_CPU_INSTANTIATE(float)
FGN_NN_CPU_INSTANTIATE(double)

#undef FGN_NN_CPU_INSTANTIATE

}  // namespace fgn::nn::cpu
