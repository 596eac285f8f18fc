// Error types. Two kinds, as a caller must tell them apart:
//  - fgn::Error: the caller's mistake or bad input (a scene key, a file, an argument). The message
//    says what was wrong and where (file, key path, value).
//  - fgn::DeviceError: a failure of the GPU or its runtime (out of memory, launch failure).
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

namespace fgn {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

class DeviceError : public std::runtime_error {
 public:
  explicit DeviceError(const std::string& what) : std::runtime_error(what) {}
};

// A run that went bad (NaN, a runaway particle). The solver's state has been put back to the last
// good state (before the failing step) when this is thrown.
class SimulationError : public Error {
 public:
  SimulationError(const std::string& what, long long step) : Error(what), step_(step) {}
  long long step() const { return step_; }

 private:
  long long step_;
};

namespace detail {
template <class... Args>
std::string concat(Args&&... args) {
  std::ostringstream os;
  (os << ... << std::forward<Args>(args));
  return os.str();
}
}  // namespace detail

}  // namespace fgn

// Precondition check for caller mistakes: throws fgn::Error with the given message parts.
#define FGN_EXPECTS(cond, ...)                                      \
  do {                                                              \
    if (!(cond)) throw ::fgn::Error(::fgn::detail::concat(__VA_ARGS__)); \
  } while (0)
