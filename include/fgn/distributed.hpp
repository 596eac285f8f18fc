// Domain decomposition over MPI ranks (docs/distributed.md): the communicator, slabs along one axis
// balanced on the particle distribution, migration of particles to the rank that owns their
// position, and ghost copies of the particles near a rank's slab. MPI itself (mpi.h) appears only in
// host/communicator_mpi.cpp; a build without MPI has a one-rank communicator with the same interface,
// so everything here runs (as one rank) everywhere.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "fgn/span.hpp"
#include "fgn/vec3.hpp"

namespace fgn::dist {

// Whether this build has MPI.
bool mpi_available();

class Communicator {
 public:
  // All processes of the run (MPI_COMM_WORLD; one rank without MPI or outside mpirun). MPI must have
  // been initialised (dist::Environment) when the build has it.
  static Communicator world();
  int rank() const { return rank_; }
  int size() const { return size_; }

  double sum(double v) const;
  std::uint64_t sum(std::uint64_t v) const;
  double max(double v) const;
  // The element-wise sum over ranks (every rank passes the same length).
  std::vector<std::uint64_t> sum(const std::vector<std::uint64_t>& v) const;
  // Personalised all-to-all: send[r] goes to rank r; returns what each rank sent here, by rank.
  std::vector<std::vector<std::uint8_t>> exchange(const std::vector<std::vector<std::uint8_t>>& send) const;
  void barrier() const;
  // Ends every process of the run with `code` (MPI_Abort): the way out of an error on some ranks
  // only, which would otherwise leave the others waiting in a collective.
  [[noreturn]] void abort(int code) const;

 private:
  Communicator(int rank, int size) : rank_(rank), size_(size) {}
  int rank_ = 0, size_ = 1;
};

// MPI initialisation for the life of a process (MPI_Init_thread, MPI_Finalize) when it was started by
// an MPI launcher (mpirun sets OMPI_COMM_WORLD_SIZE, PMI_SIZE or PMIX_RANK); nothing otherwise or
// without MPI, so a plain run never starts MPI.
class Environment {
 public:
  Environment(int& argc, char**& argv);
  ~Environment();
  Environment(const Environment&) = delete;
  Environment& operator=(const Environment&) = delete;
};

// The coordinate of x along axis 0, 1 or 2 (x, y, z): where a slab along that axis holds it.
inline float axis_coordinate(Vec3 x, int axis) { return axis == 0 ? x.x : axis == 1 ? x.y : x.z; }

// What a distributed step reports of the fluid (the MPS solver's stats add the pressure solve's).
struct StepStats {
  std::int64_t step = 0;
  float max_speed = 0;          // over every rank's fluid
  std::uint64_t fluid = 0;      // every rank's
  std::uint64_t removed = 0;    // left the domain or drained, every rank's
  std::uint64_t drained = 0;    // of the removed, those taken out by sinks
  std::uint64_t emitted = 0;    // let in by emitters since the start
  std::uint64_t clamped = 0;    // guard mode: particles slowed to solver.max_speed after this step
  std::uint64_t contained = 0;  // particles put back from inside a container wall after this step
  std::uint64_t rebalances = 0; // of the slabs, since the solver was made (its first included)
};

// One particle as it travels between ranks.
struct Particle {
  Vec3 x, u;
  float pressure = 0, number_density = 0;
  std::uint32_t id = 0;
};

// Slabs along `axis`: rank r owns coordinates in [cuts[r], cuts[r + 1]); cuts[0] = −∞ and
// cuts[size] = +∞, so every position has an owner.
struct SlabDecomposition {
  int axis = 0;
  std::vector<float> cuts;
  int ranks() const { return static_cast<int>(cuts.size()) - 1; }
  int owner(Vec3 x) const;
  float lo(int r) const { return cuts[static_cast<std::size_t>(r)]; }
  float hi(int r) const { return cuts[static_cast<std::size_t>(r) + 1]; }

  // Cuts at the quantiles of all ranks' positions along `axis`, so that each rank owns an equal share
  // to within the particles of one histogram bin (1/65536 of the extent); collective. The traffic is
  // the histogram, not the particles.
  static constexpr std::size_t histogram_bins = 65536;
  static SlabDecomposition balanced(const Communicator& comm, Span<const Vec3> local, int axis);
};

// Sends every particle of `owned` that lies outside this rank's slab to its owner and appends those
// that arrive; collective. The particles kept stay in their order, the arrivals follow by rank.
void migrate(const Communicator& comm, const SlabDecomposition& slabs, std::vector<Particle>& owned);

// Copies of the other ranks' particles within `width` of this rank's slab (along the slab axis),
// in rank order; collective. `source` (optional) receives each ghost's rank.
std::vector<Particle> gather_ghosts(const Communicator& comm, const SlabDecomposition& slabs,
                                    const std::vector<Particle>& owned, float width, std::vector<int>* source = nullptr);

}  // namespace fgn::dist
