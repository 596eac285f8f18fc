// Model files (docs/model_format.md).
#include "fgn/nn/model.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>

#include "fgn/build_info.hpp"
#include "fgn/config.hpp"
#include "fgn/error.hpp"
#include "hdf5_util.hpp"

namespace fgn::nn {

namespace {

constexpr const char* format_name = "fgn-model";
const NetRole all_roles[] = {NetRole::advection, NetRole::collision, NetRole::pressure};

nlohmann::json config_to_json(const NetworkConfig& c) {
  return {{"kind", c.kind == NetworkConfig::Kind::node ? "node" : "edge"},
          {"inputs", c.inputs},
          {"outputs", c.outputs},
          {"latent", c.latent},
          {"encoder_hidden", c.encoder_hidden},
          {"update_hidden", c.update_hidden},
          {"message_hidden", c.message_hidden},
          {"decoder_hidden", c.decoder_hidden},
          {"layers", c.layers},
          {"residual", c.residual},
          {"message", to_string(c.message)},
          {"activation", "relu"}};
}

NetworkConfig config_from_json(const nlohmann::json& j, const std::string& where) {
  NetworkConfig c;
  try {
    const std::string kind = j.at("kind").get<std::string>();
    FGN_EXPECTS(kind == "node" || kind == "edge", where, ": config.kind must be 'node' or 'edge', got '", kind, "'");
    c.kind = kind == "node" ? NetworkConfig::Kind::node : NetworkConfig::Kind::edge;
    c.inputs = j.at("inputs").get<int>();
    c.outputs = j.at("outputs").get<int>();
    c.latent = j.at("latent").get<int>();
    c.encoder_hidden = j.at("encoder_hidden").get<std::vector<int>>();
    c.update_hidden = j.at("update_hidden").get<std::vector<int>>();
    c.message_hidden = j.at("message_hidden").get<std::vector<int>>();
    c.decoder_hidden = j.at("decoder_hidden").get<std::vector<int>>();
    c.layers = j.at("layers").get<int>();
    c.residual = j.at("residual").get<bool>();
    const std::string message = j.value("message", std::string("kernel"));  // absent before Table 3's variants
    FGN_EXPECTS(message_from_string(message, c.message), where,
                ": config.message must be 'kernel', 'mean', 'gcn' or 'gn', got '", message, "'");
    const std::string act = j.value("activation", std::string("relu"));
    FGN_EXPECTS(act == "relu", where, ": config.activation '", act, "' is not supported (relu)");
  } catch (const nlohmann::json::exception& e) {
    throw Error(detail::concat(where, ": bad network configuration: ", e.what()));
  }
  check_config(c, where);
  return c;
}

}  // namespace

const char* to_string(NetRole r) {
  switch (r) {
    case NetRole::advection: return "advection";
    case NetRole::collision: return "collision";
    case NetRole::pressure: return "pressure";
  }
  return "?";
}

NetRole parse_net_role(const std::string& name) {
  for (NetRole r : all_roles)
    if (name == to_string(r)) return r;
  throw Error(detail::concat("unknown network '", name, "' (expected advection, collision or pressure)"));
}

std::vector<NetRole> parse_net_roles(const std::string& name) {
  if (name == "all") return {std::begin(all_roles), std::end(all_roles)};
  return {parse_net_role(name)};
}

std::vector<std::string> input_names(NetRole r) {
  switch (r) {
    case NetRole::advection: return {"vx", "vy", "vz", "fluid", "gx", "gy", "gz", "log10_nu"};
    case NetRole::collision: return {"dx", "dy", "dz", "dvx", "dvy", "dvz"};
    case NetRole::pressure: return pressure_input_names(6);
  }
  return {};
}

std::vector<std::string> pressure_input_names(int count) {
  const std::vector<std::string> all = {"vx", "vy", "vz", "eta", "fluid", "div_dt", "w_sum"};
  FGN_EXPECTS(count >= 5 && count <= static_cast<int>(all.size()), "a pressure net reads 5, 6 or 7 features, not ",
              count);
  return {all.begin(), all.begin() + count};
}

bool accepts_inputs(NetRole r, const std::vector<std::string>& inputs) {
  if (inputs == input_names(r)) return true;
  return r == NetRole::pressure && (inputs == pressure_input_names(5) || inputs == pressure_input_names(7));
}

bool reads_divergence(const NetModel& net) { return net.role == NetRole::pressure && net.inputs.size() >= 6; }
bool reads_weight_sum(const NetModel& net) { return net.role == NetRole::pressure && net.inputs.size() >= 7; }

std::vector<std::string> output_names(NetRole r) {
  switch (r) {
    case NetRole::advection: return {"lap_ux", "lap_uy", "lap_uz"};
    case NetRole::collision: return {"dvx", "dvy", "dvz"};
    case NetRole::pressure: return {"p"};
  }
  return {};
}

NetworkConfig default_config(NetRole r) {
  NetworkConfig c;
  c.kind = r == NetRole::collision ? NetworkConfig::Kind::edge : NetworkConfig::Kind::node;
  c.inputs = static_cast<int>(input_names(r).size());
  c.outputs = static_cast<int>(output_names(r).size());
  c.layers = r == NetRole::collision ? 1 : 2;
  return c;
}

float default_cutoff(NetRole r) {
  switch (r) {
    case NetRole::advection: return 1.86f;
    case NetRole::collision: return 0.92f;
    case NetRole::pressure: return 1.705f;
  }
  return 0.f;
}

const NetModel& FgnModel::net(NetRole r) const {
  const std::optional<NetModel>& s = r == NetRole::advection ? advection : r == NetRole::collision ? collision : pressure;
  FGN_EXPECTS(s.has_value(), "the model has no ", to_string(r), " network");
  return *s;
}

bool FgnModel::has(NetRole r) const {
  return (r == NetRole::advection ? advection : r == NetRole::collision ? collision : pressure).has_value();
}

std::optional<NetModel>& FgnModel::slot(NetRole r) {
  return r == NetRole::advection ? advection : r == NetRole::collision ? collision : pressure;
}

NetModel new_net(NetRole role, const NetworkConfig& config, float cutoff_l0, std::uint64_t seed) {
  check_config(config, std::string(to_string(role)) + " network");
  NetModel m;
  m.role = role;
  m.config = config;
  m.cutoff_l0 = cutoff_l0;
  // A pressure net reads the first 5, 6 or 7 of its features (pressure_input_names).
  m.inputs = role == NetRole::pressure && config.inputs >= 5 && config.inputs <= 7 ? pressure_input_names(config.inputs)
                                                                                  : input_names(role);
  m.outputs = output_names(role);
  FGN_EXPECTS(static_cast<int>(m.inputs.size()) == config.inputs && static_cast<int>(m.outputs.size()) == config.outputs,
              to_string(role), " network: the configuration has ", config.inputs, " inputs and ", config.outputs,
              " outputs, this build computes ", m.inputs.size(), " and ", m.outputs.size());
  m.input_mean.assign(m.inputs.size(), 0.f);
  m.input_std.assign(m.inputs.size(), 1.f);
  m.output_mean.assign(m.outputs.size(), 0.f);
  m.output_std.assign(m.outputs.size(), 1.f);
  m.parameters = initial_parameters(config, seed);
  return m;
}

NetModel with_weight_sum(const NetModel& net) {
  FGN_EXPECTS(net.role == NetRole::pressure && net.inputs == pressure_input_names(6),
              "only a pressure net of the six features (div_dt last) takes w_sum as a seventh, this one reads ",
              nlohmann::json(net.inputs).dump());
  NetModel wide = net;
  wide.config.inputs = 7;
  wide.inputs = pressure_input_names(7);
  wide.input_mean.push_back(0.f);
  wide.input_std.push_back(1.f);
  const NetworkLayout from = make_layout(net.config), to = make_layout(wide.config);
  FGN_EXPECTS(net.parameters.size() == from.parameter_count, "the pressure net has ", net.parameters.size(),
              " parameters, its configuration ", from.parameter_count);
  wide.parameters.assign(to.parameter_count, 0.f);
  // Every slice as it was; the encoder's first weight (rows: outputs, columns: inputs) gains a zero column.
  for (std::size_t s = 0; s < from.slices.size(); ++s) {
    const NetworkLayout::Slice &a = from.slices[s], &b = to.slices[s];
    FGN_EXPECTS(a.name == b.name && a.rows == b.rows, "with_weight_sum: layouts differ at ", a.name);
    const int cols = std::max(a.cols, 1);
    for (int r = 0; r < a.rows; ++r)
      for (int c = 0; c < cols; ++c)
        wide.parameters[b.offset + static_cast<std::size_t>(r) * std::max(b.cols, 1) + c] =
            net.parameters[a.offset + static_cast<std::size_t>(r) * cols + c];
  }
  return wide;
}

namespace {
void write_model_file(const std::string& path, const FgnModel& model) {
  h5::File f = h5::create_file(path, true);
  h5::write_attribute_string(f, "format", format_name);
  h5::write_attribute_int64(f, "format_version", model_format_version);
  h5::write_attribute_double(f, "l0", model.l0);
  h5::write_attribute_double(f, "dt", model.dt);
  h5::write_attribute_string(f, "created", model.created.empty() ? utc_timestamp() : model.created);
  h5::write_attribute_string(f, "git_commit", model.git_commit.empty() ? git_commit() : model.git_commit);
  h5::write_attribute_string(f, "fgn_version", version_string);
  h5::write_attribute_string(f, "description", model.description);
  for (NetRole r : all_roles) {
    const std::optional<NetModel>& s = r == NetRole::advection   ? model.advection
                                       : r == NetRole::collision ? model.collision
                                                                 : model.pressure;
    if (!s) continue;
    const NetModel& n = *s;
    const NetworkLayout layout = make_layout(n.config);
    FGN_EXPECTS(n.parameters.size() == layout.parameter_count, path, ": ", to_string(r), " network has ",
                n.parameters.size(), " parameters, its configuration needs ", layout.parameter_count);
    h5::Group g = h5::create_group(f, to_string(r));
    h5::write_attribute_string(g, "config", config_to_json(n.config).dump());
    h5::write_attribute_double(g, "cutoff_l0", n.cutoff_l0);
    h5::write_attribute_string(g, "inputs", nlohmann::json(n.inputs).dump());
    h5::write_attribute_string(g, "outputs", nlohmann::json(n.outputs).dump());
    h5::write_attribute_string(g, "training", n.training);
    h5::write_dataset(g, "input_mean", n.input_mean.data(), n.input_mean.size(), 0);
    h5::write_dataset(g, "input_std", n.input_std.data(), n.input_std.size(), 0);
    h5::write_dataset(g, "output_mean", n.output_mean.data(), n.output_mean.size(), 0);
    h5::write_dataset(g, "output_std", n.output_std.data(), n.output_std.size(), 0);
    h5::Group w = h5::create_group(g, "weights");
    for (const auto& sl : layout.slices)
      h5::write_dataset(w, sl.name, n.parameters.data() + sl.offset, static_cast<hsize_t>(sl.rows),
                        static_cast<hsize_t>(sl.cols));
  }
  h5::check(f.close(), path, "close");
}
}  // namespace

void save_model(const std::string& path, const FgnModel& model, bool overwrite) {
  if (!overwrite) FGN_EXPECTS(!std::ifstream(path).good(), path, " exists (refusing to overwrite it)");
  // Written whole under a temporary name, then renamed: a reader (or a killed run) never sees a
  // half-written model.
  const std::string tmp = path + ".tmp";
  write_model_file(tmp, model);
  FGN_EXPECTS(std::rename(tmp.c_str(), path.c_str()) == 0, "cannot move ", tmp, " to ", path);
}


FgnModel load_model(const std::string& path) {
  h5::File f = h5::open_file(path, H5F_ACC_RDONLY);
  FGN_EXPECTS(h5::has_attribute(f, "format") && h5::read_attribute_string(f, "format") == format_name, path,
              ": not an fgn model (root attribute 'format' is not '", format_name, "')");
  const std::int64_t version = h5::read_attribute_int64(f, "format_version");
  FGN_EXPECTS(version == model_format_version, path, ": model format_version ", version,
              " is not supported (this build reads version ", model_format_version, ")");
  FgnModel m;
  m.l0 = static_cast<float>(h5::read_attribute_double(f, "l0"));
  m.dt = static_cast<float>(h5::read_attribute_double(f, "dt"));
  FGN_EXPECTS(m.l0 > 0 && std::isfinite(m.l0) && m.dt > 0 && std::isfinite(m.dt), path,
              ": attributes l0 and dt must be positive");
  m.created = h5::read_attribute_string(f, "created");
  m.git_commit = h5::read_attribute_string(f, "git_commit");
  if (h5::has_attribute(f, "description")) m.description = h5::read_attribute_string(f, "description");
  for (NetRole r : all_roles) {
    if (!h5::exists(f, to_string(r))) continue;
    h5::Group g = h5::open_group(f, to_string(r));
    const std::string where = path + ":/" + to_string(r);
    NetModel n;
    n.role = r;
    try {
      n.config = config_from_json(nlohmann::json::parse(h5::read_attribute_string(g, "config")), where);
      n.inputs = nlohmann::json::parse(h5::read_attribute_string(g, "inputs")).get<std::vector<std::string>>();
      n.outputs = nlohmann::json::parse(h5::read_attribute_string(g, "outputs")).get<std::vector<std::string>>();
    } catch (const nlohmann::json::exception& e) {
      throw Error(detail::concat(where, ": unreadable attribute: ", e.what()));
    }
    n.cutoff_l0 = static_cast<float>(h5::read_attribute_double(g, "cutoff_l0"));
    FGN_EXPECTS(n.cutoff_l0 > 0 && n.cutoff_l0 < 10, where, ": cutoff_l0 ", n.cutoff_l0, " is out of range");
    if (h5::has_attribute(g, "training")) n.training = h5::read_attribute_string(g, "training");
    FGN_EXPECTS(accepts_inputs(r, n.inputs), where, ": the network reads features ", nlohmann::json(n.inputs).dump(),
                ", this build computes ", nlohmann::json(input_names(r)).dump());
    FGN_EXPECTS(n.outputs == output_names(r), where, ": the network predicts ", nlohmann::json(n.outputs).dump(),
                ", this build expects ", nlohmann::json(output_names(r)).dump());
    FGN_EXPECTS(n.config.inputs == static_cast<int>(n.inputs.size()) && n.config.outputs == static_cast<int>(n.outputs.size()),
                where, ": the configuration's input/output counts disagree with the feature names");
    auto read_vec = [&](const char* name, std::size_t expect) {
      h5::Dataset d = h5::open_dataset(g, name);
      const hsize_t rows = h5::require<float>(d, 0);
      FGN_EXPECTS(rows == expect, where, "/", name, ": ", rows, " values, expected ", expect);
      auto v = h5::read_all<float>(d, 0);
      for (float x : v) FGN_EXPECTS(std::isfinite(x), where, "/", name, ": holds a non-finite value");
      return v;
    };
    n.input_mean = read_vec("input_mean", n.inputs.size());
    n.input_std = read_vec("input_std", n.inputs.size());
    n.output_mean = read_vec("output_mean", n.outputs.size());
    n.output_std = read_vec("output_std", n.outputs.size());
    for (float s : n.input_std) FGN_EXPECTS(s > 0, where, "/input_std: values must be positive");
    for (float s : n.output_std) FGN_EXPECTS(s > 0, where, "/output_std: values must be positive");
    const NetworkLayout layout = make_layout(n.config);
    n.parameters.assign(layout.parameter_count, 0.f);
    h5::Group w = h5::open_group(g, "weights");
    for (const auto& sl : layout.slices) {
      FGN_EXPECTS(h5::exists(w, sl.name), where, "/weights: missing ", sl.name);
      h5::Dataset d = h5::open_dataset(w, sl.name);
      const hsize_t rows = h5::require<float>(d, static_cast<hsize_t>(sl.cols));
      FGN_EXPECTS(rows == static_cast<hsize_t>(sl.rows), where, "/weights/", sl.name, ": ", rows, " rows, the configuration needs ",
                  sl.rows);
      const auto v = h5::read_all<float>(d, static_cast<hsize_t>(sl.cols));
      for (float x : v) FGN_EXPECTS(std::isfinite(x), where, "/weights/", sl.name, ": holds a non-finite value");
      std::copy(v.begin(), v.end(), n.parameters.begin() + static_cast<std::ptrdiff_t>(sl.offset));
    }
    m.slot(r) = std::move(n);
  }
  return m;
}

void check_model_for_scene(const FgnModel& model, const std::string& model_path, const Scene& scene) {
  for (NetRole r : all_roles)
    FGN_EXPECTS(model.has(r), model_path, ": the model has no ", to_string(r),
                " network (train it with fgn train --net ", to_string(r), ")");
  const float rel = std::abs(model.l0 - scene.physics.l0) / model.l0;
  FGN_EXPECTS(rel < 1e-4f, model_path, ": the model was trained at l0 = ", model.l0, " m, the scene ", scene.source,
              " has physics.l0 = ", scene.physics.l0, " m (graph radii and features scale with l0; train a model at that",
              " resolution)");
}

}  // namespace fgn::nn
