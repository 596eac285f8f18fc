#include "fgn/label_recorder.hpp"

#include "fgn/error.hpp"

namespace fgn {

namespace {
// Copies count elements starting at `first` from a buffer of any memory space into a host vector.
template <class T>
void copy_out(const Buffer<T>& src, std::size_t first, std::size_t count, std::vector<T>& dst) {
  dst.resize(count);
  if (count > 0)
    detail::copy_bytes(dst.data(), MemorySpace::host, src.data() + first, src.space(), count * sizeof(T));
}
template <class T>
void copy_out(Span<const T> src, MemorySpace space, std::vector<T>& dst) {
  dst.resize(src.size());
  if (!src.empty()) detail::copy_bytes(dst.data(), MemorySpace::host, src.data(), space, src.size() * sizeof(T));
}
}  // namespace

LabelRecorder::LabelRecorder(float surface_beta, double n0, std::int64_t every, Sink sink)
    : threshold_(static_cast<float>(surface_beta * n0)), every_(every), sink_(std::move(sink)) {
  FGN_EXPECTS(every_ >= 1, "label recorder: every must be at least 1, got ", every_);
}

void LabelRecorder::on_advection(std::int64_t step, const ParticleSet& s, Span<const Vec3> a_adv) {
  if (!wanted(step)) return;
  frame_ = LabelFrame{};
  frame_.step = step;
  const std::size_t first = s.fluid_begin(), n = s.fluid_count();
  copy_out(s.id, first, n, frame_.id);
  copy_out(s.position, first, n, frame_.x);
  copy_out(s.velocity, first, n, frame_.v);
  copy_out(a_adv, s.space(), frame_.a_adv);
}

void LabelRecorder::on_collision(std::int64_t step, const ParticleSet& s, Span<const Vec3> dv) {
  if (!wanted(step)) return;
  copy_out(dv, s.space(), frame_.dv);
}

void LabelRecorder::on_pressure(std::int64_t step, const ParticleSet& s, Span<const double> solution) {
  if (!wanted(step)) return;
  const std::size_t first = s.fluid_begin(), n = s.fluid_count();
  const std::size_t w0 = s.dummy_count(), nw = s.counts().wall;
  FGN_EXPECTS(solution.size() == s.size() - w0, "label recorder: ", solution.size(), " pressure rows for ",
              s.size() - w0, " solver particles");
  std::vector<double> sol;
  copy_out(solution, s.space(), sol);
  copy_out(s.number_density, first, n, frame_.n_star);
  frame_.p.resize(n);
  for (std::size_t i = 0; i < n; ++i) frame_.p[i] = static_cast<float>(sol[first - w0 + i]);
  // Walls below the free surface are the pressure net's other nodes.
  std::vector<float> wn;
  copy_out(s.number_density, w0, nw, wn);
  for (std::size_t k = 0; k < nw; ++k) {
    if (wn[k] < threshold_) continue;
    frame_.wall_index.push_back(static_cast<std::uint32_t>(w0 + k));
    frame_.wall_n_star.push_back(wn[k]);
    frame_.wall_p.push_back(static_cast<float>(sol[k]));
  }
  sink_(frame_);
  ++frames_;
}

}  // namespace fgn
