// The graph-network operations of fgn/nn/ops.hpp: shape checks, dispatch to the CUDA kernels
// (cuda/nn_ops_cuda.cu, float only) and the CPU implementations (float and double).
//
// The CPU loops follow the GPU kernels' order of summation where that is cheap (dot products over the
// input width in increasing k, sums over edges in increasing edge order, bias added last), so the two
// backends agree to rounding. Reductions over rows (dw, db, the loss) accumulate in double over a fixed
// partition of the rows, so the result does not depend on the number of OpenMP threads.
#include "fgn/nn/ops.hpp"

#include <algorithm>
#include <cmath>
#include <string>
#include <type_traits>
#include <vector>

#include <omp.h>

#include "fgn/detail/nn_ops_cuda.hpp"
#include "fgn/error.hpp"
#include "nn_cpu_kernels.hpp"

namespace fgn::nn {

namespace {

// Below this many scalar operations a loop runs on one thread (thread start-up would dominate).
constexpr std::int64_t parallel_threshold = 1 << 15;

// True when the operation runs on the GPU; a double operation there is the caller's mistake.
template <class T>
bool use_cuda(const Context& ctx, const char* op) {
  if (!ctx.is_cuda()) return false;
  FGN_EXPECTS((std::is_same_v<T, float>), "nn::", op, ": double precision runs on the CPU backend only (got a ",
              to_string(ctx.backend()), " context)");
  return true;
}

template <class U>
std::string shape(MatrixView<U> m) {
  return detail::concat(m.rows, "x", m.cols);
}

// An input must have the given shape and, unless empty, data.
template <class U>
void expect_input(const char* op, const char* name, MatrixView<U> m, std::uint32_t rows, std::uint32_t cols) {
  FGN_EXPECTS(m.rows == rows && m.cols == cols, "nn::", op, ": ", name, " is ", shape(m), ", expected ", rows, "x",
              cols);
  FGN_EXPECTS(m.data != nullptr || m.size() == 0, "nn::", op, ": ", name, " (", shape(m), ") has no data");
}

// An output with data must have the given shape (a null output is skipped, whatever its shape).
template <class U>
void expect_output(const char* op, const char* name, MatrixView<U> m, std::uint32_t rows, std::uint32_t cols) {
  if (m.data == nullptr) return;
  FGN_EXPECTS(m.rows == rows && m.cols == cols, "nn::", op, ": ", name, " is ", shape(m), ", expected ", rows, "x",
              cols);
}

void expect_array(const char* op, const char* name, const void* p, std::size_t n) {
  FGN_EXPECTS(p != nullptr || n == 0, "nn::", op, ": ", name, " is null but must hold ", n, " entries");
}

// The graph arrays an operation reads: the lists over destinations (offsets, src), over sources
// (t_offsets, t_edges) and the destination of each edge.
enum GraphNeeds : unsigned { need_offsets = 1, need_src = 2, need_transpose = 4, need_dst = 8 };

void expect_graph(const char* op, const GraphView& g, unsigned needs) {
  if (needs & need_offsets) expect_array(op, "graph offsets", g.offsets, g.num_dst > 0 ? g.num_dst + 1 : 0);
  if (needs & need_src) expect_array(op, "graph src", g.src, g.num_edges);
  if (needs & need_dst) expect_array(op, "graph dst", g.dst, g.num_edges);
  if (needs & need_transpose) {
    expect_array(op, "graph t_offsets", g.t_offsets, g.num_src > 0 ? g.num_src + 1 : 0);
    expect_array(op, "graph t_edges", g.t_edges, g.num_edges);
  }
}

template <class U>
MatrixView<U> no_columns(std::uint32_t rows) {
  return {nullptr, rows, 0};
}

// ----- CPU implementations ------------------------------------------------------------------------

// Rows [0, n) in blocks over the OpenMP threads (on one thread when `work`, the scalar operations,
// is small): f(begin, end) per block. Static blocks for uniform rows, dynamic ones for rows of
// varying cost (graph rows).
template <class F>
void cpu_row_blocks(std::int64_t n, std::int64_t work, bool dynamic, F f) {
  constexpr std::int64_t block = 256;
  const std::int64_t blocks = (n + block - 1) / block;
  if (dynamic) {
#pragma omp parallel for schedule(dynamic, 1) if (work > parallel_threshold)
    for (std::int64_t k = 0; k < blocks; ++k) f(k * block, std::min(n, (k + 1) * block));
  } else {
#pragma omp parallel for schedule(static) if (work > parallel_threshold)
    for (std::int64_t k = 0; k < blocks; ++k) f(k * block, std::min(n, (k + 1) * block));
  }
}

// y = [a | b] wᵀ + bias (b may have no columns). Per output: Σ over k in increasing order, then + bias
// (nn_cpu_kernels.hpp).
template <class T>
void cpu_linear_forward(MatrixView<const T> a, MatrixView<const T> b, MatrixView<const T> w, const T* bias,
                        MatrixView<T> y) {
  const std::uint32_t ca = a.cols, cb = b.cols, out = w.rows, in = ca + cb;
  const auto n = static_cast<std::int64_t>(y.rows);
  cpu::PackedWeights<T> pw;
  pw.pack(w.data, 1, in, in, out);
  cpu::DenseArgs<T> args;
  args.a = a.data;
  args.lda = ca;
  args.ca = ca;
  args.b = b.data;
  args.ldb = cb;
  args.cb = cb;
  args.w = &pw;
  args.bias = bias;
  args.y = y.data;
  args.ldy = out;
  cpu_row_blocks(n, n * (in + 1) * out, false,
                 [&](std::int64_t r0, std::int64_t r1) { cpu::dense_rows(args, r0, r1); });
}

// The rows [0, n) cut into at most 64 chunks of equal length: a fixed partition for the reductions.
struct RowChunks {
  std::int64_t count = 0, rows = 0;
  explicit RowChunks(std::int64_t n) {
    count = std::min<std::int64_t>(64, (n + 1023) / 1024);
    rows = count > 0 ? (n + count - 1) / count : 0;
  }
};

// da = dy w_a (=), db = dy w_b (=), dw += dyᵀ [a | b], dbias += Σ_rows dy.
template <class T>
void cpu_linear_backward(Context& ctx, MatrixView<const T> a, MatrixView<const T> b, MatrixView<const T> w,
                         MatrixView<const T> dy, MatrixView<T> da, MatrixView<T> db, MatrixView<T> dw, T* dbias) {
  const std::uint32_t ca = a.cols, cb = b.cols, out = w.rows, in = ca + cb;
  const auto n = static_cast<std::int64_t>(dy.rows);
  // da = dy w_a and db = dy w_b: dense layers from dy with the columns of w as their weights.
  for (const bool first : {true, false}) {
    MatrixView<T> d = first ? da : db;
    const std::uint32_t cols = first ? ca : cb;
    if (!d.data || n == 0) continue;
    cpu::PackedWeights<T> pw;
    pw.pack(w.data + (first ? 0 : ca), in, 1, out, cols);
    cpu::DenseArgs<T> args;
    args.a = dy.data;
    args.lda = out;
    args.ca = out;
    args.w = &pw;
    args.y = d.data;
    args.ldy = cols;
    cpu_row_blocks(n, n * in * out, false, [&](std::int64_t r0, std::int64_t r1) { cpu::dense_rows(args, r0, r1); });
  }
  // dw and dbias as one product dyᵀ [a | b | 1]: per chunk of rows a partial out × cols sum in double,
  // then the partials added in chunk order.
  const std::uint32_t cw = dw.data ? in : 0, cols = cw + (dbias ? 1u : 0u);
  if (cols == 0 || out == 0 || n == 0) return;
  const std::size_t per_chunk = static_cast<std::size_t>(out) * cols;
  const RowChunks chunks(n);
  auto* partial = static_cast<double*>(ctx.scratch(static_cast<std::size_t>(chunks.count) * per_chunk * sizeof(double)));
#pragma omp parallel for schedule(static) if (n * cols * out > parallel_threshold)
  for (std::int64_t p = 0; p < chunks.count; ++p) {
    double* part = partial + static_cast<std::size_t>(p) * per_chunk;
    std::fill(part, part + per_chunk, 0.0);
    const std::int64_t end = std::min(n, (p + 1) * chunks.rows);
    for (std::int64_t r = p * chunks.rows; r < end; ++r) {
      const T* dyr = dy.data + static_cast<std::size_t>(r) * out;
      const T* ar = a.data + static_cast<std::size_t>(r) * ca;
      const T* br = b.data + static_cast<std::size_t>(r) * cb;
      for (std::uint32_t o = 0; o < out; ++o) {
        const double d = dyr[o];
        double* po = part + static_cast<std::size_t>(o) * cols;
        if (cw > 0) {
          for (std::uint32_t k = 0; k < ca; ++k) po[k] += d * static_cast<double>(ar[k]);
          for (std::uint32_t k = 0; k < cb; ++k) po[ca + k] += d * static_cast<double>(br[k]);
        }
        if (dbias) po[cw] += d;
      }
    }
  }
  const auto total = static_cast<std::int64_t>(per_chunk);
#pragma omp parallel for schedule(static) if (total * chunks.count > parallel_threshold)
  for (std::int64_t j = 0; j < total; ++j) {
    double s = 0.0;
    for (std::int64_t p = 0; p < chunks.count; ++p) s += partial[static_cast<std::size_t>(p) * per_chunk + j];
    const auto o = static_cast<std::size_t>(j / cols);
    const auto k = static_cast<std::uint32_t>(j % cols);
    if (k < cw) {
      dw.data[o * in + k] += static_cast<T>(s);
    } else {
      dbias[o] += static_cast<T>(s);
    }
  }
}

template <class F>
void cpu_elementwise(std::size_t n, F f) {
  const auto m = static_cast<std::int64_t>(n);
#pragma omp parallel for schedule(static) if (m > parallel_threshold)
  for (std::int64_t i = 0; i < m; ++i) f(static_cast<std::size_t>(i));
}

// y = max(x, 0) (y may be x), the one ReLU of the CPU path.
template <class T>
void cpu_relu(MatrixView<const T> x, MatrixView<T> y) {
  cpu_elementwise(x.size(), [&](std::size_t i) { y.data[i] = x.data[i] > T(0) ? x.data[i] : T(0); });
}
template <class T>
void cpu_relu(MatrixView<T> y) {
  cpu_relu(MatrixView<const T>{y.data, y.rows, y.cols}, y);
}

// What a dense layer does to its output before it is stored: the ReLU, then the residual (or none).
template <class T>
void cpu_epilogue(MatrixView<T> y, bool relu, MatrixView<const T> residual) {
  if (relu) cpu_relu(y);
  if (residual.data) cpu_elementwise(y.size(), [&](std::size_t i) { y.data[i] += residual.data[i]; });
}

// m_i = Σ_e w_e x[src_e] / Σ_e w_e (eq. 7), 0 where Σ_e w_e = 0.
template <class T>
void cpu_weighted_mean_forward(const GraphView& g, const T* w, MatrixView<const T> x, MatrixView<T> m, T* wsum) {
  const std::uint32_t c = x.cols;
  const auto rows = static_cast<std::int64_t>(g.num_dst);
  cpu_row_blocks(rows, (rows + g.num_edges) * (c + 1), true, [&](std::int64_t r0, std::int64_t r1) {
    cpu::weighted_mean_rows(g.offsets, g.src, w, x.data, c, m.data, c, wsum, r0, r1);
  });
}

// For each row j of `out` (c columns): acc = Σ over its list of coef(e) · in[row(e)], then out[j] += acc.
// The lists are those of the transpose (t_offsets, t_edges), so every row is written by one thread.
template <class T, class Term>
void cpu_sum_over_sources(const GraphView& g, std::uint32_t c, T* out, Term term) {
  const auto rows = static_cast<std::int64_t>(g.num_src);
#pragma omp parallel if ((rows + g.num_edges) * (c + 1) > parallel_threshold)
  {
    std::vector<T> acc(c);
#pragma omp for schedule(dynamic, 256)
    for (std::int64_t j = 0; j < rows; ++j) {
      std::fill(acc.begin(), acc.end(), T(0));
      for (std::uint32_t t = g.t_offsets[j], end = g.t_offsets[j + 1]; t < end; ++t) term(g.t_edges[t], acc.data());
      T* oj = out + static_cast<std::size_t>(j) * c;
      for (std::uint32_t k = 0; k < c; ++k) oj[k] += acc[k];
    }
  }
}

// dst row r of out (= in[index[r]]), c columns.
template <class T>
void cpu_copy_rows(std::uint32_t rows, std::uint32_t c, const std::uint32_t* index, const T* in, T* out) {
  const auto n = static_cast<std::int64_t>(rows);
#pragma omp parallel for schedule(static) if (n * c > parallel_threshold)
  for (std::int64_t r = 0; r < n; ++r) {
    const T* s = in + static_cast<std::size_t>(index[r]) * c;
    std::copy(s, s + c, out + static_cast<std::size_t>(r) * c);
  }
}

// Σ over rows [0, n) of f(r) (a double), over a fixed partition of the rows.
template <class F>
double cpu_row_sum(std::int64_t n, F f) {
  const RowChunks chunks(n);
  std::vector<double> partial(static_cast<std::size_t>(chunks.count), 0.0);
#pragma omp parallel for schedule(static) if (n > parallel_threshold / 16)
  for (std::int64_t p = 0; p < chunks.count; ++p) {
    double s = 0.0;
    const std::int64_t end = std::min(n, (p + 1) * chunks.rows);
    for (std::int64_t r = p * chunks.rows; r < end; ++r) s += f(r);
    partial[static_cast<std::size_t>(p)] = s;
  }
  double s = 0.0;
  for (double v : partial) s += v;
  return s;
}

template <class T>
void cpu_mse_loss(MatrixView<const T> y, MatrixView<const T> t, const std::uint8_t* mask, MatrixView<T> dy,
                  double* loss) {
  const std::uint32_t c = y.cols;
  const auto n = static_cast<std::int64_t>(y.rows);
  const auto selected = [&](std::int64_t r) { return mask == nullptr || mask[r] != 0; };
  const double count = cpu_row_sum(n, [&](std::int64_t r) { return selected(r) ? 1.0 : 0.0; });
  const double denom = count * c;
  const double scale = denom > 0.0 ? 2.0 / denom : 0.0;
  // The difference is rounded to T first, as on the GPU: y − t in T, then squared (or scaled) in double.
  const double sum = cpu_row_sum(n, [&](std::int64_t r) {
    double s = 0.0;
    if (!selected(r)) return s;
    const std::size_t base = static_cast<std::size_t>(r) * c;
    for (std::uint32_t k = 0; k < c; ++k) {
      const double d = static_cast<T>(y.data[base + k] - t.data[base + k]);
      s += d * d;
    }
    return s;
  });
  if (loss) *loss = denom > 0.0 ? sum / denom : 0.0;
  if (dy.data) {
    cpu_elementwise(static_cast<std::size_t>(n), [&](std::size_t r) {
      const std::size_t base = r * c;
      const bool on = selected(static_cast<std::int64_t>(r)) && scale > 0.0;
      for (std::uint32_t k = 0; k < c; ++k) {
        const T d = y.data[base + k] - t.data[base + k];
        dy.data[base + k] = on ? static_cast<T>(scale * static_cast<double>(d)) : T(0);
      }
    });
  }
}

// ----- shared checks of the dense layers ----------------------------------------------------------

template <class T>
void check_linear2(const char* op, MatrixView<const T> a, MatrixView<const T> b, MatrixView<const T> w) {
  FGN_EXPECTS(a.rows == b.rows, "nn::", op, ": a (", shape(a), ") and b (", shape(b), ") differ in rows");
  FGN_EXPECTS(static_cast<std::uint64_t>(a.cols) + b.cols == w.cols, "nn::", op, ": w is ", shape(w), " but [a | b] has ",
              static_cast<std::uint64_t>(a.cols) + b.cols, " columns (a ", shape(a), ", b ", shape(b), ")");
  expect_input(op, "a", a, a.rows, a.cols);
  expect_input(op, "b", b, b.rows, b.cols);
  expect_input(op, "w", w, w.rows, w.cols);
}

template <class T>
void check_linear(const char* op, MatrixView<const T> x, MatrixView<const T> w) {
  FGN_EXPECTS(x.cols == w.cols, "nn::", op, ": x (", shape(x), ") has ", x.cols, " columns but w (", shape(w), ") has ",
              w.cols);
  expect_input(op, "x", x, x.rows, x.cols);
  expect_input(op, "w", w, w.rows, w.cols);
}

}  // namespace

// ----- dense layers ---------------------------------------------------------------------------------

template <class T>
void linear_forward(Context& ctx, MatrixView<const T> x, MatrixView<const T> w, const T* b, MatrixView<T> y,
                    bool relu, MatrixView<const T> residual) {
  constexpr const char* op = "linear_forward";
  const bool gpu = use_cuda<T>(ctx, op);
  check_linear(op, x, w);
  expect_output(op, "y", y, x.rows, w.rows);
  if (residual.data) expect_input(op, "residual", residual, x.rows, w.rows);
  if (!y.data) return;
  if (gpu) {
    if constexpr (std::is_same_v<T, float>)
      FGN_CUDA_CALL(detail::cuda::nn_linear_forward(ctx, x, no_columns<const float>(x.rows), w, b, y, relu,
                                                    residual.data));
    return;
  }
  cpu_linear_forward(x, no_columns<const T>(x.rows), w, b, y);
  cpu_epilogue(y, relu, residual);
}

template <class T>
void linear_backward(Context& ctx, MatrixView<const T> x, MatrixView<const T> w, MatrixView<const T> dy,
                     MatrixView<T> dx, MatrixView<T> dw, T* db) {
  constexpr const char* op = "linear_backward";
  const bool gpu = use_cuda<T>(ctx, op);
  check_linear(op, x, w);
  expect_input(op, "dy", dy, x.rows, w.rows);
  expect_output(op, "dx", dx, x.rows, x.cols);
  expect_output(op, "dw", dw, w.rows, w.cols);
  if (gpu) {
    if constexpr (std::is_same_v<T, float>)
      FGN_CUDA_CALL(detail::cuda::nn_linear_backward(ctx, x, no_columns<const float>(x.rows), w, dy, dx,
                                                     no_columns<float>(x.rows), dw, db));
    return;
  }
  cpu_linear_backward(ctx, x, no_columns<const T>(x.rows), w, dy, dx, no_columns<T>(x.rows), dw, db);
}

template <class T>
void linear2_forward(Context& ctx, MatrixView<const T> a, MatrixView<const T> b, MatrixView<const T> w,
                     const T* bias, MatrixView<T> y, bool relu, MatrixView<const T> residual) {
  constexpr const char* op = "linear2_forward";
  const bool gpu = use_cuda<T>(ctx, op);
  check_linear2(op, a, b, w);
  expect_output(op, "y", y, a.rows, w.rows);
  if (residual.data) expect_input(op, "residual", residual, a.rows, w.rows);
  if (!y.data) return;
  if (gpu) {
    if constexpr (std::is_same_v<T, float>)
      FGN_CUDA_CALL(detail::cuda::nn_linear_forward(ctx, a, b, w, bias, y, relu, residual.data));
    return;
  }
  cpu_linear_forward(a, b, w, bias, y);
  cpu_epilogue(y, relu, residual);
}

template <class T>
void linear2_backward(Context& ctx, MatrixView<const T> a, MatrixView<const T> b, MatrixView<const T> w,
                      MatrixView<const T> dy, MatrixView<T> da, MatrixView<T> db, MatrixView<T> dw, T* dbias) {
  constexpr const char* op = "linear2_backward";
  const bool gpu = use_cuda<T>(ctx, op);
  check_linear2(op, a, b, w);
  expect_input(op, "dy", dy, a.rows, w.rows);
  expect_output(op, "da", da, a.rows, a.cols);
  expect_output(op, "db", db, b.rows, b.cols);
  expect_output(op, "dw", dw, w.rows, w.cols);
  if (gpu) {
    if constexpr (std::is_same_v<T, float>)
      FGN_CUDA_CALL(detail::cuda::nn_linear_backward(ctx, a, b, w, dy, da, db, dw, dbias));
    return;
  }
  cpu_linear_backward(ctx, a, b, w, dy, da, db, dw, dbias);
}

// ----- elementwise ----------------------------------------------------------------------------------

template <class T>
void relu_forward(Context& ctx, MatrixView<const T> x, MatrixView<T> y) {
  constexpr const char* op = "relu_forward";
  const bool gpu = use_cuda<T>(ctx, op);
  expect_input(op, "x", x, x.rows, x.cols);
  expect_output(op, "y", y, x.rows, x.cols);
  if (!y.data || x.size() == 0) return;
  if (gpu) {
    if constexpr (std::is_same_v<T, float>) FGN_CUDA_CALL(detail::cuda::nn_relu_forward(ctx, x.data, y.data, x.size()));
    return;
  }
  cpu_relu(x, y);
}

template <class T>
void relu_backward(Context& ctx, MatrixView<const T> y, MatrixView<const T> dy, MatrixView<T> dx) {
  constexpr const char* op = "relu_backward";
  const bool gpu = use_cuda<T>(ctx, op);
  expect_input(op, "y", y, y.rows, y.cols);
  expect_input(op, "dy", dy, y.rows, y.cols);
  expect_output(op, "dx", dx, y.rows, y.cols);
  if (!dx.data || y.size() == 0) return;
  if (gpu) {
    if constexpr (std::is_same_v<T, float>)
      FGN_CUDA_CALL(detail::cuda::nn_relu_backward(ctx, y.data, dy.data, dx.data, y.size()));
    return;
  }
  cpu_elementwise(y.size(), [&](std::size_t i) { dx.data[i] = y.data[i] > T(0) ? dy.data[i] : T(0); });
}

template <class T>
void add(Context& ctx, MatrixView<const T> a, MatrixView<const T> b, MatrixView<T> y) {
  constexpr const char* op = "add";
  const bool gpu = use_cuda<T>(ctx, op);
  expect_input(op, "a", a, a.rows, a.cols);
  expect_input(op, "b", b, a.rows, a.cols);
  expect_output(op, "y", y, a.rows, a.cols);
  if (!y.data || a.size() == 0) return;
  if (gpu) {
    if constexpr (std::is_same_v<T, float>) FGN_CUDA_CALL(detail::cuda::nn_add(ctx, a.data, b.data, y.data, a.size()));
    return;
  }
  cpu_elementwise(a.size(), [&](std::size_t i) { y.data[i] = a.data[i] + b.data[i]; });
}

template <class T>
void add_inplace(Context& ctx, MatrixView<T> y, MatrixView<const T> x) {
  constexpr const char* op = "add_inplace";
  const bool gpu = use_cuda<T>(ctx, op);
  expect_input(op, "y", y, y.rows, y.cols);
  expect_input(op, "x", x, y.rows, y.cols);
  if (y.size() == 0) return;
  if (gpu) {
    if constexpr (std::is_same_v<T, float>) FGN_CUDA_CALL(detail::cuda::nn_add_inplace(ctx, y.data, x.data, y.size()));
    return;
  }
  cpu_elementwise(y.size(), [&](std::size_t i) { y.data[i] += x.data[i]; });
}

// ----- graph operations -----------------------------------------------------------------------------

template <class T>
void weighted_mean_forward(Context& ctx, const GraphView& g, const T* w, MatrixView<const T> x, MatrixView<T> m,
                           T* wsum) {
  constexpr const char* op = "weighted_mean_forward";
  const bool gpu = use_cuda<T>(ctx, op);
  expect_graph(op, g, need_offsets | need_src);
  expect_array(op, "w", w, g.num_edges);
  expect_input(op, "x", x, g.num_src, x.cols);
  expect_output(op, "m", m, g.num_dst, x.cols);
  if ((!m.data && !wsum) || g.num_dst == 0) return;
  if (gpu) {
    if constexpr (std::is_same_v<T, float>) FGN_CUDA_CALL(detail::cuda::nn_weighted_mean_forward(ctx, g, w, x, m, wsum));
    return;
  }
  cpu_weighted_mean_forward(g, w, x, m, wsum);
}

template <class T>
void weighted_mean_backward(Context& ctx, const GraphView& g, const T* w, const T* wsum, MatrixView<const T> dm,
                            MatrixView<T> dx) {
  constexpr const char* op = "weighted_mean_backward";
  const bool gpu = use_cuda<T>(ctx, op);
  expect_graph(op, g, need_transpose | need_dst);
  expect_array(op, "w", w, g.num_edges);
  expect_array(op, "wsum", wsum, g.num_edges > 0 ? g.num_dst : 0);
  expect_input(op, "dm", dm, g.num_dst, dm.cols);
  expect_output(op, "dx", dx, g.num_src, dm.cols);
  if (!dx.data || dx.size() == 0) return;
  if (gpu) {
    if constexpr (std::is_same_v<T, float>)
      FGN_CUDA_CALL(detail::cuda::nn_weighted_mean_backward(ctx, g, w, wsum, dm, dx));
    return;
  }
  const std::uint32_t c = dm.cols;
  // Where Σ w = 0 the forward wrote the constant 0, so no gradient flows.
  cpu_sum_over_sources(g, c, dx.data, [&](std::uint32_t e, T* acc) {
    const std::uint32_t d = g.dst[e];
    const T s = wsum[d];
    if (s == T(0)) return;
    const T coef = w[e] / s;
    const T* dmd = dm.data + static_cast<std::size_t>(d) * c;
    for (std::uint32_t k = 0; k < c; ++k) acc[k] += coef * dmd[k];
  });
}

template <class T>
void gather_src_forward(Context& ctx, const GraphView& g, MatrixView<const T> x, MatrixView<T> y) {
  constexpr const char* op = "gather_src_forward";
  const bool gpu = use_cuda<T>(ctx, op);
  expect_graph(op, g, need_src);
  expect_input(op, "x", x, g.num_src, x.cols);
  expect_output(op, "y", y, g.num_edges, x.cols);
  if (!y.data || y.size() == 0) return;
  if (gpu) {
    if constexpr (std::is_same_v<T, float>) FGN_CUDA_CALL(detail::cuda::nn_gather_src_forward(ctx, g, x, y));
    return;
  }
  cpu_copy_rows(g.num_edges, x.cols, g.src, x.data, y.data);
}

template <class T>
void gather_src_backward(Context& ctx, const GraphView& g, MatrixView<const T> dy, MatrixView<T> dx) {
  constexpr const char* op = "gather_src_backward";
  const bool gpu = use_cuda<T>(ctx, op);
  expect_graph(op, g, need_transpose);
  expect_input(op, "dy", dy, g.num_edges, dy.cols);
  expect_output(op, "dx", dx, g.num_src, dy.cols);
  if (!dx.data || dx.size() == 0) return;
  if (gpu) {
    if constexpr (std::is_same_v<T, float>) FGN_CUDA_CALL(detail::cuda::nn_gather_src_backward(ctx, g, dy, dx));
    return;
  }
  const std::uint32_t c = dy.cols;
  cpu_sum_over_sources(g, c, dx.data, [&](std::uint32_t e, T* acc) {
    const T* de = dy.data + static_cast<std::size_t>(e) * c;
    for (std::uint32_t k = 0; k < c; ++k) acc[k] += de[k];
  });
}

template <class T>
void segment_sum_forward(Context& ctx, const GraphView& g, MatrixView<const T> x, MatrixView<T> y, const T* w) {
  constexpr const char* op = "segment_sum_forward";
  const bool gpu = use_cuda<T>(ctx, op);
  expect_graph(op, g, need_offsets);
  expect_input(op, "x", x, g.num_edges, x.cols);
  expect_output(op, "y", y, g.num_dst, x.cols);
  if (w) expect_array(op, "w", w, g.num_edges);
  if (!y.data || y.size() == 0) return;
  if (gpu) {
    if constexpr (std::is_same_v<T, float>) FGN_CUDA_CALL(detail::cuda::nn_segment_sum_forward(ctx, g, x, y, w));
    return;
  }
  const std::uint32_t c = x.cols;
  const auto rows = static_cast<std::int64_t>(g.num_dst);
  if (!w) {
    cpu_row_blocks(rows, (rows + g.num_edges) * c, true, [&](std::int64_t r0, std::int64_t r1) {
      cpu::segment_sum_rows(g.offsets, x.data, c, y.data, r0, r1);
    });
    return;
  }
  cpu_row_blocks(rows, (rows + g.num_edges) * (c + 1), true, [&](std::int64_t r0, std::int64_t r1) {
    for (std::int64_t i = r0; i < r1; ++i) {
      T* yi = y.data + static_cast<std::size_t>(i) * c;
      std::fill(yi, yi + c, T(0));
      for (std::uint32_t e = g.offsets[i]; e < g.offsets[i + 1]; ++e) {
        const T* xe = x.data + static_cast<std::size_t>(e) * c;
        for (std::uint32_t k = 0; k < c; ++k) yi[k] += w[e] * xe[k];
      }
    }
  });
}

template <class T>
void segment_sum_backward(Context& ctx, const GraphView& g, MatrixView<const T> dy, MatrixView<T> dx, const T* w) {
  constexpr const char* op = "segment_sum_backward";
  const bool gpu = use_cuda<T>(ctx, op);
  expect_graph(op, g, need_dst);
  expect_input(op, "dy", dy, g.num_dst, dy.cols);
  expect_output(op, "dx", dx, g.num_edges, dy.cols);
  if (w) expect_array(op, "w", w, g.num_edges);
  if (!dx.data || dx.size() == 0) return;
  if (gpu) {
    if constexpr (std::is_same_v<T, float>) FGN_CUDA_CALL(detail::cuda::nn_segment_sum_backward(ctx, g, dy, dx, w));
    return;
  }
  cpu_copy_rows(g.num_edges, dy.cols, g.dst, dy.data, dx.data);
  if (w) {
    const std::uint32_t c = dy.cols;
    cpu_elementwise(dx.size(), [&](std::size_t i) { dx.data[i] *= w[i / c]; });
  }
}

template <class T>
void gcn_edge_weights(Context& ctx, const GraphView& g, T* a) {
  constexpr const char* op = "gcn_edge_weights";
  const bool gpu = use_cuda<T>(ctx, op);
  expect_graph(op, g, need_offsets | need_src | need_dst | need_transpose);
  expect_array(op, "a", a, g.num_edges);
  if (g.num_edges == 0) return;
  const detail::nn_weights::GcnWeightOp<T> f{g.offsets, g.t_offsets, g.src, g.dst, a};
  if (gpu) {
    if constexpr (std::is_same_v<T, float>) FGN_CUDA_CALL(detail::cuda::nn_gcn_edge_weights(ctx, f, g.num_edges));
    return;
  }
  cpu_elementwise(g.num_edges, f);
}

template <class T>
void normalise_edge_weights(Context& ctx, const GraphView& g, const T* w, T* a) {
  constexpr const char* op = "normalise_edge_weights";
  const bool gpu = use_cuda<T>(ctx, op);
  expect_graph(op, g, need_offsets);
  expect_array(op, "w", w, g.num_edges);
  expect_array(op, "a", a, g.num_edges);
  if (g.num_edges == 0) return;
  const detail::nn_weights::NormaliseWeightsOp<T> f{g.offsets, w, a};
  if (gpu) {
    if constexpr (std::is_same_v<T, float>) FGN_CUDA_CALL(detail::cuda::nn_normalise_edge_weights(ctx, f, g.num_dst));
    return;
  }
  cpu_elementwise(g.num_dst, f);
}

// ----- loss and optimiser ---------------------------------------------------------------------------

template <class T>
void mse_loss(Context& ctx, MatrixView<const T> y, MatrixView<const T> t, const std::uint8_t* mask, MatrixView<T> dy,
              double* loss) {
  constexpr const char* op = "mse_loss";
  const bool gpu = use_cuda<T>(ctx, op);
  expect_input(op, "y", y, y.rows, y.cols);
  expect_input(op, "t", t, y.rows, y.cols);
  expect_output(op, "dy", dy, y.rows, y.cols);
  if (!dy.data && !loss) return;
  if (gpu) {
    if constexpr (std::is_same_v<T, float>) FGN_CUDA_CALL(detail::cuda::nn_mse_loss(ctx, y, t, mask, dy, loss));
    return;
  }
  cpu_mse_loss(y, t, mask, dy, loss);
}

void adam_step(Context& ctx, float* p, const float* g, float* m, float* v, std::size_t n, float lr, float beta1,
               float beta2, float eps, int t) {
  FGN_EXPECTS(t >= 1, "nn::adam_step: the step number starts at 1, got ", t);
  FGN_EXPECTS(beta1 >= 0.f && beta1 < 1.f && beta2 >= 0.f && beta2 < 1.f, "nn::adam_step: betas must lie in [0, 1), got ",
              beta1, " and ", beta2);
  if (n == 0) return;
  FGN_EXPECTS(p && g && m && v, "nn::adam_step: null parameter, gradient or moment array");
  // Bias corrections 1 − βᵗ in double (βᵗ underflows gracefully), rounded once to float.
  const auto bias1 = static_cast<float>(1.0 - std::pow(static_cast<double>(beta1), t));
  const auto bias2 = static_cast<float>(1.0 - std::pow(static_cast<double>(beta2), t));
  if (ctx.is_cuda()) {
    FGN_CUDA_CALL(detail::cuda::nn_adam_step(ctx, p, g, m, v, n, lr, beta1, beta2, eps, bias1, bias2));
    return;
  }
  const float c1 = 1.f - beta1, c2 = 1.f - beta2;
  cpu_elementwise(n, [&](std::size_t i) {
    const float gi = g[i];
    const float mi = beta1 * m[i] + c1 * gi;
    const float vi = beta2 * v[i] + c2 * (gi * gi);
    m[i] = mi;
    v[i] = vi;
    p[i] -= lr * (mi / bias1) / (std::sqrt(vi / bias2) + eps);
  });
}

void build_transpose(std::uint32_t num_src, std::uint32_t num_edges, const std::uint32_t* src, std::uint32_t* t_offsets,
                     std::uint32_t* t_edges) {
  FGN_EXPECTS(t_offsets != nullptr, "nn::build_transpose: t_offsets is null");
  FGN_EXPECTS(num_edges == 0 || (src && t_edges), "nn::build_transpose: src or t_edges is null");
  // A counting sort of the edges by source; visiting edges in increasing order keeps each source's
  // edges in increasing order. The edges are cut into slices, each counted and placed in order by
  // one thread, a source's edges laid out slice by slice: the same order on any number of threads.
  const int slices = static_cast<int>(
      std::clamp<std::int64_t>(num_edges / 65536, 1, static_cast<std::int64_t>(omp_get_max_threads())));
  const std::uint32_t slice = static_cast<std::uint32_t>((std::uint64_t{num_edges} + slices - 1) / slices);
  std::vector<std::uint32_t> cursor(static_cast<std::size_t>(slices) * num_src, 0u);
  std::uint32_t first_bad = num_edges;
#pragma omp parallel for schedule(static, 1) num_threads(slices) reduction(min : first_bad)
  for (int t = 0; t < slices; ++t) {
    const std::uint32_t begin = std::min(num_edges, static_cast<std::uint32_t>(t) * slice),
                        end = std::min(num_edges, begin + slice);
    std::uint32_t* count = cursor.data() + static_cast<std::size_t>(t) * num_src;
    for (std::uint32_t e = begin; e < end; ++e) {
      if (src[e] >= num_src) {
        first_bad = std::min(first_bad, e);
        break;
      }
      ++count[src[e]];
    }
  }
  FGN_EXPECTS(first_bad == num_edges, "nn::build_transpose: edge ", first_bad, " has source ",
              first_bad < num_edges ? src[first_bad] : 0u, " but there are ", num_src, " sources");
  std::uint32_t run = 0;
  for (std::uint32_t j = 0; j < num_src; ++j) {
    t_offsets[j] = run;
    for (int t = 0; t < slices; ++t) {
      std::uint32_t& c = cursor[static_cast<std::size_t>(t) * num_src + j];
      const std::uint32_t count = c;
      c = run;
      run += count;
    }
  }
  t_offsets[num_src] = run;
#pragma omp parallel for schedule(static, 1) num_threads(slices)
  for (int t = 0; t < slices; ++t) {
    const std::uint32_t begin = std::min(num_edges, static_cast<std::uint32_t>(t) * slice),
                        end = std::min(num_edges, begin + slice);
    std::uint32_t* at = cursor.data() + static_cast<std::size_t>(t) * num_src;
    for (std::uint32_t e = begin; e < end; ++e) t_edges[at[src[e]]++] = e;
  }
}

// ----- instantiations -------------------------------------------------------------------------------

#define FGN_NN_INSTANTIATE(T)                                                                                        \
  template void linear_forward<T>(Context&, MatrixView<const T>, MatrixView<const T>, const T*, MatrixView<T>, bool, \
                                  MatrixView<const T>);                                                             \
  template void linear_backward<T>(Context&, MatrixView<const T>, MatrixView<const T>, MatrixView<const T>,          \
                                   MatrixView<T>, MatrixView<T>, T*);                                               \
  template void linear2_forward<T>(Context&, MatrixView<const T>, MatrixView<const T>, MatrixView<const T>,          \
                                   const T*, MatrixView<T>, bool, MatrixView<const T>);                             \
  template void linear2_backward<T>(Context&, MatrixView<const T>, MatrixView<const T>, MatrixView<const T>,         \
                                    MatrixView<const T>, MatrixView<T>, MatrixView<T>, MatrixView<T>, T*);          \
  template void relu_forward<T>(Context&, MatrixView<const T>, MatrixView<T>);                                       \
  template void relu_backward<T>(Context&, MatrixView<const T>, MatrixView<const T>, MatrixView<T>);                 \
  template void add<T>(Context&, MatrixView<const T>, MatrixView<const T>, MatrixView<T>);                           \
  template void add_inplace<T>(Context&, MatrixView<T>, MatrixView<const T>);                                        \
  template void weighted_mean_forward<T>(Context&, const GraphView&, const T*, MatrixView<const T>, MatrixView<T>,   \
                                         T*);                                                                       \
  template void weighted_mean_backward<T>(Context&, const GraphView&, const T*, const T*, MatrixView<const T>,       \
                                          MatrixView<T>);                                                           \
  template void gather_src_forward<T>(Context&, const GraphView&, MatrixView<const T>, MatrixView<T>);               \
  template void gather_src_backward<T>(Context&, const GraphView&, MatrixView<const T>, MatrixView<T>);              \
  template void segment_sum_forward<T>(Context&, const GraphView&, MatrixView<const T>, MatrixView<T>, const T*);    \
  template void segment_sum_backward<T>(Context&, const GraphView&, MatrixView<const T>, MatrixView<T>, const T*);   \
  template void gcn_edge_weights<T>(Context&, const GraphView&, T*);                                                 \
  template void normalise_edge_weights<T>(Context&, const GraphView&, const T*, T*);                                 \
  template void mse_loss<T>(Context&, MatrixView<const T>, MatrixView<const T>, const std::uint8_t*, MatrixView<T>,  \
                            double*);

FGN_NN_INSTANTIATE(float)
FGN_NN_INSTANTIATE(double)

#undef FGN_NN_INSTANTIATE

}  // namespace fgn::nn
