#include "fgn/context.hpp"

#include <utility>

#include "fgn/error.hpp"

namespace fgn {

Context::Context(Backend backend) : backend_(backend) {
  if (backend_ == Backend::cuda) stream_ = detail::cuda::stream_create();
}

Context::~Context() { release(); }

Context::Context(Context&& o) noexcept
    : backend_(o.backend_),
      stream_(std::exchange(o.stream_, nullptr)),
      scratch_(std::exchange(o.scratch_, nullptr)),
      scratch_bytes_(std::exchange(o.scratch_bytes_, 0)),
      staging_(std::exchange(o.staging_, nullptr)),
      staging_bytes_(std::exchange(o.staging_bytes_, 0)),
      graph_(std::exchange(o.graph_, nullptr)),
      graph_key_(o.graph_key_),
      graph_seen_(std::exchange(o.graph_seen_, false)) {}

Context& Context::operator=(Context&& o) noexcept {
  if (this != &o) {
    release();
    backend_ = o.backend_;
    stream_ = std::exchange(o.stream_, nullptr);
    scratch_ = std::exchange(o.scratch_, nullptr);
    scratch_bytes_ = std::exchange(o.scratch_bytes_, 0);
    staging_ = std::exchange(o.staging_, nullptr);
    staging_bytes_ = std::exchange(o.staging_bytes_, 0);
    graph_ = std::exchange(o.graph_, nullptr);
    graph_key_ = o.graph_key_;
    graph_seen_ = std::exchange(o.graph_seen_, false);
  }
  return *this;
}

void Context::release() noexcept {
  if (backend_ == Backend::cuda) {
    if (stream_) {
      try {
        detail::cuda::stream_synchronize(stream_);
      } catch (...) {
      }
    }
    if (graph_) detail::cuda::graph_destroy(graph_);
    if (scratch_) detail::cuda::device_free(scratch_);
    if (staging_) detail::cuda::host_pinned_free(staging_);
    if (stream_) detail::cuda::stream_destroy(stream_);
  } else {
    if (scratch_) detail::deallocate(scratch_, MemorySpace::host);
    if (staging_) detail::deallocate(staging_, MemorySpace::host);
  }
  scratch_ = staging_ = graph_ = nullptr;
  graph_seen_ = false;
  stream_ = nullptr;
  scratch_bytes_ = staging_bytes_ = 0;
}

void Context::synchronize() const {
  if (backend_ == Backend::cuda) detail::cuda::stream_synchronize(stream_);
}

void Context::run_graph(std::uint64_t key, const std::function<void()>& enqueue) {
  if (backend_ != Backend::cuda) {
    enqueue();
    return;
  }
  if (!graph_seen_ || key != graph_key_) {
    if (graph_) detail::cuda::graph_destroy(graph_);
    graph_ = nullptr;
    graph_key_ = key;
    graph_seen_ = true;
    enqueue();
    return;
  }
  if (!graph_) {
    detail::cuda::graph_capture_begin(stream_);
    try {
      enqueue();
    } catch (...) {
      try {
        detail::cuda::graph_destroy(detail::cuda::graph_capture_end(stream_));
      } catch (...) {
      }
      graph_seen_ = false;
      throw;
    }
    graph_ = detail::cuda::graph_capture_end(stream_);
  }
  detail::cuda::graph_launch(graph_, stream_);
}

void* Context::scratch(std::size_t bytes) {
  if (bytes <= scratch_bytes_) return scratch_;
  const std::size_t grown = bytes + bytes / 2;
  if (backend_ == Backend::cuda) {
    detail::cuda::stream_synchronize(stream_);
    if (scratch_) detail::cuda::device_free(scratch_);
    scratch_ = nullptr;
    scratch_bytes_ = 0;
    scratch_ = detail::cuda::device_allocate(grown);
  } else {
    if (scratch_) detail::deallocate(scratch_, MemorySpace::host);
    scratch_ = nullptr;
    scratch_bytes_ = 0;
    scratch_ = detail::allocate(grown, MemorySpace::host);
  }
  scratch_bytes_ = grown;
  return scratch_;
}

void* Context::host_staging(std::size_t bytes) {
  if (bytes <= staging_bytes_) return staging_;
  if (backend_ == Backend::cuda) {
    detail::cuda::stream_synchronize(stream_);
    if (staging_) detail::cuda::host_pinned_free(staging_);
    staging_ = nullptr;
    staging_bytes_ = 0;
    staging_ = detail::cuda::host_pinned_allocate(bytes);
  } else {
    if (staging_) detail::deallocate(staging_, MemorySpace::host);
    staging_ = nullptr;
    staging_bytes_ = 0;
    staging_ = detail::allocate(bytes, MemorySpace::host);
  }
  staging_bytes_ = bytes;
  return staging_;
}

}  // namespace fgn
