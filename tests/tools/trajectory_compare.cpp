// Helper of the checkpoint kill and MPI tests (tests/cli): compares two trajectories.
//
//   fgn_test_trajectory_compare RUN.h5 REFERENCE.h5
//       Exit 0 when RUN opens, holds the same frames as REFERENCE (the same steps, in order) and every
//       frame equals the reference's byte for byte (positions, velocities, pressures, number
//       densities, ids, a moving boundary's positions); otherwise exit 1 with the first difference on
//       stderr (2 for bad usage or an unreadable file).
//   fgn_test_trajectory_compare --by-id TOLERANCE RUN.h5 REFERENCE.h5
//       The same frames with the same particle ids (in any order), positions within TOLERANCE m, and
//       a moving boundary's positions equal byte for byte.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <cstring>
#include <exception>
#include <string>
#include <vector>

#include "fgn/trajectory.hpp"

namespace {

template <class T>
bool same_bytes(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

}  // namespace

// Frames matched by particle id, positions within `tolerance`.
int compare_by_id(const fgn::TrajectoryReader& run, const fgn::TrajectoryReader& ref, double tolerance) {
  if (run.num_frames() != ref.num_frames()) {
    std::fprintf(stderr, "%zu frames against %zu\n", run.num_frames(), ref.num_frames());
    return 1;
  }
  double worst = 0;
  for (std::size_t k = 0; k < run.num_frames(); ++k) {
    const fgn::TrajectoryFrame a = run.read_frame(k), b = ref.read_frame(k);
    if (a.step != b.step || a.size() != b.size()) {
      std::fprintf(stderr, "frame %zu: step %lld with %zu particles against step %lld with %zu\n", k,
                   static_cast<long long>(a.step), a.size(), static_cast<long long>(b.step), b.size());
      return 1;
    }
    std::map<std::uint32_t, fgn::Vec3> at;
    for (std::size_t i = 0; i < b.size(); ++i) at[b.id[i]] = b.position[i];
    for (std::size_t i = 0; i < a.size(); ++i) {
      const auto it = at.find(a.id[i]);
      if (it == at.end()) {
        std::fprintf(stderr, "frame %zu: particle %u is not in the reference (or twice in the run)\n", k, a.id[i]);
        return 1;
      }
      const fgn::Vec3 d = a.position[i] - it->second;
      worst = std::max(worst, std::sqrt(static_cast<double>(d.x * d.x + d.y * d.y + d.z * d.z)));
      at.erase(it);
    }
    if (worst > tolerance) {
      std::fprintf(stderr, "frame %zu: positions differ by %g m, more than %g\n", k, worst, tolerance);
      return 1;
    }
    if (!same_bytes(a.boundary_position, b.boundary_position)) {
      std::fprintf(stderr, "frame %zu: the boundary positions differ (%zu and %zu particles)\n", k,
                   a.boundary_position.size(), b.boundary_position.size());
      return 1;
    }
  }
  std::printf("%zu frames equal by id (positions within %g m)\n", run.num_frames(), worst);
  return 0;
}

int main(int argc, char** argv) {
  if (argc == 5 && std::strcmp(argv[1], "--by-id") == 0) {
    try {
      const fgn::TrajectoryReader run(argv[3]), ref(argv[4]);
      return compare_by_id(run, ref, std::atof(argv[2]));
    } catch (const std::exception& e) {
      std::fprintf(stderr, "%s\n", e.what());
      return 2;
    }
  }
  if (argc != 3) {
    std::fprintf(stderr, "usage: fgn_test_trajectory_compare [--by-id TOLERANCE] RUN.h5 REFERENCE.h5\n");
    return 2;
  }
  try {
    const fgn::TrajectoryReader run(argv[1]), ref(argv[2]);
    if (run.num_frames() != ref.num_frames()) {
      std::fprintf(stderr, "%s has %zu frames, %s %zu\n", argv[1], run.num_frames(), argv[2], ref.num_frames());
      return 1;
    }
    for (std::size_t k = 0; k < run.num_frames(); ++k) {
      const fgn::TrajectoryFrame a = run.read_frame(k), b = ref.read_frame(k);
      const char* what = a.step != b.step                               ? "step"
                         : a.time != b.time                             ? "time"
                         : !same_bytes(a.position, b.position)          ? "positions"
                         : !same_bytes(a.velocity, b.velocity)          ? "velocities"
                         : !same_bytes(a.pressure, b.pressure)          ? "pressures"
                         : !same_bytes(a.number_density, b.number_density) ? "number densities"
                         : !same_bytes(a.id, b.id)                      ? "ids"
                         : !same_bytes(a.boundary_position, b.boundary_position) ? "boundary positions"
                                                                        : nullptr;
      if (what) {
        std::fprintf(stderr, "frame %zu (step %lld in %s, %lld in %s): the %s differ\n", k,
                     static_cast<long long>(a.step), argv[1], static_cast<long long>(b.step), argv[2], what);
        return 1;
      }
    }
    std::printf("%zu frames equal\n", run.num_frames());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 2;
  }
}
