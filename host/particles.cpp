#include "fgn/particles.hpp"

#include <algorithm>
#include <limits>
#include <numeric>

#include "fgn/error.hpp"

namespace fgn {

const char* to_string(ParticleKind k) {
  switch (k) {
    case ParticleKind::fluid: return "fluid";
    case ParticleKind::wall: return "wall";
    case ParticleKind::dummy: return "dummy";
  }
  return "invalid";
}

void HostParticles::reserve(std::size_t n) {
  position.reserve(n);
  velocity.reserve(n);
  kind.reserve(n);
}

void HostParticles::push_back(Vec3 x, Vec3 v, ParticleKind k) {
  position.push_back(x);
  velocity.push_back(v);
  kind.push_back(k);
}

void HostParticles::append(const HostParticles& o) {
  position.insert(position.end(), o.position.begin(), o.position.end());
  velocity.insert(velocity.end(), o.velocity.begin(), o.velocity.end());
  kind.insert(kind.end(), o.kind.begin(), o.kind.end());
}

HostParticles with_fluid(const HostParticles& boundary, Span<const Vec3> x, Span<const Vec3> u) {
  FGN_EXPECTS(x.size() == u.size(), "with_fluid: ", x.size(), " positions but ", u.size(), " velocities");
  HostParticles all;
  all.reserve(boundary.size() + x.size());
  for (std::size_t i = 0; i < boundary.size(); ++i)
    if (boundary.kind[i] != ParticleKind::fluid) all.push_back(boundary.position[i], boundary.velocity[i], boundary.kind[i]);
  for (std::size_t i = 0; i < x.size(); ++i) all.push_back(x[i], u[i], ParticleKind::fluid);
  all.sort_by_kind();
  return all;
}

ParticleCounts HostParticles::counts() const {
  ParticleCounts c;
  for (ParticleKind k : kind) {
    if (k == ParticleKind::fluid) ++c.fluid;
    else if (k == ParticleKind::wall) ++c.wall;
    else ++c.dummy;
  }
  return c;
}

namespace {
int kind_rank(ParticleKind k) {
  switch (k) {
    case ParticleKind::dummy: return 0;
    case ParticleKind::wall: return 1;
    default: return 2;
  }
}
}  // namespace

bool HostParticles::is_sorted_by_kind() const {
  for (std::size_t i = 1; i < kind.size(); ++i)
    if (kind_rank(kind[i - 1]) > kind_rank(kind[i])) return false;
  return true;
}

void HostParticles::sort_by_kind() {
  if (is_sorted_by_kind()) return;
  std::vector<std::size_t> order(size());
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return kind_rank(kind[a]) < kind_rank(kind[b]); });
  HostParticles sorted;
  sorted.reserve(size());
  for (std::size_t i : order) sorted.push_back(position[i], velocity[i], kind[i]);
  *this = std::move(sorted);
}

void HostParticles::bounds(Vec3& lo, Vec3& hi) const {
  if (position.empty()) {
    lo = hi = Vec3{};
    return;
  }
  const float inf = std::numeric_limits<float>::infinity();
  lo = {inf, inf, inf};
  hi = {-inf, -inf, -inf};
  for (const Vec3& p : position) {
    lo = {std::min(lo.x, p.x), std::min(lo.y, p.y), std::min(lo.z, p.z)};
    hi = {std::max(hi.x, p.x), std::max(hi.y, p.y), std::max(hi.z, p.z)};
  }
}

ParticleSet::ParticleSet(MemorySpace space)
    : position(space), velocity(space), kind(space), pressure(space), number_density(space), id(space), space_(space) {}

ParticleSet::ParticleSet(const HostParticles& host, MemorySpace space) : ParticleSet(space) {
  FGN_EXPECTS(host.velocity.size() == host.size() && host.kind.size() == host.size(),
              "particle arrays differ in length (position ", host.size(), ", velocity ", host.velocity.size(),
              ", kind ", host.kind.size(), ")");
  FGN_EXPECTS(host.is_sorted_by_kind(), "particles must be ordered dummy, wall, fluid (call sort_by_kind)");
  FGN_EXPECTS(host.size() < std::numeric_limits<std::uint32_t>::max(), "too many particles (", host.size(),
              "): at most 2^32-2 are supported");
  counts_ = host.counts();
  const std::size_t n = host.size();
  position.copy_from_host(host.position.data(), n);
  velocity.copy_from_host(host.velocity.data(), n);
  kind.copy_from_host(host.kind.data(), n);
  std::vector<float> zeros(n, 0.f);
  pressure.copy_from_host(zeros.data(), n);
  number_density.copy_from_host(zeros.data(), n);
  std::vector<std::uint32_t> ids(n);
  std::iota(ids.begin(), ids.end(), 0u);
  id.copy_from_host(ids.data(), n);
}

ParticleView ParticleSet::view() {
  return {position.view(), velocity.view(), Span<const ParticleKind>(kind.data(), kind.size()),
          pressure.view(), number_density.view(), Span<const std::uint32_t>(id.data(), id.size())};
}

HostParticles ParticleSet::to_host() const {
  HostParticles h;
  h.position = position.to_host();
  h.velocity = velocity.to_host();
  h.kind = kind.to_host();
  return h;
}

ParticleSet ParticleSet::clone(MemorySpace space) const {
  ParticleSet c(space);
  c.counts_ = counts_;
  c.position.copy_from(position);
  c.velocity.copy_from(velocity);
  c.kind.copy_from(kind);
  c.pressure.copy_from(pressure);
  c.number_density.copy_from(number_density);
  c.id.copy_from(id);
  return c;
}

void ParticleSet::truncate_fluid(std::size_t n) {
  FGN_EXPECTS(n <= counts_.fluid, "truncate_fluid: ", n, " exceeds the fluid count ", counts_.fluid);
  counts_.fluid = n;
  const std::size_t total = counts_.total();
  position.resize(total);
  velocity.resize(total);
  kind.resize(total);
  pressure.resize(total);
  number_density.resize(total);
  id.resize(total);
}

void ParticleSet::append_fluid(std::size_t n, detail::StreamHandle stream) {
  counts_.fluid += n;
  const std::size_t total = counts_.total();
  position.resize_preserve(total, stream);
  velocity.resize_preserve(total, stream);
  kind.resize_preserve(total, stream);
  pressure.resize_preserve(total, stream);
  number_density.resize_preserve(total, stream);
  id.resize_preserve(total, stream);
}

}  // namespace fgn
