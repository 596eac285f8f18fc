// Execution context: the backend, its stream and scratch memory. Passed explicitly to every
// operation (no global state). Plain-named operations return when their results are ready on the
// host's side of the call; names ending in _async only enqueue work on the context's stream.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>

#include "fgn/backend.hpp"
#include "fgn/detail/runtime.hpp"

namespace fgn {

class Context {
 public:
  explicit Context(Backend backend);
  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;
  Context(Context&&) noexcept;
  Context& operator=(Context&&) noexcept;

  Backend backend() const { return backend_; }
  MemorySpace space() const { return memory_space(backend_); }
  bool is_cuda() const { return backend_ == Backend::cuda; }
  detail::StreamHandle stream() const { return stream_; }
  // Waits for all work enqueued on the stream.
  void synchronize() const;

  // Scratch memory of at least `bytes` in the backend's space, valid until the next call that asks
  // for more (reallocation synchronises the stream first). For temporary storage of device-wide
  // primitives (sort, scan).
  void* scratch(std::size_t bytes);
  // A small pinned host staging area (for reading back counts without a pageable copy).
  void* host_staging(std::size_t bytes);

  // Runs `enqueue` — which must only enqueue work on this context's stream: no synchronisation, no
  // host reads, no allocation — through a CUDA graph kept under `key`. A call with a new key runs the
  // work directly (buffers take their sizes) and drops the graph; the next call with that key
  // captures it; later ones replay it. The key must change whenever a size or pointer the work uses
  // changes. On the CPU backend the work simply runs.
  void run_graph(std::uint64_t key, const std::function<void()>& enqueue);

 private:
  void release() noexcept;

  Backend backend_;
  detail::StreamHandle stream_ = nullptr;
  void* scratch_ = nullptr;
  std::size_t scratch_bytes_ = 0;
  void* staging_ = nullptr;
  std::size_t staging_bytes_ = 0;
  void* graph_ = nullptr;
  std::uint64_t graph_key_ = 0;
  bool graph_seen_ = false;
};

}  // namespace fgn
