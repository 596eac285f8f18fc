// Fused GPU inference of the node network (fgn/nn/fused.hpp) against the layer-by-layer forward of
// training, on the GPU and on the CPU, for the paper's advection and pressure configurations.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "fgn/nn/fused.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/nn/networks.hpp"
#include "fgn/nn/ops.hpp"
#include "test_util.hpp"

namespace fgn::nn {
namespace {

TEST(NnFused, SupportsThePaperSizesOnly) {
  EXPECT_TRUE(fused_inference_supported(default_config(NetRole::advection)));
  EXPECT_TRUE(fused_inference_supported(default_config(NetRole::pressure)));
  EXPECT_FALSE(fused_inference_supported(default_config(NetRole::collision)));  // an edge network
  NetworkConfig deep = default_config(NetRole::pressure);
  deep.update_hidden = {32, 32};
  EXPECT_FALSE(fused_inference_supported(deep));
  NetworkConfig narrow = default_config(NetRole::pressure);
  narrow.latent = 32;
  EXPECT_FALSE(fused_inference_supported(narrow));
  NetworkConfig one = default_config(NetRole::advection);
  one.layers = 1;
  one.residual = false;
  EXPECT_TRUE(fused_inference_supported(one));
}

TEST(NnFusedCuda, EqualsTheLayerByLayerForward) {
  FGN_REQUIRE_CUDA();
  std::mt19937 rng(17);
  for (NetRole role : {NetRole::advection, NetRole::pressure}) {
    for (int layers : {1, 2, 3}) {
      for (bool residual : {true, false}) {
        NetworkConfig c = default_config(role);
        c.layers = layers;
        c.residual = residual;
        SCOPED_TRACE(::testing::Message() << to_string(role) << ", " << layers << " layers, residual " << residual);
        // A random graph: 5000 nodes with up to 40 in-edges (every seventh node none), weights in (0, 1].
        const std::uint32_t n = 5000, rows = 3700;
        std::uniform_int_distribution<int> deg(0, 40);
        std::uniform_int_distribution<std::uint32_t> node(0, n - 1);
        std::uniform_real_distribution<float> w(0.01f, 1.f);
        std::normal_distribution<float> nd(0.f, 1.f);
        std::vector<std::uint32_t> offsets{0}, src, dst;
        std::vector<float> weight;
        for (std::uint32_t i = 0; i < n; ++i) {
          const int d = i % 7 == 3 ? 0 : deg(rng);
          for (int k = 0; k < d; ++k) {
            src.push_back(node(rng));
            dst.push_back(i);
            weight.push_back(w(rng));
          }
          offsets.push_back(static_cast<std::uint32_t>(src.size()));
        }
        const auto E = static_cast<std::uint32_t>(src.size());
        std::vector<std::uint32_t> t_offsets(n + 1), t_edges(E);
        build_transpose(n, E, src.data(), t_offsets.data(), t_edges.data());
        std::vector<float> features(static_cast<std::size_t>(n) * c.inputs);
        for (float& f : features) f = nd(rng);
        const std::vector<float> params = initial_parameters(c, 23);

        auto batch_of = [&](MemorySpace s, std::vector<Buffer<std::uint32_t>>& ib, std::vector<Buffer<float>>& fb) {
          auto up32 = [&](const std::vector<std::uint32_t>& v) {
            ib.emplace_back(s);
            ib.back().copy_from_host(v.data(), v.size());
            return ib.back().data();
          };
          auto upf = [&](const std::vector<float>& v) {
            fb.emplace_back(s);
            fb.back().copy_from_host(v.data(), v.size());
            return fb.back().data();
          };
          ib.reserve(8);
          fb.reserve(4);
          GraphBatch<float> b;
          b.graph = {n, n, E, up32(offsets), up32(src), up32(dst), up32(t_offsets), up32(t_edges)};
          b.edge_weight = upf(weight);
          b.features = {upf(features), n, static_cast<std::uint32_t>(c.inputs)};
          b.output_rows = rows;
          return b;
        };

        // Reference: the training forward on the CPU.
        std::vector<Buffer<std::uint32_t>> hi;
        std::vector<Buffer<float>> hf;
        const GraphBatch<float> hb = batch_of(MemorySpace::host, hi, hf);
        Context cpu(Backend::cpu);
        Network<float> hnet(c, MemorySpace::host);
        NetworkCache<float> hcache(MemorySpace::host);
        Matrix<float> ref(MemorySpace::host);
        hnet.forward(cpu, params.data(), hb, ref, &hcache);

        Context gpu(Backend::cuda);
        std::vector<Buffer<std::uint32_t>> di;
        std::vector<Buffer<float>> df;
        const GraphBatch<float> db = batch_of(MemorySpace::device, di, df);
        Buffer<float> dparams(MemorySpace::device), scratch(MemorySpace::device);
        dparams.copy_from_host(params.data(), params.size());
        Network<float> dnet(c, MemorySpace::device);
        NetworkCache<float> dcache(MemorySpace::device);
        Matrix<float> unfused(MemorySpace::device), fused(MemorySpace::device);
        dnet.forward(gpu, dparams.data(), db, unfused, &dcache);
        fused_node_forward(gpu, c, make_layout(c), dparams.data(), db, fused, scratch);
        gpu.synchronize();
        ASSERT_EQ(fused.rows(), rows);
        ASSERT_EQ(fused.cols(), static_cast<std::uint32_t>(c.outputs));
        const auto a = ref.buffer().to_host(), u = unfused.buffer().to_host(), f = fused.buffer().to_host();
        double scale = 0, err_fused = 0, err_unfused = 0;
        for (std::size_t k = 0; k < a.size(); ++k) {
          scale = std::max(scale, static_cast<double>(std::abs(a[k])));
          err_fused = std::max(err_fused, static_cast<double>(std::abs(f[k] - a[k])));
          err_unfused = std::max(err_unfused, static_cast<double>(std::abs(u[k] - a[k])));
        }
        EXPECT_GT(scale, 0.01);
        EXPECT_LE(err_fused, 1e-5 * (1 + scale));
        EXPECT_LE(err_unfused, 1e-5 * (1 + scale));
        // A second call reuses the scratch and gives the same result.
        fused_node_forward(gpu, c, make_layout(c), dparams.data(), db, fused, scratch);
        EXPECT_EQ(fused.buffer().to_host(), f);
      }
    }
  }
}

}  // namespace
}  // namespace fgn::nn
