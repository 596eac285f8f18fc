// Dense row-major matrices for the graph networks, in either memory space, and their views.
#pragma once

#include <cstddef>
#include <cstdint>

#include "fgn/buffer.hpp"
#include "fgn/config.hpp"

namespace fgn::nn {

// A non-owning row-major matrix view: element (r, c) at data[r * cols + c].
template <class T>
struct MatrixView {
  T* data = nullptr;
  std::uint32_t rows = 0, cols = 0;
  FGN_HD T& operator()(std::uint32_t r, std::uint32_t c) const { return data[static_cast<std::size_t>(r) * cols + c]; }
  FGN_HD std::size_t size() const { return static_cast<std::size_t>(rows) * cols; }
  operator MatrixView<const T>() const { return {data, rows, cols}; }
};

// An owning row-major matrix (move-only, like Buffer).
template <class T>
class Matrix {
 public:
  explicit Matrix(MemorySpace space = MemorySpace::host) : buf_(space) {}
  Matrix(std::uint32_t rows, std::uint32_t cols, MemorySpace space) : buf_(space) { resize(rows, cols); }

  // Sets the shape; contents are kept only when no reallocation is needed (see Buffer::resize).
  void resize(std::uint32_t rows, std::uint32_t cols) {
    rows_ = rows;
    cols_ = cols;
    buf_.resize(static_cast<std::size_t>(rows) * cols);
  }
  std::uint32_t rows() const { return rows_; }
  std::uint32_t cols() const { return cols_; }
  std::size_t size() const { return buf_.size(); }
  MemorySpace space() const { return buf_.space(); }
  T* data() { return buf_.data(); }
  const T* data() const { return buf_.data(); }
  Buffer<T>& buffer() { return buf_; }
  const Buffer<T>& buffer() const { return buf_; }
  MatrixView<T> view() { return {buf_.data(), rows_, cols_}; }
  MatrixView<const T> view() const { return {buf_.data(), rows_, cols_}; }
  void fill_zero(detail::StreamHandle stream = nullptr) { buf_.fill_zero(stream); }

 private:
  Buffer<T> buf_;
  std::uint32_t rows_ = 0, cols_ = 0;
};

// Edges of a graph in compressed rows over their destination nodes: the edges into node i are
// e in [offsets[i], offsets[i+1]), each from node src[e] (and dst[e] = i).
// `transpose` lists the same edges grouped by source node — t_offsets over source nodes, t_edges the
// edge ids, in increasing edge order within a source — so that gradients flowing back to sources are
// gathered without atomics (deterministic on the GPU).
struct GraphView {
  std::uint32_t num_dst = 0, num_src = 0, num_edges = 0;
  const std::uint32_t* offsets = nullptr;    // num_dst + 1
  const std::uint32_t* src = nullptr;        // num_edges
  const std::uint32_t* dst = nullptr;        // num_edges
  const std::uint32_t* t_offsets = nullptr;  // num_src + 1
  const std::uint32_t* t_edges = nullptr;    // num_edges
};

}  // namespace fgn::nn
