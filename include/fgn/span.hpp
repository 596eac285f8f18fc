// Non-owning view of contiguous memory in one memory space; kernels and CPU loops take these by value.
#pragma once

#include <cstddef>
#include <type_traits>

#include "fgn/config.hpp"

namespace fgn {

template <class T>
class Span {
 public:
  using value_type = std::remove_cv_t<T>;

  Span() = default;
  FGN_HD Span(T* data, std::size_t size) : data_(data), size_(size) {}
  // Span<T> converts to Span<const T>.
  template <class U, class = std::enable_if_t<std::is_same_v<const U, T> && !std::is_same_v<U, T>>>
  FGN_HD Span(Span<U> other) : data_(other.data()), size_(other.size()) {}

  FGN_HD T* data() const { return data_; }
  FGN_HD std::size_t size() const { return size_; }
  FGN_HD bool empty() const { return size_ == 0; }
  FGN_HD T& operator[](std::size_t i) const { return data_[i]; }
  FGN_HD T* begin() const { return data_; }
  FGN_HD T* end() const { return data_ + size_; }
  FGN_HD Span subspan(std::size_t offset, std::size_t count) const { return {data_ + offset, count}; }

 private:
  T* data_ = nullptr;
  std::size_t size_ = 0;
};

}  // namespace fgn
