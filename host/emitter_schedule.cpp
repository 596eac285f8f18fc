#include "emitter_schedule.hpp"

#include "fgn/error.hpp"

namespace fgn {

EmitterSchedule::EmitterSchedule(const Scene& scene, std::size_t first_id, std::int64_t steps_taken)
    : l0_(scene.physics.l0), dt_(scene.physics.dt), next_id_(first_id) {
  FGN_EXPECTS(scene.emitters.size() * buffer_layers <= detail::ForceInflowOp::max_layers, "at most ",
              detail::ForceInflowOp::max_layers / buffer_layers, " emitters");
  for (const Emitter& e : scene.emitters) sources_.push_back({e, emitter_layer(e, l0_), {}});
  for (std::int64_t step = 0; step < steps_taken; ++step) advance(step);
}

std::vector<EmitterSchedule::Release> EmitterSchedule::advance(std::int64_t steps) {
  std::vector<Release> out;
  const double t = static_cast<double>(steps) * dt_, t_prev = static_cast<double>(steps - 1) * dt_;
  for (std::size_t s = 0; s < sources_.size(); ++s) {
    Source& src = sources_[s];
    const double per_layer = static_cast<double>(l0_) / static_cast<double>(norm(src.emitter.velocity));
    const std::int64_t before = steps > 0 ? emitter_layers_by(src.emitter, l0_, t_prev) : 0;
    const std::int64_t now = emitter_layers_by(src.emitter, l0_, t);
    for (std::int64_t k = before; k < now; ++k) {
      const double t_k = src.emitter.start + static_cast<double>(k) * per_layer;
      out.push_back({s, static_cast<std::uint32_t>(next_id_), static_cast<float>(t - t_k) * src.emitter.velocity});
      src.recent.push_back({static_cast<std::uint32_t>(next_id_), t_k});
      if (src.recent.size() > static_cast<std::size_t>(buffer_layers)) src.recent.erase(src.recent.begin());
      next_id_ += src.layer.size();
      emitted_ += src.layer.size();
    }
  }
  return out;
}

detail::ForceInflowOp EmitterSchedule::inflow(std::int64_t steps, const std::vector<const Vec3*>& layers) const {
  FGN_EXPECTS(layers.size() == sources_.size(), "EmitterSchedule::inflow: ", layers.size(), " layers for ",
              sources_.size(), " emitters");
  detail::ForceInflowOp op{};
  const double t = static_cast<double>(steps) * dt_;
  for (std::size_t s = 0; s < sources_.size(); ++s)
    for (const Layer& l : sources_[s].recent) {
      op.id0[op.layers] = l.id0;
      op.count[op.layers] = static_cast<std::uint32_t>(sources_[s].layer.size());
      op.layer[op.layers] = layers[s];
      op.shift[op.layers] = static_cast<float>(t - l.time) * sources_[s].emitter.velocity;
      op.v[op.layers] = sources_[s].emitter.velocity;
      ++op.layers;
    }
  return op;
}

}  // namespace fgn
