// Owning, move-only buffer of trivially copyable elements in host or device memory.
// Copying is explicit (copy_from, to_host, clone) so that no transfer happens by accident.
#pragma once

#include <cstddef>
#include <type_traits>
#include <utility>
#include <vector>

#include "fgn/backend.hpp"
#include "fgn/detail/runtime.hpp"
#include "fgn/error.hpp"
#include "fgn/span.hpp"

namespace fgn {

template <class T>
class Buffer {
  static_assert(std::is_trivially_copyable_v<T>, "Buffer holds trivially copyable elements only");

 public:
  Buffer() = default;
  explicit Buffer(MemorySpace space) : space_(space) {}
  Buffer(std::size_t size, MemorySpace space) : space_(space) { resize(size); }
  ~Buffer() { release(); }

  Buffer(const Buffer&) = delete;
  Buffer& operator=(const Buffer&) = delete;
  Buffer(Buffer&& o) noexcept
      : data_(std::exchange(o.data_, nullptr)),
        size_(std::exchange(o.size_, 0)),
        capacity_(std::exchange(o.capacity_, 0)),
        space_(o.space_) {}
  Buffer& operator=(Buffer&& o) noexcept {
    if (this != &o) {
      release();
      data_ = std::exchange(o.data_, nullptr);
      size_ = std::exchange(o.size_, 0);
      capacity_ = std::exchange(o.capacity_, 0);
      space_ = o.space_;
    }
    return *this;
  }

  static Buffer from_host(const T* src, std::size_t n, MemorySpace space) {
    Buffer b(n, space);
    b.copy_from_host(src, n);
    return b;
  }
  static Buffer from_host(const std::vector<T>& v, MemorySpace space) { return from_host(v.data(), v.size(), space); }

  T* data() { return data_; }
  const T* data() const { return data_; }
  std::size_t size() const { return size_; }
  std::size_t capacity() const { return capacity_; }
  bool empty() const { return size_ == 0; }
  MemorySpace space() const { return space_; }
  std::size_t bytes() const { return size_ * sizeof(T); }

  Span<T> view() { return {data_, size_}; }
  Span<const T> view() const { return {data_, size_}; }

  // Sets the size. Contents are kept only when the capacity suffices (no reallocation); otherwise the
  // buffer is reallocated with 25% headroom and its old contents are discarded.
  void resize(std::size_t n) {
    if (n > capacity_) {
      release();
      const std::size_t cap = n + n / 4;
      data_ = static_cast<T*>(detail::allocate(cap * sizeof(T), space_));
      capacity_ = cap;
    }
    size_ = n;
  }
  // Sets the size to exactly n elements of capacity (reallocates if different), contents discarded.
  void resize_exact(std::size_t n) {
    if (n != capacity_) {
      release();
      if (n > 0) data_ = static_cast<T*>(detail::allocate(n * sizeof(T), space_));
      capacity_ = n;
    }
    size_ = n;
  }
  // Sets the size keeping the first min(old, n) elements (reallocating and copying when needed).
  void resize_preserve(std::size_t n, detail::StreamHandle stream = nullptr) {
    if (n <= capacity_) {
      size_ = n;
      return;
    }
    Buffer bigger(space_);
    bigger.resize(n);
    if (size_ > 0) detail::copy_bytes(bigger.data_, space_, data_, space_, size_ * sizeof(T), stream);
    bigger.size_ = n;
    *this = std::move(bigger);
  }

  void copy_from_host(const T* src, std::size_t n, detail::StreamHandle stream = nullptr) {
    resize(n);
    if (n > 0) detail::copy_bytes(data_, space_, src, MemorySpace::host, n * sizeof(T), stream);
  }
  void copy_from(const Buffer& other, detail::StreamHandle stream = nullptr) {
    resize(other.size_);
    if (size_ > 0) detail::copy_bytes(data_, space_, other.data_, other.space_, bytes(), stream);
  }
  void copy_to_host(T* dst, detail::StreamHandle stream = nullptr) const {
    if (size_ > 0) detail::copy_bytes(dst, MemorySpace::host, data_, space_, bytes(), stream);
  }
  // Synchronous copy to a host vector.
  std::vector<T> to_host() const {
    std::vector<T> v(size_);
    copy_to_host(v.data());
    return v;
  }
  Buffer clone(MemorySpace space) const {
    Buffer b(space);
    b.copy_from(*this);
    return b;
  }
  void fill_zero(detail::StreamHandle stream = nullptr) {
    if (size_ > 0) detail::fill_bytes(data_, space_, 0, bytes(), stream);
  }

 private:
  void release() noexcept {
    if (data_) detail::deallocate(data_, space_);
    data_ = nullptr;
    size_ = capacity_ = 0;
  }

  T* data_ = nullptr;
  std::size_t size_ = 0;
  std::size_t capacity_ = 0;
  MemorySpace space_ = MemorySpace::host;
};

}  // namespace fgn
