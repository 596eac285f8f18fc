// Per-stage timing of a step pipeline. On the GPU, stages are delimited by events recorded on the
// stream (no synchronisation inside the step); on the CPU by the host clock.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include "fgn/context.hpp"

namespace fgn {

class StageTimer {
 public:
  StageTimer(Context& ctx, std::vector<std::string> stage_names);
  ~StageTimer();
  StageTimer(const StageTimer&) = delete;
  StageTimer& operator=(const StageTimer&) = delete;

  // Starts a step; the time from here to the first mark is charged to the first mark's stage.
  void begin_step();
  // Charges the time since the previous mark (or begin_step) to `stage`.
  void mark(int stage);
  // Waits for the step's last mark and adds the stage times to the totals.
  void end_step();

  int num_stages() const { return static_cast<int>(names_.size()); }
  const std::string& stage_name(int s) const { return names_[s]; }
  double total_ms(int stage) const { return totals_[stage]; }
  double step_total_ms() const;
  std::int64_t steps() const { return steps_; }
  void reset();

 private:
  Context& ctx_;
  std::vector<std::string> names_;
  std::vector<double> totals_;
  std::vector<int> marked_stage_;
  std::vector<void*> events_;
  std::vector<std::chrono::steady_clock::time_point> clocks_;
  int marks_ = 0;
  std::int64_t steps_ = 0;
};

}  // namespace fgn
