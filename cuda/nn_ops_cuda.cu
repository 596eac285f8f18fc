// CUDA kernels of the graph-network operations (fgn/nn/ops.hpp; host/nn_ops.cpp checks the shapes and
// dispatches here). No floating-point atomics anywhere: every output element has one writer, and sums
// over rows go through per-block partials added in block order, so a rerun is bit-identical.
//
//  - Dense layers, linear_kernel: y = [x0 | x1] Wᵀ (+ bias) as a tiled product. A block owns BM rows ×
//    BN output columns; the input width is walked in chunks of 32 columns: the chunk of the block's x rows
//    (coalesced: a row's chunk is contiguous, and for inputs up to 32 wide the whole tile is one range)
//    and the matching weight slice are staged in shared memory, and each thread accumulates TM rows × TN
//    outputs in registers. The results go back through shared memory so that rows are stored
//    contiguously. Wider outputs take more column tiles (grid.y). Reading W transposed, the same kernel
//    gives dx = dy W (and splits it into da, db for the two-input layer).
//  - Weight gradients, weight_grad_kernel + weight_grad_reduce_kernel: dW += dyᵀ [x0 | x1 | 1], where the
//    column of ones gives the bias gradient. A block sums a fixed chunk of rows for one BO × BI tile of
//    dW into a scratch partial, in a fixed order; the second kernel adds the partials in chunk order and
//    then adds the total to dW and db.
//  - Graph operations, row_lists_kernel: a group of G lanes (4 to 32, by the width) per output row walks
//    the row's edge list in order, the lanes spread over the columns (coalesced), accumulating in
//    registers. Backward passes walk the transpose, so each source row has one writer.
//  - mse_loss: per-block partial sums in double, one block adds them in block order, then dy.
#include <cub/block/block_reduce.cuh>

#include <algorithm>
#include <type_traits>

// MatrixView<T> converts to MatrixView<const T>; for T = const float that is a conversion to its own
// type, which nvcc reports (warning 554) although it is harmless and never used.
#pragma nv_diag_suppress 554

#include "cuda_check.cuh"
#include "fgn/detail/nn_ops_cuda.hpp"

namespace fgn::detail::cuda {

namespace {

using nn::GraphView;
using nn::MatrixView;

constexpr unsigned threads = 256;

inline std::uint32_t ceil_div(std::uint32_t a, std::uint32_t b) { return (a + b - 1) / b; }

// ----- dense layers: y = [x0 | x1] Wᵀ + bias --------------------------------------------------------

constexpr unsigned chunk_k = 32;  // input columns staged per step

struct LinearArgs {
  const float* x0 = nullptr;  // inputs [x0 | x1], row strides c0 and c1 (x1 may have no columns)
  const float* x1 = nullptr;
  std::uint32_t c0 = 0, c1 = 0;
  const float* w = nullptr;  // W(j, k) = w[j * w_out_stride + k * w_in_stride], j output, k input column
  std::uint32_t w_out_stride = 0, w_in_stride = 0;
  const float* bias = nullptr;  // per output column, or null
  bool relu = false;            // y = max(·, 0) as it is stored
  const float* residual = nullptr;  // then + residual (y0's layout; only with y0 alone), or null
  float* y0 = nullptr;          // outputs [y0 | y1], row strides n0 and n1; a null output is skipped
  float* y1 = nullptr;
  std::uint32_t n0 = 0, n1 = 0;
  std::uint32_t tiles0 = 0;  // column tiles of y0; grid.y = tiles0 + the tiles of y1
  std::uint32_t rows = 0;
};

template <unsigned BM, unsigned BN, unsigned TM, unsigned TN>
__global__ void __launch_bounds__(threads) linear_kernel(LinearArgs p) {
  constexpr unsigned RT = BM / TM, CT = BN / TN;  // threads along rows and along output columns
  static_assert(RT * CT == threads, "one thread per TM x TN sub-tile");
  // +1 padding: the strided accesses below then fall into distinct banks.
  __shared__ float xs[chunk_k][BM + 1];
  __shared__ float ws[chunk_k][BN + 1];
  __shared__ float ys[BM][BN + 1];

  const unsigned t = threadIdx.x, tr = t % RT, tc = t / RT;
  const bool second = blockIdx.y >= p.tiles0;
  float* const y = second ? p.y1 : p.y0;
  const std::uint32_t width = second ? p.n1 : p.n0;
  const std::uint32_t col0 = (second ? blockIdx.y - p.tiles0 : blockIdx.y) * BN;
  const std::uint32_t wcol0 = (second ? p.n0 : 0u) + col0;  // output column of W for col0
  const std::uint32_t bn = min(BN, width - col0);
  const std::uint32_t row0 = blockIdx.x * BM;
  const std::uint32_t bm = min(BM, p.rows - row0);

  float acc[TM][TN];
#pragma unroll
  for (unsigned i = 0; i < TM; ++i)
#pragma unroll
    for (unsigned j = 0; j < TN; ++j) acc[i][j] = 0.f;

  const auto step = [&](unsigned k) {
    float xv[TM], wv[TN];
#pragma unroll
    for (unsigned i = 0; i < TM; ++i) xv[i] = xs[k][tr + i * RT];
#pragma unroll
    for (unsigned j = 0; j < TN; ++j) wv[j] = ws[k][tc + j * CT];
#pragma unroll
    for (unsigned i = 0; i < TM; ++i)
#pragma unroll
      for (unsigned j = 0; j < TN; ++j) acc[i][j] = fmaf(xv[i], wv[j], acc[i][j]);
  };

  for (unsigned part = 0; part < 2; ++part) {
    const float* const x = part ? p.x1 : p.x0;
    const std::uint32_t cx = part ? p.c1 : p.c0, kbase = part ? p.c0 : 0u;
    for (std::uint32_t k0 = 0; k0 < cx; k0 += chunk_k) {
      const unsigned kw = min(chunk_k, cx - k0);
      // Consecutive threads read consecutive columns of a row: coalesced.
      for (unsigned i = t; i < BM * kw; i += threads) {
        const unsigned r = i / kw, k = i - r * kw;
        xs[k][r] = r < bm ? x[static_cast<std::size_t>(row0 + r) * cx + k0 + k] : 0.f;
      }
      // The weight slice, read along whichever index is contiguous in memory.
      for (unsigned i = t; i < BN * kw; i += threads) {
        unsigned c, k;
        if (p.w_in_stride == 1) {
          c = i / kw;
          k = i - c * kw;
        } else {
          k = i / BN;
          c = i - k * BN;
        }
        ws[k][c] = c < bn ? p.w[static_cast<std::size_t>(wcol0 + c) * p.w_out_stride +
                                static_cast<std::size_t>(kbase + k0 + k) * p.w_in_stride]
                          : 0.f;
      }
      __syncthreads();
      if (kw == chunk_k) {
#pragma unroll
        for (unsigned k = 0; k < chunk_k; ++k) step(k);
      } else {
#pragma unroll 4
        for (unsigned k = 0; k < kw; ++k) step(k);
      }
      __syncthreads();
    }
  }

#pragma unroll
  for (unsigned i = 0; i < TM; ++i)
#pragma unroll
    for (unsigned j = 0; j < TN; ++j) {
      const unsigned c = tc + j * CT;
      const float v = p.bias && c < bn ? acc[i][j] + p.bias[wcol0 + c] : acc[i][j];
      ys[tr + i * RT][c] = p.relu && !(v > 0.f) ? 0.f : v;  // ReLU as relu_forward writes it
    }
  __syncthreads();
  for (unsigned i = t; i < bm * bn; i += threads) {
    const unsigned r = i / bn, c = i - r * bn;
    const std::size_t at = static_cast<std::size_t>(row0 + r) * width + col0 + c;
    y[at] = p.residual ? ys[r][c] + p.residual[at] : ys[r][c];  // the residual as add writes it
  }
}

template <unsigned BM, unsigned BN, unsigned TM, unsigned TN>
void launch_linear(cudaStream_t s, LinearArgs p) {
  p.tiles0 = p.y0 ? ceil_div(p.n0, BN) : 0u;
  const std::uint32_t tiles1 = p.y1 ? ceil_div(p.n1, BN) : 0u;
  if (p.rows == 0 || p.tiles0 + tiles1 == 0) return;
  FGN_EXPECTS(p.tiles0 + tiles1 <= 65535u, "nn: dense layer output too wide (", p.n0 + p.n1, " columns)");
  const dim3 grid(ceil_div(p.rows, BM), p.tiles0 + tiles1);
  linear_kernel<BM, BN, TM, TN><<<grid, threads, 0, s>>>(p);
  FGN_CUDA_CHECK_LAUNCH(s);
}

// Tile shapes by output width, so that narrow layers (3 outputs, say) do not compute 64 columns.
void run_linear(cudaStream_t s, const LinearArgs& p) {
  const std::uint32_t width = std::max(p.y0 ? p.n0 : 0u, p.y1 ? p.n1 : 0u);
  if (width <= 4) {
    launch_linear<256, 4, 1, 4>(s, p);
  } else if (width <= 16) {
    launch_linear<128, 16, 4, 2>(s, p);
  } else if (width <= 32) {
    launch_linear<128, 32, 4, 4>(s, p);
  } else {
    launch_linear<64, 64, 4, 4>(s, p);
  }
}

// ----- dense layers: dW += dyᵀ [x0 | x1 | 1] -------------------------------------------------------

constexpr unsigned chunk_r = 32;      // rows staged per step
constexpr unsigned flush_steps = 32;  // steps (1024 rows) summed in registers before joining the total

struct WeightGradArgs {
  const float* x0 = nullptr;  // [x0 | x1], row strides c0 and c1 (both 0 when dW is skipped)
  const float* x1 = nullptr;
  std::uint32_t c0 = 0, c1 = 0;
  std::uint32_t cols = 0;  // c0 + c1, plus one column of ones when the bias gradient is wanted
  const float* dy = nullptr;
  std::uint32_t out = 0;
  std::uint32_t rows = 0, chunk_rows = 0;
  float* partial = nullptr;  // [chunk][out][cols]
};

template <unsigned BO, unsigned BI, unsigned TO, unsigned TI>
__global__ void __launch_bounds__(threads) weight_grad_kernel(WeightGradArgs p) {
  constexpr unsigned KT = BI / TI, OT = BO / TO;  // threads along input columns and along outputs
  static_assert(KT * OT == threads, "one thread per TO x TI sub-tile");
  __shared__ float ds[chunk_r][BO + 1];
  __shared__ float xs[chunk_r][BI + 1];

  const unsigned t = threadIdx.x, tk = t % KT, to = t / KT;
  const std::uint32_t o0 = blockIdx.y * BO, k0 = blockIdx.z * BI;
  const std::size_t begin = static_cast<std::size_t>(blockIdx.x) * p.chunk_rows;
  const std::size_t end = std::min<std::size_t>(p.rows, begin + p.chunk_rows);

  // Two-level sum: `acc` over at most 1024 rows, then into `total`, so the rounding error grows with
  // the square root of the chunk length only mildly even for chunks of many thousand rows.
  float acc[TO][TI], total[TO][TI];
#pragma unroll
  for (unsigned i = 0; i < TO; ++i)
#pragma unroll
    for (unsigned j = 0; j < TI; ++j) acc[i][j] = total[i][j] = 0.f;

  unsigned steps = 0;
  for (std::size_t r0 = begin; r0 < end; r0 += chunk_r) {
    const auto rr = static_cast<unsigned>(std::min<std::size_t>(chunk_r, end - r0));
    for (unsigned i = t; i < chunk_r * BO; i += threads) {
      const unsigned r = i / BO, o = i % BO;
      ds[r][o] = r < rr && o0 + o < p.out ? p.dy[(r0 + r) * p.out + o0 + o] : 0.f;
    }
    for (unsigned i = t; i < chunk_r * BI; i += threads) {
      const unsigned r = i / BI, k = i % BI;
      const std::uint32_t kk = k0 + k;
      float v = 0.f;
      if (r < rr) {
        const std::size_t row = r0 + r;
        if (kk < p.c0) {
          v = p.x0[row * p.c0 + kk];
        } else if (kk < p.c0 + p.c1) {
          v = p.x1[row * p.c1 + (kk - p.c0)];
        } else if (kk < p.cols) {
          v = 1.f;
        }
      }
      xs[r][k] = v;
    }
    __syncthreads();
#pragma unroll 8
    for (unsigned r = 0; r < chunk_r; ++r) {
      float dv[TO], xv[TI];
#pragma unroll
      for (unsigned i = 0; i < TO; ++i) dv[i] = ds[r][to + i * OT];
#pragma unroll
      for (unsigned j = 0; j < TI; ++j) xv[j] = xs[r][tk + j * KT];
#pragma unroll
      for (unsigned i = 0; i < TO; ++i)
#pragma unroll
        for (unsigned j = 0; j < TI; ++j) acc[i][j] = fmaf(dv[i], xv[j], acc[i][j]);
    }
    __syncthreads();
    if (++steps == flush_steps) {
      steps = 0;
#pragma unroll
      for (unsigned i = 0; i < TO; ++i)
#pragma unroll
        for (unsigned j = 0; j < TI; ++j) {
          total[i][j] += acc[i][j];
          acc[i][j] = 0.f;
        }
    }
  }
#pragma unroll
  for (unsigned i = 0; i < TO; ++i)
#pragma unroll
    for (unsigned j = 0; j < TI; ++j) {
      const std::uint32_t o = o0 + to + i * OT, k = k0 + tk + j * KT;
      if (o < p.out && k < p.cols)
        p.partial[(static_cast<std::size_t>(blockIdx.x) * p.out + o) * p.cols + k] = total[i][j] + acc[i][j];
    }
}

struct WeightGradReduceArgs {
  const float* partial = nullptr;
  std::uint32_t chunks = 0, out = 0, cols = 0;
  std::uint32_t grad_cols = 0;  // columns of `cols` that belong to dW (the rest is the bias)
  std::uint32_t ldw = 0;        // row stride of dW
  float* dw = nullptr;
  float* db = nullptr;
};

// One element of dW (or db) per group of G lanes: lane l adds chunks l, l + G, ... in order, then the
// lanes are combined in a fixed tree. G = 1 for many elements (coalesced), 32 for few (more loads in flight).
template <unsigned G>
__global__ void __launch_bounds__(threads) weight_grad_reduce_kernel(WeightGradReduceArgs a) {
  const std::size_t total = static_cast<std::size_t>(a.out) * a.cols;
  const std::size_t j = (static_cast<std::size_t>(blockIdx.x) * threads + threadIdx.x) / G;
  const unsigned lane = threadIdx.x % G;
  float s = 0.f;
  if (j < total)
    for (std::uint32_t c = lane; c < a.chunks; c += G) s += a.partial[c * total + j];
  if constexpr (G > 1) {
#pragma unroll
    for (unsigned off = G / 2; off > 0; off >>= 1) s += __shfl_down_sync(0xffffffffu, s, off, G);
  }
  if (lane != 0 || j >= total) return;
  const auto o = static_cast<std::uint32_t>(j / a.cols), k = static_cast<std::uint32_t>(j % a.cols);
  if (k < a.grad_cols) {
    a.dw[static_cast<std::size_t>(o) * a.ldw + k] += s;
  } else {
    a.db[o] += s;
  }
}

template <unsigned BO, unsigned BI, unsigned TO, unsigned TI>
void launch_weight_grad(cudaStream_t s, const WeightGradArgs& p, std::uint32_t chunks) {
  const dim3 grid(chunks, ceil_div(p.out, BO), ceil_div(p.cols, BI));
  FGN_EXPECTS(grid.y <= 65535u && grid.z <= 65535u, "nn: dense layer too wide for the weight gradient (", p.out,
              " x ", p.cols, ")");
  weight_grad_kernel<BO, BI, TO, TI><<<grid, threads, 0, s>>>(p);
  FGN_CUDA_CHECK_LAUNCH(s);
}

// Scratch for the partials: at most this many floats (32 MiB), and at most 512 chunks.
constexpr std::size_t partial_budget = std::size_t{8} << 20;
constexpr std::size_t max_chunks = 512;
constexpr std::size_t min_chunk_rows = 256;

void weight_grad(Context& ctx, WeightGradArgs p, float* dw, std::uint32_t ldw, float* db) {
  cudaStream_t s = to_stream(ctx.stream());
  // The partition depends on the shapes only, never on the device, so results are reproducible.
  const std::size_t per_chunk = static_cast<std::size_t>(p.out) * p.cols;
  const std::size_t chunk_limit = std::clamp<std::size_t>(partial_budget / per_chunk, 1, max_chunks);
  std::size_t rows_per_chunk = std::max(min_chunk_rows, (std::size_t{p.rows} + chunk_limit - 1) / chunk_limit);
  rows_per_chunk = (rows_per_chunk + chunk_r - 1) / chunk_r * chunk_r;
  const auto chunks = static_cast<std::uint32_t>((p.rows + rows_per_chunk - 1) / rows_per_chunk);
  p.chunk_rows = static_cast<std::uint32_t>(rows_per_chunk);
  p.partial = static_cast<float*>(ctx.scratch(chunks * per_chunk * sizeof(float)));

  const bool narrow_out = p.out <= 16, narrow_in = p.cols <= 16;
  if (narrow_out && narrow_in) {
    launch_weight_grad<16, 16, 1, 1>(s, p, chunks);
  } else if (narrow_out) {
    launch_weight_grad<16, 64, 1, 4>(s, p, chunks);
  } else if (narrow_in) {
    launch_weight_grad<64, 16, 4, 1>(s, p, chunks);
  } else {
    launch_weight_grad<64, 64, 4, 4>(s, p, chunks);
  }

  WeightGradReduceArgs r;
  r.partial = p.partial;
  r.chunks = chunks;
  r.out = p.out;
  r.cols = p.cols;
  r.grad_cols = p.c0 + p.c1;
  r.ldw = ldw;
  r.dw = dw;
  r.db = db;
  if (per_chunk >= 8192) {
    weight_grad_reduce_kernel<1><<<grid_size(per_chunk, threads), threads, 0, s>>>(r);
  } else {
    weight_grad_reduce_kernel<32><<<grid_size(per_chunk * 32, threads), threads, 0, s>>>(r);
  }
  FGN_CUDA_CHECK_LAUNCH(s);
}

// ----- elementwise -----------------------------------------------------------------------------------

template <class Op>
__global__ void __launch_bounds__(threads) elementwise_kernel(std::size_t n, Op op) {
  const std::size_t stride = static_cast<std::size_t>(gridDim.x) * threads;
  for (std::size_t i = static_cast<std::size_t>(blockIdx.x) * threads + threadIdx.x; i < n; i += stride) op(i);
}

template <class Op>
void launch_elementwise(Context& ctx, std::size_t n, const Op& op) {
  if (n == 0) return;
  cudaStream_t s = to_stream(ctx.stream());
  elementwise_kernel<<<std::min(grid_size(n, threads), 4096u), threads, 0, s>>>(n, op);
  FGN_CUDA_CHECK_LAUNCH(s);
}

struct ReluForward {
  const float* x;
  float* y;
  __device__ void operator()(std::size_t i) const {
    const float v = x[i];
    y[i] = v > 0.f ? v : 0.f;
  }
};

struct ReluBackward {
  const float* y;
  const float* dy;
  float* dx;
  __device__ void operator()(std::size_t i) const { dx[i] = y[i] > 0.f ? dy[i] : 0.f; }
};

struct Add {
  const float* a;
  const float* b;
  float* y;
  __device__ void operator()(std::size_t i) const { y[i] = a[i] + b[i]; }
};

struct AddInplace {
  float* y;
  const float* x;
  __device__ void operator()(std::size_t i) const { y[i] += x[i]; }
};

// Round-to-nearest intrinsics keep the compiler from fusing multiply-adds, so the update rounds exactly
// as the CPU loop does (host code is compiled with -ffp-contract=off).
struct AdamStep {
  float* p;
  const float* g;
  float* m;
  float* v;
  float lr, beta1, beta2, c1, c2, eps, bias1, bias2;
  __device__ void operator()(std::size_t i) const {
    const float gi = g[i];
    const float mi = __fadd_rn(__fmul_rn(beta1, m[i]), __fmul_rn(c1, gi));
    const float vi = __fadd_rn(__fmul_rn(beta2, v[i]), __fmul_rn(c2, __fmul_rn(gi, gi)));
    m[i] = mi;
    v[i] = vi;
    const float step = __fdiv_rn(__fmul_rn(lr, __fdiv_rn(mi, bias1)), __fadd_rn(__fsqrt_rn(__fdiv_rn(vi, bias2)), eps));
    p[i] = __fsub_rn(p[i], step);
  }
};

// ----- graph operations ------------------------------------------------------------------------------

// Lanes per row by width: each lane holds per_lane columns per pass, so up to 4·G columns take one
// pass over the row's edges.
constexpr unsigned per_lane = 4;

template <class F>
void with_group_width(std::uint32_t cols, F&& f) {
  if (cols <= 4 * per_lane) {
    f(std::integral_constant<unsigned, 4>{});
  } else if (cols <= 8 * per_lane) {
    f(std::integral_constant<unsigned, 8>{});
  } else if (cols <= 16 * per_lane) {
    f(std::integral_constant<unsigned, 16>{});
  } else {
    f(std::integral_constant<unsigned, 32>{});
  }
}

enum class ListOp {
  mean_forward,   // m_i = Σ w_e x[src_e] / Σ w_e over the in-edges (eq. 7), and wsum_i = Σ w_e
  mean_backward,  // dx_j += Σ over the out-edges of (w_e / wsum[dst_e]) dm[dst_e]
  sum_backward,   // dx_j += Σ over the out-edges of dy[e]
  segment_sum,    // y_i = Σ over the in-edges of x[e] (or of w_e x[e])
};

struct ListArgs {
  std::uint32_t rows = 0, cols = 0;
  const std::uint32_t* offsets = nullptr;  // rows + 1: each row's range of list positions
  const std::uint32_t* edges = nullptr;    // edge at a list position (t_edges), or null: the position itself
  const std::uint32_t* index = nullptr;    // row of `in` an edge reads (src or dst), or null: the edge itself
  const float* w = nullptr;
  const float* wsum = nullptr;
  const float* in = nullptr;
  float* out = nullptr;
  float* out_wsum = nullptr;
};

template <ListOp Op, unsigned G>
__global__ void __launch_bounds__(threads) row_lists_kernel(ListArgs a) {
  const auto row = static_cast<std::uint32_t>((static_cast<std::size_t>(blockIdx.x) * threads + threadIdx.x) / G);
  const unsigned lane = threadIdx.x % G;
  if (row >= a.rows) return;
  const std::uint32_t begin = a.offsets[row], end = a.offsets[row + 1];
  float ws = 0.f;
  if constexpr (Op == ListOp::mean_forward) {
    for (std::uint32_t e = begin; e < end; ++e) ws += a.w[e];
    if (a.out_wsum && lane == 0) a.out_wsum[row] = ws;
    if (!a.out) return;
  }
  for (std::uint32_t c0 = 0; c0 < a.cols; c0 += G * per_lane) {
    float acc[per_lane];
#pragma unroll
    for (unsigned j = 0; j < per_lane; ++j) acc[j] = 0.f;
    for (std::uint32_t k = begin; k < end; ++k) {
      const std::uint32_t e = a.edges ? a.edges[k] : k;
      std::uint32_t from = e;
      float coef = 1.f;
      if constexpr (Op == ListOp::mean_forward) {
        from = a.index[e];
        coef = a.w[e];
      } else if constexpr (Op == ListOp::mean_backward) {
        from = a.index[e];
        const float s = a.wsum[from];
        if (s == 0.f) continue;  // the forward wrote the constant 0 there: no gradient
        coef = a.w[e] / s;
      } else if constexpr (Op == ListOp::segment_sum) {
        if (a.w) coef = a.w[e];
      }
      const float* src = a.in + static_cast<std::size_t>(from) * a.cols;
#pragma unroll
      for (unsigned j = 0; j < per_lane; ++j) {
        const std::uint32_t c = c0 + lane + j * G;
        if (c < a.cols) {
          if constexpr (Op == ListOp::mean_forward || Op == ListOp::mean_backward) {
            acc[j] = fmaf(coef, src[c], acc[j]);
          } else if constexpr (Op == ListOp::segment_sum) {
            acc[j] = __fadd_rn(acc[j], __fmul_rn(coef, src[c]));  // as the CPU: each rounded, no fused multiply-add
          } else {
            acc[j] += src[c];
          }
        }
      }
    }
    float* dst = a.out + static_cast<std::size_t>(row) * a.cols;
#pragma unroll
    for (unsigned j = 0; j < per_lane; ++j) {
      const std::uint32_t c = c0 + lane + j * G;
      if (c >= a.cols) continue;
      if constexpr (Op == ListOp::mean_forward) {
        dst[c] = ws != 0.f ? acc[j] / ws : 0.f;
      } else if constexpr (Op == ListOp::segment_sum) {
        dst[c] = acc[j];
      } else {
        dst[c] += acc[j];
      }
    }
  }
}

template <ListOp Op>
void run_row_lists(Context& ctx, const ListArgs& a) {
  if (a.rows == 0) return;
  cudaStream_t s = to_stream(ctx.stream());
  with_group_width(a.cols, [&](auto g) {
    constexpr unsigned G = decltype(g)::value;
    row_lists_kernel<Op, G><<<grid_size(std::size_t{a.rows} * G, threads), threads, 0, s>>>(a);
  });
  FGN_CUDA_CHECK_LAUNCH(s);
}

// out[r] = in[index[r]] (times scale[r] where scale is given) for rows of `cols` columns, G lanes per row.
template <unsigned G>
__global__ void __launch_bounds__(threads) copy_rows_kernel(std::uint32_t rows, std::uint32_t cols,
                                                            const std::uint32_t* __restrict__ index,
                                                            const float* __restrict__ in,
                                                            const float* __restrict__ scale, float* __restrict__ out) {
  const auto row = static_cast<std::uint32_t>((static_cast<std::size_t>(blockIdx.x) * threads + threadIdx.x) / G);
  if (row >= rows) return;
  const float* src = in + static_cast<std::size_t>(index[row]) * cols;
  float* dst = out + static_cast<std::size_t>(row) * cols;
  if (scale) {
    const float f = scale[row];
    for (std::uint32_t c = threadIdx.x % G; c < cols; c += G) dst[c] = src[c] * f;
  } else {
    for (std::uint32_t c = threadIdx.x % G; c < cols; c += G) dst[c] = src[c];
  }
}

void copy_rows(Context& ctx, std::uint32_t rows, std::uint32_t cols, const std::uint32_t* index, const float* in,
               float* out, const float* scale = nullptr) {
  if (rows == 0 || cols == 0) return;
  cudaStream_t s = to_stream(ctx.stream());
  with_group_width(cols, [&](auto g) {
    constexpr unsigned G = decltype(g)::value;
    copy_rows_kernel<G>
        <<<grid_size(std::size_t{rows} * G, threads), threads, 0, s>>>(rows, cols, index, in, scale, out);
  });
  FGN_CUDA_CHECK_LAUNCH(s);
}

// ----- mse loss --------------------------------------------------------------------------------------

constexpr unsigned mse_max_blocks = 1024;

using DoubleReduce = cub::BlockReduce<double, threads>;

// Per block: Σ (y − t)² over the selected rows it visits and their count, each in double. The difference
// is rounded to float first, as on the CPU.
template <unsigned G>
__global__ void __launch_bounds__(threads) mse_partial_kernel(MatrixView<const float> y, MatrixView<const float> t,
                                                              const std::uint8_t* __restrict__ mask,
                                                              double* __restrict__ partial) {
  const unsigned lane = threadIdx.x % G;
  const std::size_t groups = static_cast<std::size_t>(gridDim.x) * (threads / G);
  double sum = 0.0, count = 0.0;
  for (std::size_t r = (static_cast<std::size_t>(blockIdx.x) * threads + threadIdx.x) / G; r < y.rows; r += groups) {
    if (mask && mask[r] == 0) continue;
    if (lane == 0) count += 1.0;
    const std::size_t base = r * y.cols;
    for (std::uint32_t c = lane; c < y.cols; c += G) {
      const double d = y.data[base + c] - t.data[base + c];
      sum += d * d;
    }
  }
  __shared__ typename DoubleReduce::TempStorage temp;
  const double block_sum = DoubleReduce(temp).Sum(sum);
  __syncthreads();
  const double block_count = DoubleReduce(temp).Sum(count);
  if (threadIdx.x == 0) {
    partial[2 * blockIdx.x] = block_sum;
    partial[2 * blockIdx.x + 1] = block_count;
  }
}

// One block: adds the partials in block order; writes the loss and the gradient's scale 2 / (count·cols).
__global__ void __launch_bounds__(threads) mse_final_kernel(const double* __restrict__ partial, unsigned blocks,
                                                            std::uint32_t cols, double* loss, double* scale) {
  double sum = 0.0, count = 0.0;
  for (unsigned b = threadIdx.x; b < blocks; b += threads) {
    sum += partial[2 * b];
    count += partial[2 * b + 1];
  }
  __shared__ typename DoubleReduce::TempStorage temp;
  const double total = DoubleReduce(temp).Sum(sum);
  __syncthreads();
  const double n = DoubleReduce(temp).Sum(count);
  if (threadIdx.x == 0) {
    const double denom = n * cols;
    *scale = denom > 0.0 ? 2.0 / denom : 0.0;
    if (loss) *loss = denom > 0.0 ? total / denom : 0.0;
  }
}

template <unsigned G>
__global__ void __launch_bounds__(threads) mse_grad_kernel(MatrixView<const float> y, MatrixView<const float> t,
                                                           const std::uint8_t* __restrict__ mask,
                                                           const double* __restrict__ scale, MatrixView<float> dy) {
  const auto row = static_cast<std::uint32_t>((static_cast<std::size_t>(blockIdx.x) * threads + threadIdx.x) / G);
  if (row >= y.rows) return;
  const double sc = *scale;
  const bool on = (mask == nullptr || mask[row] != 0) && sc > 0.0;
  const std::size_t base = static_cast<std::size_t>(row) * y.cols;
  for (std::uint32_t c = threadIdx.x % G; c < y.cols; c += G) {
    const float d = y.data[base + c] - t.data[base + c];
    dy.data[base + c] = on ? static_cast<float>(sc * static_cast<double>(d)) : 0.f;
  }
}

}  // namespace

// ----- entry points ------------------------------------------------------------------------------------

void nn_linear_forward(Context& ctx, MatrixView<const float> a, MatrixView<const float> b, MatrixView<const float> w,
                       const float* bias, MatrixView<float> y, bool relu, const float* residual) {
  LinearArgs p;
  p.x0 = a.data;
  p.c0 = a.cols;
  p.x1 = b.data;
  p.c1 = b.cols;
  p.w = w.data;
  p.w_out_stride = w.cols;
  p.w_in_stride = 1;
  p.bias = bias;
  p.relu = relu;
  p.residual = residual;
  p.y0 = y.data;
  p.n0 = y.cols;
  p.rows = y.rows;
  run_linear(to_stream(ctx.stream()), p);
}

void nn_linear_backward(Context& ctx, MatrixView<const float> a, MatrixView<const float> b, MatrixView<const float> w,
                        MatrixView<const float> dy, MatrixView<float> da, MatrixView<float> db, MatrixView<float> dw,
                        float* dbias) {
  const std::uint32_t in = a.cols + b.cols, out = w.rows, rows = dy.rows;
  if (da.data || db.data) {
    // [da | db] = dy W: the forward product with W read transposed, W(j, k) = w[k · in + j].
    LinearArgs p;
    p.x0 = dy.data;
    p.c0 = out;
    p.w = w.data;
    p.w_out_stride = 1;
    p.w_in_stride = in;
    p.y0 = da.data;
    p.n0 = a.cols;
    p.y1 = db.data;
    p.n1 = b.cols;
    p.rows = rows;
    run_linear(to_stream(ctx.stream()), p);
  }
  WeightGradArgs g;
  if (dw.data) {
    g.x0 = a.data;
    g.c0 = a.cols;
    g.x1 = b.data;
    g.c1 = b.cols;
  }
  g.cols = g.c0 + g.c1 + (dbias ? 1u : 0u);
  g.dy = dy.data;
  g.out = out;
  g.rows = rows;
  if (g.cols == 0 || out == 0 || rows == 0) return;
  weight_grad(ctx, g, dw.data, in, dbias);
}

void nn_relu_forward(Context& ctx, const float* x, float* y, std::size_t n) { launch_elementwise(ctx, n, ReluForward{x, y}); }

void nn_relu_backward(Context& ctx, const float* y, const float* dy, float* dx, std::size_t n) {
  launch_elementwise(ctx, n, ReluBackward{y, dy, dx});
}

void nn_add(Context& ctx, const float* a, const float* b, float* y, std::size_t n) {
  launch_elementwise(ctx, n, Add{a, b, y});
}

void nn_add_inplace(Context& ctx, float* y, const float* x, std::size_t n) {
  launch_elementwise(ctx, n, AddInplace{y, x});
}

void nn_weighted_mean_forward(Context& ctx, const GraphView& g, const float* w, MatrixView<const float> x,
                              MatrixView<float> m, float* wsum) {
  ListArgs a;
  a.rows = g.num_dst;
  a.cols = m.data ? x.cols : 0u;
  a.offsets = g.offsets;
  a.index = g.src;
  a.w = w;
  a.in = x.data;
  a.out = m.data;
  a.out_wsum = wsum;
  run_row_lists<ListOp::mean_forward>(ctx, a);
}

void nn_weighted_mean_backward(Context& ctx, const GraphView& g, const float* w, const float* wsum,
                               MatrixView<const float> dm, MatrixView<float> dx) {
  ListArgs a;
  a.rows = g.num_src;
  a.cols = dm.cols;
  a.offsets = g.t_offsets;
  a.edges = g.t_edges;
  a.index = g.dst;
  a.w = w;
  a.wsum = wsum;
  a.in = dm.data;
  a.out = dx.data;
  run_row_lists<ListOp::mean_backward>(ctx, a);
}

void nn_gather_src_forward(Context& ctx, const GraphView& g, MatrixView<const float> x, MatrixView<float> y) {
  copy_rows(ctx, g.num_edges, x.cols, g.src, x.data, y.data);
}

void nn_gather_src_backward(Context& ctx, const GraphView& g, MatrixView<const float> dy, MatrixView<float> dx) {
  ListArgs a;
  a.rows = g.num_src;
  a.cols = dy.cols;
  a.offsets = g.t_offsets;
  a.edges = g.t_edges;
  a.in = dy.data;
  a.out = dx.data;
  run_row_lists<ListOp::sum_backward>(ctx, a);
}

void nn_segment_sum_forward(Context& ctx, const GraphView& g, MatrixView<const float> x, MatrixView<float> y,
                            const float* w) {
  ListArgs a;
  a.rows = g.num_dst;
  a.cols = x.cols;
  a.offsets = g.offsets;
  a.w = w;
  a.in = x.data;
  a.out = y.data;
  run_row_lists<ListOp::segment_sum>(ctx, a);
}

void nn_segment_sum_backward(Context& ctx, const GraphView& g, MatrixView<const float> dy, MatrixView<float> dx,
                             const float* w) {
  copy_rows(ctx, g.num_edges, dy.cols, g.dst, dy.data, dx.data, w);
}

void nn_gcn_edge_weights(Context& ctx, const nn_weights::GcnWeightOp<float>& op, std::uint32_t num_edges) {
  launch_elementwise(ctx, num_edges, op);
}

void nn_normalise_edge_weights(Context& ctx, const nn_weights::NormaliseWeightsOp<float>& op, std::uint32_t num_dst) {
  launch_elementwise(ctx, num_dst, op);
}

void nn_mse_loss(Context& ctx, MatrixView<const float> y, MatrixView<const float> t, const std::uint8_t* mask,
                 MatrixView<float> dy, double* loss) {
  cudaStream_t s = to_stream(ctx.stream());
  with_group_width(y.cols, [&](auto g) {
    constexpr unsigned G = decltype(g)::value;
    const unsigned blocks = std::min(grid_size(std::size_t{y.rows} * G, threads), mse_max_blocks);
    auto* partial = static_cast<double*>(ctx.scratch((2 * std::size_t{blocks} + 1) * sizeof(double)));
    double* scale = partial + 2 * blocks;
    mse_partial_kernel<G><<<blocks, threads, 0, s>>>(y, t, mask, partial);
    FGN_CUDA_CHECK_LAUNCH(s);
    mse_final_kernel<<<1, threads, 0, s>>>(partial, blocks, y.cols, loss, scale);
    FGN_CUDA_CHECK_LAUNCH(s);
    if (dy.data && y.rows > 0) {
      mse_grad_kernel<G><<<grid_size(std::size_t{y.rows} * G, threads), threads, 0, s>>>(y, t, mask, scale, dy);
      FGN_CUDA_CHECK_LAUNCH(s);
    }
  });
}

void nn_adam_step(Context& ctx, float* p, const float* g, float* m, float* v, std::size_t n, float lr, float beta1,
                  float beta2, float eps, float bias1, float bias2) {
  launch_elementwise(ctx, n, AdamStep{p, g, m, v, lr, beta1, beta2, 1.f - beta1, 1.f - beta2, eps, bias1, bias2});
}

}  // namespace fgn::detail::cuda
