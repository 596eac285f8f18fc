// Progress line for long jobs: rate and ETA, rewritten in place on a terminal, every few seconds
// as plain lines otherwise (logs).
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

namespace fgn::cli {

class Progress {
 public:
  // `first`: the units already done when this run started (a resumed run), left out of the rate.
  Progress(std::string what, std::int64_t total, bool quiet, std::int64_t first = 0);
  // Reports that `done` of `total` units are finished; `detail` is appended to the line.
  void update(std::int64_t done, const std::string& detail);
  // Ends the line (on a terminal).
  void finish();
  double elapsed_s() const;

 private:
  std::string what_;
  std::int64_t total_, first_;
  bool quiet_, tty_;
  std::chrono::steady_clock::time_point start_, last_;
  bool printed_ = false;
};

}  // namespace fgn::cli
