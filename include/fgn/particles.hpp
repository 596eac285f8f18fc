// Particle state as a structure of arrays, on either backend.
//
// Order convention (every ParticleSet and HostParticles handed to a solver): dummy particles first,
// then wall particles, then fluid particles — the order of the reference scene files. Boundary
// particles thus occupy [0, boundary_count) and fluid [fluid_begin, size); "every particle that is
// not dummy" (the centres of the number density and of the pressure equation) is the contiguous
// suffix [dummy_count, size); fluid particles can be removed or added at the end without moving the
// static boundary.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "fgn/buffer.hpp"
#include "fgn/span.hpp"
#include "fgn/vec3.hpp"

namespace fgn {

// Values as in the reference scene files (ptype 1 fluid, 2 wall, 3 dummy).
enum class ParticleKind : std::uint8_t { fluid = 1, wall = 2, dummy = 3 };

const char* to_string(ParticleKind k);
inline bool is_valid_kind(std::uint8_t v) { return v >= 1 && v <= 3; }

struct ParticleCounts {
  std::size_t fluid = 0, wall = 0, dummy = 0;
  std::size_t total() const { return fluid + wall + dummy; }
  std::size_t boundary() const { return wall + dummy; }
};

// Particles on the host, as built from a scene or read from a file.
struct HostParticles {
  std::vector<Vec3> position;
  std::vector<Vec3> velocity;
  std::vector<ParticleKind> kind;

  std::size_t size() const { return position.size(); }
  void reserve(std::size_t n);
  void push_back(Vec3 x, Vec3 v, ParticleKind k);
  void append(const HostParticles& other);
  ParticleCounts counts() const;
  // Stable reorder into the convention above (dummy, wall, fluid).
  void sort_by_kind();
  bool is_sorted_by_kind() const;
  // Axis-aligned bounding box of all particles (zero box when empty).
  void bounds(Vec3& lo, Vec3& hi) const;
};

// The wall and dummy particles of `boundary` (its fluid ones left out) followed by fluid particles at
// x with velocities u, ordered dummy, wall, fluid: a run's state from its stored parts.
HostParticles with_fluid(const HostParticles& boundary, Span<const Vec3> x, Span<const Vec3> u);

// Views of a ParticleSet's arrays, for kernels and CPU loops.
struct ParticleView {
  Span<Vec3> position;
  Span<Vec3> velocity;
  Span<const ParticleKind> kind;
  Span<float> pressure;
  Span<float> number_density;
  Span<const std::uint32_t> id;
};

// Particle state on one memory space.
class ParticleSet {
 public:
  explicit ParticleSet(MemorySpace space = MemorySpace::host);
  // Uploads host particles (which must be in dummy, wall, fluid order; throws fgn::Error otherwise).
  ParticleSet(const HostParticles& host, MemorySpace space);

  ParticleSet(ParticleSet&&) noexcept = default;
  ParticleSet& operator=(ParticleSet&&) noexcept = default;

  MemorySpace space() const { return space_; }
  std::size_t size() const { return counts_.total(); }
  const ParticleCounts& counts() const { return counts_; }
  std::size_t dummy_count() const { return counts_.dummy; }
  std::size_t boundary_count() const { return counts_.boundary(); }
  std::size_t fluid_begin() const { return counts_.boundary(); }
  std::size_t fluid_count() const { return counts_.fluid; }

  ParticleView view();

  // Copies position, velocity and kind back to the host.
  HostParticles to_host() const;
  ParticleSet clone(MemorySpace space) const;

  // Keeps only the first n fluid particles (the boundary is untouched).
  void truncate_fluid(std::size_t n);
  // Adds n fluid rows after the last (contents unset: the caller fills them); existing rows are kept.
  void append_fluid(std::size_t n, detail::StreamHandle stream = nullptr);

  // Per-particle state. Sizes always equal size().
  Buffer<Vec3> position;
  Buffer<Vec3> velocity;
  Buffer<ParticleKind> kind;
  Buffer<float> pressure;        // Pa
  Buffer<float> number_density;  // MPS number density n (dimensionless)
  Buffer<std::uint32_t> id;      // persistent particle id (its index in the initial state)

 private:
  MemorySpace space_;
  ParticleCounts counts_;
};

}  // namespace fgn
