// Shared part of the libFuzzer targets (tests/fuzz/README.md): an input is either accepted or refused
// with fgn::Error; any other exception, a crash, a leak or undefined behaviour (the targets are built
// with AddressSanitizer and UndefinedBehaviorSanitizer) is a finding.
#pragma once

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <string>
#include <unistd.h>

#include "fgn/error.hpp"

namespace fgn::fuzz {

// A file of this process holding `size` bytes of `data`, named with `suffix` (readers choose the
// format by the extension).
inline std::string write_input(const std::uint8_t* data, std::size_t size, const std::string& suffix) {
  const std::string path = "/tmp/fgn_fuzz_" + std::to_string(getpid()) + suffix;
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  return path;
}

template <class F>
int run_one(F&& f) {
  try {
    f();
  } catch (const Error&) {
    // refused with a message: the expected outcome for bad input
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz: not an fgn::Error: %s\n", e.what());
    std::abort();
  }
  return 0;
}

}  // namespace fgn::fuzz
