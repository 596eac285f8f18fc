// Prescribed rigid motion (include/fgn/motion.hpp).
#include "fgn/motion.hpp"

#include <algorithm>
#include <cmath>

namespace fgn {
namespace {

constexpr double pi = 3.14159265358979323846;

struct Translation {
  std::array<double, 3> d{}, v{};
};

Translation translation_at(const Motion& m, double t) {
  Translation out;
  switch (m.translation) {
    case Motion::Translation::none: break;
    case Motion::Translation::path: {
      const auto& p = m.path;
      if (p.empty() || t < p.front()[0]) break;
      if (t >= p.back()[0]) {
        out.d = {p.back()[1], p.back()[2], p.back()[3]};
        break;
      }
      // The segment [t_k, t_k+1) holding t.
      const auto next = std::upper_bound(p.begin(), p.end(), t, [](double a, const auto& k) { return a < k[0]; });
      const auto& b = *next;
      const auto& a = *(next - 1);
      const double s = (t - a[0]) / (b[0] - a[0]);
      for (int c = 0; c < 3; ++c) {
        out.d[c] = a[c + 1] + s * (b[c + 1] - a[c + 1]);
        out.v[c] = (b[c + 1] - a[c + 1]) / (b[0] - a[0]);
      }
      break;
    }
    case Motion::Translation::oscillation: {
      if (t <= m.start) break;
      const bool running = t < m.end;
      const double phase = 2 * pi * (std::min(t, m.end) - m.start) / m.period;
      for (int c = 0; c < 3; ++c) {
        out.d[c] = m.amplitude[c] * std::sin(phase);
        out.v[c] = running ? m.amplitude[c] * (2 * pi / m.period) * std::cos(phase) : 0.0;
      }
      break;
    }
  }
  return out;
}

// Rotation angle (rad) and rate (rad/s) at t.
void angle_at(const Motion& m, double t, double& theta, double& rate) {
  theta = rate = 0;
  if (m.rotation == Motion::Rotation::none || t <= m.start) return;
  const bool running = t < m.end;
  const double tau = std::min(t, m.end) - m.start;
  if (m.rotation == Motion::Rotation::steady) {
    theta = m.angular_velocity * tau;
    rate = running ? m.angular_velocity : 0.0;
  } else {
    const double amp = m.amplitude_deg * pi / 180, w = 2 * pi / m.rotation_period;
    theta = amp * std::sin(w * tau);
    rate = running ? amp * w * std::cos(w * tau) : 0.0;
  }
}

Vec3 to_vec3(const std::array<double, 3>& a) {
  return {static_cast<float>(a[0]), static_cast<float>(a[1]), static_cast<float>(a[2])};
}

}  // namespace

RigidPose motion_pose(const Motion& m, double t) {
  RigidPose pose;
  const Translation tr = translation_at(m, t);
  pose.offset = to_vec3(tr.d);
  pose.velocity = to_vec3(tr.v);
  if (m.rotation == Motion::Rotation::none) return pose;
  double theta = 0, rate = 0;
  angle_at(m, t, theta, rate);
  // Rodrigues: R = cos θ I + sin θ [a]× + (1 − cos θ) a aᵀ.
  const auto& a = m.axis;
  const double c = std::cos(theta), s = std::sin(theta), k = 1 - c;
  const double r[9] = {c + k * a[0] * a[0],        k * a[0] * a[1] - s * a[2], k * a[0] * a[2] + s * a[1],
                       k * a[1] * a[0] + s * a[2], c + k * a[1] * a[1],        k * a[1] * a[2] - s * a[0],
                       k * a[2] * a[0] - s * a[1], k * a[2] * a[1] + s * a[0], c + k * a[2] * a[2]};
  for (int i = 0; i < 9; ++i) pose.rotation[i] = static_cast<float>(r[i]);
  pose.pivot = to_vec3(m.pivot);
  pose.angular_velocity = to_vec3({rate * a[0], rate * a[1], rate * a[2]});
  return pose;
}

void swept_bounds(const Motion& m, Vec3& lo, Vec3& hi) {
  std::array<double, 3> l{lo.x, lo.y, lo.z}, h{hi.x, hi.y, hi.z};
  if (m.rotation != Motion::Rotation::none) {
    // Each corner travels on a circle about the axis: centre o, radius ρ, extent ρ √(1 − a_i²).
    std::array<double, 3> rl{1e300, 1e300, 1e300}, rh{-1e300, -1e300, -1e300};
    const auto& a = m.axis;
    for (int corner = 0; corner < 8; ++corner) {
      const std::array<double, 3> p{(corner & 1) ? h[0] : l[0], (corner & 2) ? h[1] : l[1], (corner & 4) ? h[2] : l[2]};
      double along = 0;
      for (int i = 0; i < 3; ++i) along += (p[i] - m.pivot[i]) * a[i];
      double rho2 = 0;
      std::array<double, 3> o{};
      for (int i = 0; i < 3; ++i) {
        o[i] = m.pivot[i] + along * a[i];
        rho2 += (p[i] - o[i]) * (p[i] - o[i]);
      }
      for (int i = 0; i < 3; ++i) {
        const double e = std::sqrt(rho2 * std::max(0.0, 1 - a[i] * a[i]));
        rl[i] = std::min(rl[i], o[i] - e);
        rh[i] = std::max(rh[i], o[i] + e);
      }
    }
    l = rl;
    h = rh;
  }
  std::array<double, 3> dl{}, dh{};
  const auto include = [&](const std::array<double, 3>& d) {
    for (int i = 0; i < 3; ++i) {
      dl[i] = std::min(dl[i], d[i]);
      dh[i] = std::max(dh[i], d[i]);
    }
  };
  if (m.translation == Motion::Translation::path) {
    for (const auto& k : m.path) include({k[1], k[2], k[3]});
  } else if (m.translation == Motion::Translation::oscillation) {
    include(m.amplitude);
    include({-m.amplitude[0], -m.amplitude[1], -m.amplitude[2]});
  }
  lo = to_vec3({l[0] + dl[0], l[1] + dl[1], l[2] + dl[2]});
  hi = to_vec3({h[0] + dh[0], h[1] + dh[1], h[2] + dh[2]});
}

}  // namespace fgn
