#include "fgn/timer.hpp"

#include "fgn/error.hpp"

namespace fgn {

namespace {
constexpr int max_marks = 64;
}

StageTimer::StageTimer(Context& ctx, std::vector<std::string> stage_names)
    : ctx_(ctx), names_(std::move(stage_names)), totals_(names_.size(), 0.0), marked_stage_(max_marks, 0) {
  if (ctx_.is_cuda()) {
    events_.reserve(max_marks + 1);
    for (int i = 0; i <= max_marks; ++i) events_.push_back(detail::cuda::event_create());
  } else {
    clocks_.resize(max_marks + 1);
  }
}

StageTimer::~StageTimer() {
  for (void* e : events_) detail::cuda::event_destroy(e);
}

void StageTimer::begin_step() {
  marks_ = 0;
  if (ctx_.is_cuda()) {
    detail::cuda::event_record(events_[0], ctx_.stream());
  } else {
    clocks_[0] = std::chrono::steady_clock::now();
  }
}

void StageTimer::mark(int stage) {
  FGN_EXPECTS(stage >= 0 && stage < num_stages(), "StageTimer: no stage ", stage);
  FGN_EXPECTS(marks_ < max_marks, "StageTimer: more than ", max_marks, " marks in one step");
  marked_stage_[marks_] = stage;
  ++marks_;
  if (ctx_.is_cuda()) {
    detail::cuda::event_record(events_[marks_], ctx_.stream());
  } else {
    clocks_[marks_] = std::chrono::steady_clock::now();
  }
}

void StageTimer::end_step() {
  for (int k = 1; k <= marks_; ++k) {
    double ms;
    if (ctx_.is_cuda()) {
      ms = detail::cuda::event_elapsed_ms(events_[k - 1], events_[k]);
    } else {
      ms = std::chrono::duration<double, std::milli>(clocks_[k] - clocks_[k - 1]).count();
    }
    totals_[marked_stage_[k - 1]] += ms;
  }
  marks_ = 0;
  ++steps_;
}

double StageTimer::step_total_ms() const {
  double t = 0;
  for (double x : totals_) t += x;
  return steps_ > 0 ? t / static_cast<double>(steps_) : 0.0;
}

void StageTimer::reset() {
  for (double& t : totals_) t = 0.0;
  steps_ = 0;
  marks_ = 0;
}

}  // namespace fgn
