// What both solvers do to their fluid particles besides the physics: a copy of the state before each
// step (so a failing step can be undone), removal of particles that left the domain, reordering by
// cell (so neighbour gathers stay local), the container's walls kept, and the health check after a
// step. Private to host/.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fgn/context.hpp"
#include "fgn/neighbor_search.hpp"
#include "fgn/particles.hpp"
#include "fgn/scene.hpp"
#include "emitter_schedule.hpp"
#include "fgn/detail/particle_ops.hpp"

namespace fgn {

class FluidBookkeeping {
 public:
  // Particles that left the domain are looked for every this many steps (the search clamps outliers
  // into edge cells, so a few steps outside cost nothing but time).
  static constexpr std::int64_t removal_every = 10;
  // Fluid particles are reordered by cell every this many steps.
  static constexpr std::int64_t reorder_every = 20;

  FluidBookkeeping(Context& ctx, ParticleSet& ps);

  // The scene's emitters and sinks, for a run that starts after `steps_taken` steps (a resumed run
  // has let out the layers due before it). New particles take the ids after the initial state's: the
  // particle set's own count at step 0, the scene's built particles for a resumed run.
  void set_sources(const Scene& scene, std::int64_t steps_taken);

  // Before step `steps` (0-based): removal and reordering when due, the emitters' layers due by
  // the step's start time and the inflow buffer (EmitterSchedule), then the snapshot.
  void begin_step(std::int64_t steps, const Aabb& domain, CellGrid& fluid_grid);
  // The scene's container walls are kept (detail::ContainOp) after each step, when the scene has a
  // static container. Off until called.
  void set_container(const Scene& scene);
  // The walls' keeping of a scene's static container (its particle pointers unset); none when the
  // scene has no container, or a moving one.
  static std::optional<detail::ContainOp> container_walls(const Scene& scene);
  // Enqueues the walls' keeping (when set) and then the health value (largest fluid speed, +inf for
  // non-finite state) into device memory.
  void health_async();
  // Reads it (synchronises). `extra` is a second uint32 the caller had enqueued into extra_slot().
  float read_health(std::uint32_t* extra = nullptr);
  // Particles put back from inside a container wall after the last step.
  std::uint32_t contained_last() const { return contained_last_; }
  std::uint32_t* extra_slot() { return info_.data() + 1; }
  // Throws SimulationError after restoring the snapshot when the step went bad. In guard mode a
  // finite state with particles faster than `limit` is kept, those particles slowed to `limit`.
  void check(float max_speed, float limit, std::int64_t step, float dt, const char* solver);
  void set_guard(bool on) { guard_ = on; }
  bool guard() const { return guard_; }
  // Guard mode: particles slowed in the last check.
  std::uint32_t clamped_last() const { return clamped_last_; }
  void restore();
  // Fluid particles removed since the start: outside the domain or in a sink (drained() of them).
  std::size_t removed() const { return removed_; }
  std::size_t drained() const { return drained_; }
  std::size_t emitted() const { return schedule_ ? schedule_->emitted() : 0; }
  // A run continued from a saved state starts with that state's count.
  void set_removed(std::size_t n) { removed_ = n; }

 private:
  struct Copy {
    Buffer<Vec3> x, u;
    Buffer<float> p, n;
    Buffer<std::uint32_t> id;
    explicit Copy(MemorySpace s) : x(s), u(s), p(s), n(s), id(s) {}
    void resize(std::size_t nf);
  };
  void gather(const std::uint32_t* map, std::size_t count);
  void remove_outside(const Aabb& domain);
  template <class KeepOp>
  std::size_t remove_unkept(const KeepOp& op);  // returns how many were removed
  void emit_due(std::int64_t steps);

  Context& ctx_;
  ParticleSet& ps_;
  Copy snapshot_, scratch_;
  Buffer<std::uint32_t> keep_, slot_, map_, info_;
  std::size_t removed_ = 0, drained_ = 0;
  void force_inflow(std::int64_t steps);
  std::unique_ptr<EmitterSchedule> schedule_;  // null without emitters
  std::vector<Buffer<Vec3>> layers_;           // each emitter's layer, in the context's memory
  std::vector<Sink> sinks_;
  bool guard_ = false;
  std::uint32_t clamped_last_ = 0;
  std::optional<detail::ContainOp> walls_;  // the container's, when they are kept
  std::uint32_t contained_last_ = 0;
};

}  // namespace fgn
