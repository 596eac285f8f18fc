// Helper of the checkpoint kill test (tests/cli/checkpoint_kill.sh): compares two trajectories.
//
//   fgn_test_trajectory_compare RUN.h5 REFERENCE.h5
//       Exit 0 when RUN opens, holds the same frames as REFERENCE (the same steps, in order) and every
//       frame equals the reference's byte for byte (positions, velocities, pressures, number
//       densities, ids); otherwise exit 1 with the first difference on stderr (2 for bad usage or an
//       unreadable file).
#include <cstdio>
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

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: fgn_test_trajectory_compare RUN.h5 REFERENCE.h5\n");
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
