// The frames a command works on: --frames (negative numbers count from the end), --every N, or a
// default (all frames, or the last).
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "fgn/error.hpp"

namespace fgn::cli {

inline std::vector<std::size_t> select_frames(const std::string& run, std::size_t num_frames,
                                              const std::vector<long long>& frames, long long every,
                                              bool default_all) {
  FGN_EXPECTS(num_frames > 0, run, ": the trajectory has no frames");
  std::vector<std::size_t> out;
  if (!frames.empty()) {
    for (long long f : frames) {
      const long long k = f < 0 ? static_cast<long long>(num_frames) + f : f;  // -1 = the last frame
      FGN_EXPECTS(k >= 0 && k < static_cast<long long>(num_frames), run, ": no frame ", f, " (", num_frames, " frames)");
      out.push_back(static_cast<std::size_t>(k));
    }
  } else if (every > 0 || default_all) {
    const auto step = static_cast<std::size_t>(every > 0 ? every : 1);
    for (std::size_t k = 0; k < num_frames; k += step) out.push_back(k);
  } else {
    out.push_back(num_frames - 1);
  }
  return out;
}

}  // namespace fgn::cli
