#include "cli/progress.hpp"

#include <unistd.h>

#include <cstdio>

namespace fgn::cli {

Progress::Progress(std::string what, std::int64_t total, bool quiet, std::int64_t first)
    : what_(std::move(what)),
      total_(total),
      first_(first),
      quiet_(quiet),
      tty_(isatty(STDERR_FILENO) != 0),
      start_(std::chrono::steady_clock::now()),
      last_(start_) {}

double Progress::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void Progress::update(std::int64_t done, const std::string& detail) {
  if (quiet_) return;
  const auto now = std::chrono::steady_clock::now();
  const double since = std::chrono::duration<double>(now - last_).count();
  const bool last = done >= total_;
  if (!last && since < (tty_ ? 0.25 : 5.0)) return;
  last_ = now;
  const double t = elapsed_s();
  const double rate = t > 0 ? static_cast<double>(done - first_) / t : 0.0;
  const double eta = rate > 0 ? static_cast<double>(total_ - done) / rate : 0.0;
  const double pct = total_ > 0 ? 100.0 * static_cast<double>(done) / static_cast<double>(total_) : 100.0;
  std::fprintf(stderr, "%s%s %lld/%lld (%.0f%%) %.1f/s ETA %.0f s  %s%s", tty_ ? "\r\033[K" : "", what_.c_str(),
               static_cast<long long>(done), static_cast<long long>(total_), pct, rate, eta, detail.c_str(),
               tty_ ? "" : "\n");
  std::fflush(stderr);
  printed_ = true;
}

void Progress::finish() {
  if (!quiet_ && tty_ && printed_) std::fputc('\n', stderr);
  printed_ = false;
}

}  // namespace fgn::cli
