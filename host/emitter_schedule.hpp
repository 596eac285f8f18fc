// The emitters' schedule (docs/scene_format.md, "Emitters and sinks"): which layers leave at a step,
// where they are and which ids they take, and the inflow buffer (each emitter's newest layers, moved
// at its velocity: a piston the fluid ahead cannot push back). Host bookkeeping only: the single-
// process FluidBookkeeping (either backend) and the distributed solvers put the particles in place.
// Private to host/.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "fgn/detail/particle_ops.hpp"
#include "fgn/scene.hpp"
#include "fgn/vec3.hpp"

namespace fgn {

class EmitterSchedule {
 public:
  static constexpr int buffer_layers = 3;  // layers of each emitter in the inflow buffer

  // The emitters of `scene`; new particles take the ids from `first_id` on. A run that starts after
  // `steps_taken` steps has let out the layers due before it: the schedule replays them (ids and
  // the inflow buffer).
  EmitterSchedule(const Scene& scene, std::size_t first_id, std::int64_t steps_taken);

  bool empty() const { return sources_.empty(); }
  std::size_t sources() const { return sources_.size(); }
  const std::vector<Vec3>& layer(std::size_t s) const { return sources_[s].layer; }  // in the emitter's plane
  Vec3 velocity(std::size_t s) const { return sources_[s].emitter.velocity; }

  // A layer let out at a step: source s's layer moved by `shift`, at the emitter's velocity, ids
  // id0, id0 + 1, … in the layer's order (detail::EmitOp).
  struct Release {
    std::size_t source;
    std::uint32_t id0;
    Vec3 shift;
  };
  // The layers due by the start of step `steps` (0-based; each step once, in order): layer k of an
  // emitter leaves its plane at t_k = start + k l0/|v| and at the step's start time t is (t − t_k)|v|
  // downstream, so the layers due within one step are spaced l0 apart as the inflow is.
  std::vector<Release> advance(std::int64_t steps);
  // The inflow buffer at step `steps` (after advance): detail::ForceInflowOp with its layers; the
  // caller sets the particle arrays and gives each source's layer positions in its memory space.
  detail::ForceInflowOp inflow(std::int64_t steps, const std::vector<const Vec3*>& layers) const;
  // Particles let out since the start of the run (a resumed run's replay included).
  std::size_t emitted() const { return emitted_; }

 private:
  struct Layer {
    std::uint32_t id0;  // ids id0 … id0 + layer size − 1
    double time;        // when it left the emitter's plane
  };
  struct Source {
    Emitter emitter;
    std::vector<Vec3> layer;
    std::vector<Layer> recent;  // the inflow buffer: the newest layers, oldest first
  };
  std::vector<Source> sources_;
  float l0_ = 0, dt_ = 0;
  std::size_t next_id_ = 0, emitted_ = 0;
};

}  // namespace fgn
