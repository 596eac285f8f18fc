// Conjugate gradients against a direct solve (Eigen's sparse Cholesky) on Poisson-like SPD systems in
// the solver's matrix layout, on both backends.
#include <gtest/gtest.h>

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>
#include <cmath>
#include <random>

#include "fgn/detail/conjugate_gradient.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

// A 3D grid Laplacian with random positive weights and Dirichlet neighbours outside the grid (like the
// MPS matrix: diagonal = sum of all weights, off-diagonals = unknown neighbours only), stored with
// gaps: row r's slots start at r * 6.
struct TestSystem {
  std::uint32_t rows = 0;
  std::vector<std::uint32_t> start, len, cols;
  std::vector<float> vals;
  std::vector<double> diag, b;
  Eigen::SparseMatrix<double> dense_equivalent;
};

TestSystem make_system(int nx, int ny, int nz, unsigned seed) {
  TestSystem s;
  s.rows = static_cast<std::uint32_t>(nx * ny * nz);
  s.start.resize(s.rows);
  s.len.assign(s.rows, 0);
  s.cols.assign(6 * s.rows, 0);
  s.vals.assign(6 * s.rows, 0.f);
  s.diag.assign(s.rows, 0.0);
  s.b.resize(s.rows);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> wd(0.5f, 2.0f);
  std::uniform_real_distribution<double> bd(-1.0, 1.0);
  auto id = [&](int i, int j, int k) { return static_cast<std::uint32_t>((k * ny + j) * nx + i); };
  // Symmetric weights: one per undirected edge, drawn in a fixed order.
  std::vector<float> wx(s.rows), wy(s.rows), wz(s.rows);
  for (auto* w : {&wx, &wy, &wz})
    for (auto& v : *w) v = wd(rng);
  std::vector<Eigen::Triplet<double>> t;
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        const std::uint32_t r = id(i, j, k);
        s.start[r] = 6 * r;
        const int di[6] = {-1, 1, 0, 0, 0, 0}, dj[6] = {0, 0, -1, 1, 0, 0}, dk[6] = {0, 0, 0, 0, -1, 1};
        for (int e = 0; e < 6; ++e) {
          const int a = i + di[e], bb = j + dj[e], c = k + dk[e];
          // weight of the edge between (i,j,k) and its neighbour: stored at the lower endpoint
          float w;
          if (e == 0) w = wx[id(std::max(a, 0), j, k)];
          else if (e == 1) w = wx[r];
          else if (e == 2) w = wy[id(i, std::max(bb, 0), k)];
          else if (e == 3) w = wy[r];
          else if (e == 4) w = wz[id(i, j, std::max(c, 0))];
          else w = wz[r];
          s.diag[r] += w;
          if (a < 0 || a >= nx || bb < 0 || bb >= ny || c < 0 || c >= nz) continue;  // Dirichlet
          const std::uint32_t col = id(a, bb, c);
          s.cols[s.start[r] + s.len[r]] = col;
          s.vals[s.start[r] + s.len[r]] = w;
          ++s.len[r];
          t.emplace_back(r, col, -static_cast<double>(w));
        }
        t.emplace_back(r, r, s.diag[r]);
        s.b[r] = bd(rng);
      }
  s.dense_equivalent.resize(s.rows, s.rows);
  s.dense_equivalent.setFromTriplets(t.begin(), t.end());
  return s;
}

std::vector<double> solve_cg(Backend backend, const TestSystem& s, const detail::CgSettings& settings,
                             detail::CgResult& result) {
  Context ctx(backend);
  const MemorySpace sp = ctx.space();
  auto start = Buffer<std::uint32_t>::from_host(s.start, sp);
  auto len = Buffer<std::uint32_t>::from_host(s.len, sp);
  auto cols = Buffer<std::uint32_t>::from_host(s.cols, sp);
  auto vals = Buffer<float>::from_host(s.vals, sp);
  auto diag = Buffer<double>::from_host(s.diag, sp);
  auto b = Buffer<double>::from_host(s.b, sp);
  Buffer<double> x(s.rows, sp);
  x.fill_zero();
  detail::SparseRowsView a{s.rows, start.data(), len.data(), cols.data(), vals.data(), diag.data()};
  detail::ConjugateGradient cg(sp);
  result = cg.solve(ctx, a, b.data(), x.data(), settings);
  return x.to_host();
}

double relative_error(const std::vector<double>& x, const Eigen::VectorXd& ref) {
  double num = 0, den = 0;
  for (Eigen::Index i = 0; i < ref.size(); ++i) {
    num += (x[i] - ref[i]) * (x[i] - ref[i]);
    den += ref[i] * ref[i];
  }
  return std::sqrt(num / den);
}

void check_backend(Backend backend) {
  const TestSystem s = make_system(14, 11, 9, 3);
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> direct(s.dense_equivalent);
  const Eigen::VectorXd ref = direct.solve(Eigen::Map<const Eigen::VectorXd>(s.b.data(), s.rows));
  for (bool jacobi : {true, false}) {
    detail::CgSettings settings;
    settings.tolerance = 1e-9;
    settings.max_iterations = 1000;
    settings.jacobi = jacobi;
    detail::CgResult r;
    const auto x = solve_cg(backend, s, settings, r);
    EXPECT_TRUE(r.converged) << "jacobi " << jacobi;
    EXPECT_GT(r.iterations, 5);
    // The recomputed residual meets the tolerance (the recurrence did not drift away from it).
    EXPECT_LE(r.relative_residual, 2e-9) << "jacobi " << jacobi;
    // float matrix values: the solution is exact to float precision of the matrix
    EXPECT_LT(relative_error(x, ref), 1e-6) << "jacobi " << jacobi;
  }
  // The iteration cap stops the solve and says it did not converge.
  detail::CgSettings capped;
  capped.tolerance = 1e-12;
  capped.max_iterations = 3;
  detail::CgResult r;
  solve_cg(backend, s, capped, r);
  EXPECT_FALSE(r.converged);
  EXPECT_EQ(r.iterations, 3);
  // An absolute tolerance is an absolute one.
  detail::CgSettings absolute;
  absolute.relative = false;
  absolute.tolerance = 1e-3;
  absolute.max_iterations = 1000;
  solve_cg(backend, s, absolute, r);
  EXPECT_TRUE(r.converged);
  EXPECT_LE(r.residual_norm, 1.01e-3);
}

TEST(ConjugateGradient, MatchesDirectSolveCpu) { check_backend(Backend::cpu); }

TEST(ConjugateGradient, ZeroRightHandSideNeedsNoIteration) {
  TestSystem s = make_system(4, 4, 4, 1);
  for (auto& v : s.b) v = 0.0;
  detail::CgResult r;
  const auto x = solve_cg(Backend::cpu, s, {}, r);
  EXPECT_TRUE(r.converged);
  EXPECT_EQ(r.iterations, 0);
  for (double v : x) EXPECT_EQ(v, 0.0);
}

TEST(ConjugateGradientCuda, MatchesDirectSolve) {
  FGN_REQUIRE_CUDA();
  check_backend(Backend::cuda);
}

TEST(ConjugateGradientCuda, AgreesWithCpuIterationForIteration) {
  FGN_REQUIRE_CUDA();
  const TestSystem s = make_system(30, 20, 10, 8);
  detail::CgSettings settings;
  settings.tolerance = 1e-7;
  settings.max_iterations = 500;
  detail::CgResult rc, rg;
  const auto xc = solve_cg(Backend::cpu, s, settings, rc);
  const auto xg = solve_cg(Backend::cuda, s, settings, rg);
  EXPECT_TRUE(rc.converged);
  EXPECT_TRUE(rg.converged);
  // The same recurrence in double precision: iteration counts agree to within rounding effects.
  EXPECT_NEAR(rc.iterations, rg.iterations, 2);
  double num = 0, den = 0;
  for (std::size_t i = 0; i < xc.size(); ++i) {
    num += (xc[i] - xg[i]) * (xc[i] - xg[i]);
    den += xc[i] * xc[i];
  }
  EXPECT_LT(std::sqrt(num / den), 1e-6);
  // Reruns on the GPU are bit-identical (deterministic reductions).
  detail::CgResult rg2;
  const auto xg2 = solve_cg(Backend::cuda, s, settings, rg2);
  EXPECT_EQ(xg2, xg);
}

}  // namespace
}  // namespace fgn
