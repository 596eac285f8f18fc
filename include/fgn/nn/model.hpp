// FGN model files: the three trained networks with their architectures, graph radii, feature
// standardisation and the resolution they were trained at (HDF5; docs/model_format.md).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "fgn/nn/networks.hpp"
#include "fgn/scene.hpp"

namespace fgn::nn {

inline constexpr std::int64_t model_format_version = 1;

enum class NetRole { advection, collision, pressure };
const char* to_string(NetRole r);
NetRole parse_net_role(const std::string& name);  // "advection", "collision", "pressure"
std::vector<NetRole> parse_net_roles(const std::string& name);  // one of those, or "all" (in that order)

// The features each network reads and what it predicts, in this build (their names are stored in
// the model file and checked on loading):
//  advection: node features [vx, vy, vz, fluid, gx, gy, gz, log10_nu] → the velocity Laplacian
//             ∇²u = (a_adv − g)/ν; the simulator takes a_adv = g + ν∇²u (gravity and viscosity
//             enter exactly: they are inputs the physics already knows, and one function serves
//             every viscosity);
//  collision: edge features [xi−xj (3), vi−vj (3)] of close pairs → Δv per fluid particle
//             (sum over its edges, eq. 17);
//  pressure:  node features [vx, vy, vz, eta = n*/n0, fluid, div_dt = dt_m ⟨∇·u⟩] → p, all at x**,
//             dt_m the time step of the training data (FgnModel::dt, whatever the run's step):
//             eta and div_dt are the two halves of the MPS pressure equation's source term (its
//             density and divergence parts), so the net sees the whole right-hand side it answers.
//             Pressure nets of the first five features only (models made before div_dt) still load
//             and run (reads_divergence); a seventh, w_sum = Σ_j W_ij over the node's graph-2 edges
//             (the weight the kernel-weighted mean divides out: small where the free surface and
//             the dummy layers take neighbours away), is optional (reads_weight_sum).
std::vector<std::string> input_names(NetRole r);
// The pressure net's first `count` features (5, 6 = input_names, or 7).
std::vector<std::string> pressure_input_names(int count);
// Whether a feature list is one this build computes for the role (input_names, or for the pressure
// net also the five features without div_dt, or the seven with w_sum).
bool accepts_inputs(NetRole r, const std::vector<std::string>& inputs);
std::vector<std::string> output_names(NetRole r);
// Kind of network and default configuration (paper §3.5 sizes; advection and pressure 2 message-
// passing layers, collision 1).
NetworkConfig default_config(NetRole r);
// Default graph radius in units of l0 (reference: 0.6 · 3.1 = 1.86, 0.92, 0.55 · 3.1 = 1.705).
float default_cutoff(NetRole r);

struct NetModel {
  NetRole role = NetRole::advection;
  NetworkConfig config;
  float cutoff_l0 = 0.f;  // graph radius and kernel radius r0, in units of l0
  std::vector<std::string> inputs, outputs;
  // Standardisation: network input = (feature − mean) / std; prediction = output · std + mean.
  std::vector<float> input_mean, input_std, output_mean, output_std;
  std::vector<float> parameters;  // make_layout(config).parameter_count values
  std::string training;           // how it was trained (command line, data, epochs, losses)
};

// A pressure net that reads div_dt (its sixth feature), and one that reads w_sum (its seventh).
bool reads_divergence(const NetModel& net);
bool reads_weight_sum(const NetModel& net);
// A six-feature pressure net widened to read w_sum too: its encoder's first layer gains a zero
// column for the new feature (standardised as mean 0, std 1 until the caller sets them), so the
// wider net predicts what the given one does until training moves that column.
NetModel with_weight_sum(const NetModel& net);

struct FgnModel {
  float l0 = 0.f;   // particle spacing the model was trained at, m
  float dt = 0.f;   // time step of the training data, s
  std::string created, git_commit, description;
  std::optional<NetModel> advection, collision, pressure;

  const NetModel& net(NetRole r) const;  // fgn::Error when the model lacks it
  bool has(NetRole r) const;
  std::optional<NetModel>& slot(NetRole r);
};

// A fresh network of a role: default configuration, initialised parameters, unit standardisation.
NetModel new_net(NetRole role, const NetworkConfig& config, float cutoff_l0, std::uint64_t seed);

void save_model(const std::string& path, const FgnModel& model, bool overwrite);
// Reads a model; every problem (missing file, not a model, wrong version, shapes that disagree with
// the configuration, features this build does not compute) is an fgn::Error naming the file.
FgnModel load_model(const std::string& path);
// A model can run a scene when it holds all three nets and was trained at the scene's l0.
void check_model_for_scene(const FgnModel& model, const std::string& model_path, const Scene& scene);

}  // namespace fgn::nn
