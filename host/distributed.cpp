// Slab decomposition, migration and ghosts (include/fgn/distributed.hpp); the transport is the
// Communicator's (host/communicator_mpi.cpp or host/communicator_serial.cpp).
#include "fgn/distributed.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "fgn/error.hpp"

namespace fgn::dist {
namespace {

void append(std::vector<std::uint8_t>& bytes, const Particle& p) {
  const std::size_t at = bytes.size();
  bytes.resize(at + sizeof(Particle));
  std::memcpy(bytes.data() + at, &p, sizeof(Particle));
}

void unpack(const std::vector<std::uint8_t>& bytes, std::vector<Particle>& out) {
  FGN_EXPECTS(bytes.size() % sizeof(Particle) == 0, "distributed: a message of ", bytes.size(),
              " bytes is not a whole number of particles");
  const std::size_t n = bytes.size() / sizeof(Particle);
  const std::size_t at = out.size();
  out.resize(at + n);
  if (n > 0) std::memcpy(out.data() + at, bytes.data(), bytes.size());
}

}  // namespace

int SlabDecomposition::owner(Vec3 x) const {
  const float c = axis_coordinate(x, axis);
  // The last cut ≤ c among cuts[1 .. ranks−1] (NaN goes to rank 0).
  const auto it = std::upper_bound(cuts.begin() + 1, cuts.end() - 1, c);
  return static_cast<int>(it - (cuts.begin() + 1));
}

SlabDecomposition SlabDecomposition::balanced(const Communicator& comm, Span<const Vec3> local, int axis) {
  FGN_EXPECTS(axis >= 0 && axis < 3, "distributed: slab axis must be 0, 1 or 2, got ", axis);
  SlabDecomposition s;
  s.axis = axis;
  const int n = comm.size();
  const float inf = std::numeric_limits<float>::infinity();
  s.cuts.assign(static_cast<std::size_t>(n) + 1, inf);
  s.cuts[0] = -inf;
  double lo = inf, hi = -inf;
  for (const Vec3& x : local) {
    const double c = axis_coordinate(x, axis);
    if (!std::isfinite(c)) continue;
    lo = std::min(lo, c);
    hi = std::max(hi, c);
  }
  lo = -comm.max(-lo);
  hi = comm.max(hi);
  if (!(lo <= hi)) {  // no particles anywhere: everything to the last rank
    return s;
  }
  const double width = std::max(hi - lo, 1e-30);
  const std::size_t bins = histogram_bins;
  std::vector<std::uint64_t> count(bins, 0);
  const auto bin_of = [&](double c) {
    return std::min(bins - 1, static_cast<std::size_t>(std::max(0.0, (c - lo) / width * static_cast<double>(bins))));
  };
  for (const Vec3& x : local) {
    const double c = axis_coordinate(x, axis);
    if (std::isfinite(c)) ++count[bin_of(c)];
  }
  count = comm.sum(count);
  std::uint64_t total = 0;
  for (std::uint64_t c : count) total += c;
  // Cut r at the first bin edge where the cumulative count reaches r·total/n.
  std::uint64_t below = 0;
  std::size_t b = 0;
  for (int r = 1; r < n; ++r) {
    const double target = static_cast<double>(total) * r / n;
    while (b < bins && static_cast<double>(below + count[b]) <= target) below += count[b++];
    // Edge b, or the next one when that takes the cut closer to the target.
    if (b < bins && static_cast<double>(below + count[b]) - target < target - static_cast<double>(below)) below += count[b++];
    s.cuts[static_cast<std::size_t>(r)] = static_cast<float>(lo + width * static_cast<double>(b) / static_cast<double>(bins));
  }
  // Cuts must not decrease (equal cuts leave a rank an empty slab).
  for (int r = 2; r < n; ++r) s.cuts[static_cast<std::size_t>(r)] = std::max(s.cuts[static_cast<std::size_t>(r)], s.cuts[static_cast<std::size_t>(r) - 1]);
  return s;
}

void migrate(const Communicator& comm, const SlabDecomposition& slabs, std::vector<Particle>& owned) {
  FGN_EXPECTS(slabs.ranks() == comm.size(), "distributed: ", slabs.ranks(), " slabs for ", comm.size(), " ranks");
  std::vector<std::vector<std::uint8_t>> send(static_cast<std::size_t>(comm.size()));
  std::size_t kept = 0;
  for (const Particle& p : owned) {
    const int r = slabs.owner(p.x);
    if (r == comm.rank()) {
      owned[kept++] = p;
    } else {
      append(send[static_cast<std::size_t>(r)], p);
    }
  }
  owned.resize(kept);
  const auto received = comm.exchange(send);
  for (const auto& bytes : received) unpack(bytes, owned);
}

std::vector<Particle> gather_ghosts(const Communicator& comm, const SlabDecomposition& slabs,
                                    const std::vector<Particle>& owned, float width, std::vector<int>* source) {
  FGN_EXPECTS(slabs.ranks() == comm.size(), "distributed: ", slabs.ranks(), " slabs for ", comm.size(), " ranks");
  FGN_EXPECTS(width >= 0.f, "distributed: ghost width must not be negative, got ", width);
  std::vector<std::vector<std::uint8_t>> send(static_cast<std::size_t>(comm.size()));
  for (const Particle& p : owned) {
    const float c = axis_coordinate(p.x, slabs.axis);
    // Every other rank whose slab lies within `width`: [lo − width, hi + width) holds c.
    for (int r = 0; r < comm.size(); ++r) {
      if (r == comm.rank()) continue;
      if (c >= slabs.lo(r) - width && c < slabs.hi(r) + width) append(send[static_cast<std::size_t>(r)], p);
    }
  }
  std::vector<Particle> ghosts;
  if (source) source->clear();
  const auto received = comm.exchange(send);
  for (std::size_t r = 0; r < received.size(); ++r) {
    unpack(received[r], ghosts);
    if (source) source->resize(ghosts.size(), static_cast<int>(r));
  }
  return ghosts;
}

}  // namespace fgn::dist
