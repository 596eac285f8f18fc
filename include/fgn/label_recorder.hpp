// Captures the training labels of MPS steps (DESIGN.md §3) into LabelFrames: attach to an MpsSolver
// with set_observer, and every `every`-th step's labels are handed to a callback (e.g. a DatasetWriter).
#pragma once

#include <cstdint>
#include <functional>

#include "fgn/dataset.hpp"
#include "fgn/mps.hpp"

namespace fgn {

class LabelRecorder : public MpsObserver {
 public:
  using Sink = std::function<void(const LabelFrame&)>;
  // Records the steps s with s % every == 0 (s counts the steps taken before the labelled one).
  LabelRecorder(float surface_beta, double n0, std::int64_t every, Sink sink);

  void on_advection(std::int64_t step, const ParticleSet& state, Span<const Vec3> a_adv) override;
  void on_collision(std::int64_t step, const ParticleSet& state, Span<const Vec3> dv) override;
  void on_pressure(std::int64_t step, const ParticleSet& state, Span<const double> solution) override;

  std::int64_t frames_recorded() const { return frames_; }

 private:
  bool wanted(std::int64_t step) const { return step % every_ == 0; }
  float threshold_;  // β n0: walls with n* at or above carry pressure
  std::int64_t every_;
  Sink sink_;
  LabelFrame frame_;
  std::int64_t frames_ = 0;
};

}  // namespace fgn
