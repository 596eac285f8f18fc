// Scene files: JSON → Scene, with validation. Every error names the file, the key path
// (`fluid[1].max`) and the offending value, so a user can fix a scene without reading this code.
// The format is documented in docs/scene_format.md.
#include "fgn/scene.hpp"

#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <memory>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "fgn/error.hpp"

namespace fgn {
namespace {

using nlohmann::json;

std::string describe(const json& v) {
  std::string s = v.dump();
  constexpr std::size_t max_len = 60;
  if (s.size() > max_len) s = s.substr(0, max_len - 3) + "...";
  return s;
}

std::string join_key(const std::string& path, const std::string& key) { return path.empty() ? key : path + "." + key; }

// A JSON value together with the key path that leads to it.
class Node {
 public:
  Node(const json& value, std::string path, const std::string& origin)
      : value_(&value), path_(std::move(path)), origin_(&origin) {}

  const json& value() const { return *value_; }
  const std::string& path() const { return path_; }

  [[noreturn]] void fail(const std::string& what) const {
    throw Error(detail::concat(*origin_, ": ", path_.empty() ? "(top level)" : path_, ": ", what));
  }
  [[noreturn]] void fail_value(const std::string& what) const { fail(what + ", got " + describe(*value_)); }

  bool has(const char* key) const { return value_->contains(key); }
  Node operator[](const char* key) const {
    if (!has(key)) Node(*value_, join_key(path_, key), *origin_).fail("required key is missing");
    return Node((*value_)[key], join_key(path_, key), *origin_);
  }
  Node element(std::size_t i) const { return Node((*value_)[i], detail::concat(path_, "[", i, "]"), *origin_); }

  // Requires an object whose keys are all among `known`.
  void expect_object(std::initializer_list<const char*> known) const {
    if (!value_->is_object()) fail_value("expected an object");
    for (const auto& item : value_->items()) {
      bool found = false;
      for (const char* k : known) found = found || item.key() == k;
      if (!found) {
        std::string list;
        for (const char* k : known) list += (list.empty() ? "" : ", ") + std::string(k);
        Node(item.value(), join_key(path_, item.key()), *origin_).fail("unknown key (known here: " + list + ")");
      }
    }
  }

 private:
  const json* value_;
  std::string path_;
  const std::string* origin_;
};

// --- scalar readers ---------------------------------------------------------------------------

double read_double(const Node& n) {
  if (!n.value().is_number()) n.fail_value("expected a number");
  const double v = n.value().get<double>();
  if (!std::isfinite(v)) n.fail_value("expected a finite number");
  return v;
}

float read_float(const Node& n) {
  const double v = read_double(n);
  if (std::fabs(v) > static_cast<double>(std::numeric_limits<float>::max()))
    n.fail_value("number is out of the single-precision range");
  return static_cast<float>(v);
}

float read_positive(const Node& n) {
  const float v = read_float(n);
  if (!(v > 0.f)) n.fail_value("must be positive");
  return v;
}

float read_non_negative(const Node& n) {
  const float v = read_float(n);
  if (!(v >= 0.f)) n.fail_value("must not be negative");
  return v;
}

// A value in [lo, hi], or (lo, hi] when lo_open.
float read_in_range(const Node& n, float lo, float hi, bool lo_open = false) {
  const float v = read_float(n);
  if ((lo_open ? !(v > lo) : !(v >= lo)) || !(v <= hi))
    n.fail_value(detail::concat("must lie in ", lo_open ? "(" : "[", lo, ", ", hi, "]"));
  return v;
}

// Integers may be written as 1000 or 1000.0 (or 1e3), never with a fractional part.
std::int64_t read_integer(const Node& n, std::int64_t lo, std::int64_t hi) {
  const json& v = n.value();
  std::int64_t i = 0;
  if (v.is_number_unsigned()) {
    const auto u = v.get<std::uint64_t>();
    if (u > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max())) n.fail_value("integer is too large");
    i = static_cast<std::int64_t>(u);
  } else if (v.is_number_integer()) {
    i = v.get<std::int64_t>();
  } else if (v.is_number_float()) {
    const double d = v.get<double>();
    if (!std::isfinite(d) || std::floor(d) != d || std::fabs(d) >= 9.2e18) n.fail_value("expected an integer");
    i = static_cast<std::int64_t>(d);
  } else {
    n.fail_value("expected an integer");
  }
  if (i < lo || i > hi)
    n.fail_value(hi == std::numeric_limits<std::int64_t>::max() ? detail::concat("must be an integer >= ", lo)
                                                                 : detail::concat("must be an integer in [", lo, ", ", hi, "]"));
  return i;
}

std::uint64_t read_seed(const Node& n) {
  const json& v = n.value();
  if (v.is_number_unsigned()) return v.get<std::uint64_t>();
  return static_cast<std::uint64_t>(read_integer(n, 0, std::numeric_limits<std::int64_t>::max()));
}

bool read_bool(const Node& n) {
  if (!n.value().is_boolean()) n.fail_value("expected true or false");
  return n.value().get<bool>();
}

std::string read_string(const Node& n) {
  if (!n.value().is_string()) n.fail_value("expected a string");
  return n.value().get<std::string>();
}

// One of the names in `choices`; returns its position.
std::size_t read_choice(const Node& n, std::initializer_list<const char*> choices) {
  const std::string s = read_string(n);
  std::size_t i = 0;
  std::string list;
  for (const char* c : choices) {
    if (s == c) return i;
    list += (list.empty() ? "\"" : ", \"") + std::string(c) + "\"";
    ++i;
  }
  n.fail_value("expected one of " + list);
}

std::vector<double> read_numbers(const Node& n, std::size_t count) {
  if (!n.value().is_array() || n.value().size() != count)
    n.fail_value(detail::concat("expected an array of ", count, " numbers"));
  std::vector<double> out;
  for (std::size_t i = 0; i < count; ++i) {
    const json& e = n.value()[i];
    if (!e.is_number() || !std::isfinite(e.get<double>()) ||
        std::fabs(e.get<double>()) > static_cast<double>(std::numeric_limits<float>::max()))
      n.fail_value(detail::concat("expected an array of ", count, " finite numbers"));
    out.push_back(e.get<double>());
  }
  return out;
}

Vec3 read_vec3(const Node& n) {
  const auto v = read_numbers(n, 3);
  return {static_cast<float>(v[0]), static_cast<float>(v[1]), static_cast<float>(v[2])};
}

std::string format_vec3(Vec3 v) { return detail::concat("[", v.x, ", ", v.y, ", ", v.z, "]"); }

// "min" and "max" of `n`, both required, min < max on every axis.
Aabb read_box(const Node& n) {
  Aabb b{read_vec3(n["min"]), read_vec3(n["max"])};
  if (!(b.min.x < b.max.x && b.min.y < b.max.y && b.min.z < b.max.z))
    n["max"].fail_value("must exceed min " + format_vec3(b.min) + " on every axis");
  return b;
}

int read_layers(const Node& n, int lo) { return static_cast<int>(read_integer(n, lo, 1000)); }

// --- sections ---------------------------------------------------------------------------------

PhysicalParameters read_physics(const Node& n) {
  n.expect_object({"l0", "dt", "density", "gravity", "viscosity"});
  PhysicalParameters p;
  if (n.has("l0")) p.l0 = read_positive(n["l0"]);
  if (n.has("dt")) p.dt = read_positive(n["dt"]);
  if (n.has("density")) p.density = read_positive(n["density"]);
  if (n.has("gravity")) p.gravity = read_vec3(n["gravity"]);
  if (n.has("viscosity")) p.viscosity = read_non_negative(n["viscosity"]);
  return p;
}

VelocitySpec read_velocity(const Node& n) {
  if (!n.value().is_object()) n.fail_value("expected an object");
  VelocitySpec v;
  if (n.has("type"))
    v.type = read_choice(n["type"], {"constant", "uniform_random"}) == 0 ? VelocitySpec::Type::constant
                                                                         : VelocitySpec::Type::uniform_random;
  if (v.type == VelocitySpec::Type::constant) {
    n.expect_object({"type", "value"});
    if (n.has("value")) v.value = read_vec3(n["value"]);
  } else {
    n.expect_object({"type", "min", "max", "seed"});
    if (n.has("min")) v.min = read_vec3(n["min"]);
    v.max = read_vec3(n["max"]);
    if (!(v.min.x <= v.max.x && v.min.y <= v.max.y && v.min.z <= v.max.z))
      n["max"].fail_value("must not be below min " + format_vec3(v.min) + " on any axis");
    if (n.has("seed")) v.seed = read_seed(n["seed"]);
  }
  return v;
}

// "motion" of a container or obstacle (include/fgn/motion.hpp): "path" ([[t, dx, dy, dz], …]) or
// "oscillation" ({"amplitude", "period"}), and/or "rotation" ({"axis", "pivot", then
// "angular_velocity" or "amplitude_deg" and "period"}); "start" and "end" for the last two.
Motion read_motion(const Node& n) {
  n.expect_object({"path", "oscillation", "rotation", "start", "end"});
  Motion m;
  if (n.has("path") && n.has("oscillation")) n["oscillation"].fail("give either path or oscillation, not both");
  if (n.has("path")) {
    const Node p = n["path"];
    if (!p.value().is_array() || p.value().size() < 2) p.fail_value("expected at least two keyframes [t, dx, dy, dz]");
    m.translation = Motion::Translation::path;
    for (std::size_t k = 0; k < p.value().size(); ++k) {
      const auto v = read_numbers(p.element(k), 4);
      if (k == 0 && !(v[0] >= 0)) p.element(k).fail_value("the first keyframe's time must not be negative");
      if (k == 0 && (v[1] != 0 || v[2] != 0 || v[3] != 0))
        p.element(k).fail_value("the first keyframe's offset must be [0, 0, 0] (the body starts where the scene puts it)");
      if (k > 0 && !(v[0] > m.path.back()[0])) p.element(k).fail_value("keyframe times must increase");
      m.path.push_back({v[0], v[1], v[2], v[3]});
    }
  }
  if (n.has("oscillation")) {
    const Node o = n["oscillation"];
    o.expect_object({"amplitude", "period"});
    m.translation = Motion::Translation::oscillation;
    const auto a = read_numbers(o["amplitude"], 3);
    m.amplitude = {a[0], a[1], a[2]};
    m.period = read_positive(o["period"]);
  }
  if (n.has("rotation")) {
    const Node r = n["rotation"];
    r.expect_object({"axis", "pivot", "angular_velocity", "amplitude_deg", "period"});
    const auto a = read_numbers(r["axis"], 3);
    const double len = std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
    if (!(len > 0)) r["axis"].fail_value("must not be zero");
    m.axis = {a[0] / len, a[1] / len, a[2] / len};
    const auto c = read_numbers(r["pivot"], 3);
    m.pivot = {c[0], c[1], c[2]};
    if (r.has("angular_velocity") == r.has("amplitude_deg"))
      r.fail("give either angular_velocity (rad/s) or amplitude_deg with period");
    if (r.has("angular_velocity")) {
      if (r.has("period")) r["period"].fail("goes with amplitude_deg, not with angular_velocity");
      m.rotation = Motion::Rotation::steady;
      m.angular_velocity = read_double(r["angular_velocity"]);
    } else {
      m.rotation = Motion::Rotation::oscillation;
      m.amplitude_deg = read_double(r["amplitude_deg"]);
      m.rotation_period = read_positive(r["period"]);
    }
  }
  if (!m.moves()) n.fail("give a path, an oscillation or a rotation");
  const bool timed = m.translation == Motion::Translation::oscillation || m.rotation != Motion::Rotation::none;
  for (const char* key : {"start", "end"})
    if (n.has(key) && !timed) n[key].fail("applies to an oscillation or a rotation (a path has its own times)");
  if (n.has("start")) m.start = read_non_negative(n["start"]);
  if (n.has("end")) {
    m.end = read_double(n["end"]);
    if (!(m.end > m.start)) n["end"].fail_value(detail::concat("must be later than start (", m.start, " s)"));
  }
  return m;
}

Container read_container(const Node& n) {
  n.expect_object({"min", "max", "wall_layers", "dummy_layers", "open_top", "motion"});
  Container c;
  c.present = true;
  c.interior = read_box(n);
  if (n.has("wall_layers")) c.wall_layers = read_layers(n["wall_layers"], 1);
  if (n.has("dummy_layers")) c.dummy_layers = read_layers(n["dummy_layers"], 0);
  if (n.has("open_top")) c.open_top = read_bool(n["open_top"]);
  if (n.has("motion")) c.motion = read_motion(n["motion"]);
  return c;
}

// "mesh" (a file name, resolved against the scene file's folder in parse_scene), "scale" (a number
// or [x, y, z], each > 0), "rotate" ([x, y, z] degrees), "translate" ([x, y, z] m).
MeshSpec read_mesh_spec(const Node& n) {
  MeshSpec m;
  m.file = read_string(n["mesh"]);
  if (m.file.empty()) n["mesh"].fail_value("must name a mesh file");
  if (n.has("scale")) {
    const Node sc = n["scale"];
    if (sc.value().is_number()) {
      const double v = read_positive(sc);
      m.transform.scale = {v, v, v};
    } else {
      const auto v = read_numbers(sc, 3);
      if (!(v[0] > 0 && v[1] > 0 && v[2] > 0)) sc.fail_value("must be a positive number or [x, y, z] of positive numbers");
      m.transform.scale = {v[0], v[1], v[2]};
    }
  }
  if (n.has("rotate")) {
    const auto v = read_numbers(n["rotate"], 3);
    m.transform.rotate_deg = {v[0], v[1], v[2]};
  }
  if (n.has("translate")) {
    const auto v = read_numbers(n["translate"], 3);
    m.transform.translate = {v[0], v[1], v[2]};
  }
  return m;
}

FluidBlock read_fluid(const Node& n) {
  if (!n.value().is_object()) n.fail_value("expected an object");
  FluidBlock f;
  if (n.has("shape")) {
    const std::size_t s = read_choice(n["shape"], {"box", "sphere", "mesh"});
    f.shape = s == 0 ? FluidBlock::Shape::box : s == 1 ? FluidBlock::Shape::sphere : FluidBlock::Shape::mesh;
  }
  switch (f.shape) {
    case FluidBlock::Shape::box:
      n.expect_object({"shape", "min", "max", "velocity", "cut_obstacles"});
      f.box = read_box(n);
      break;
    case FluidBlock::Shape::sphere:
      n.expect_object({"shape", "center", "radius", "velocity", "cut_obstacles"});
      f.center = read_vec3(n["center"]);
      f.radius = read_positive(n["radius"]);
      break;
    case FluidBlock::Shape::mesh:
      n.expect_object({"shape", "mesh", "scale", "rotate", "translate", "velocity", "cut_obstacles"});
      f.mesh = read_mesh_spec(n);
      break;
  }
  if (n.has("velocity")) f.velocity = read_velocity(n["velocity"]);
  if (n.has("cut_obstacles")) f.cut_obstacles = read_bool(n["cut_obstacles"]);
  return f;
}

Obstacle read_obstacle(const Node& n) {
  if (!n.value().is_object()) n.fail_value("expected an object");
  Obstacle o;
  if (n.has("shape")) {
    const std::size_t s = read_choice(n["shape"], {"box", "cylinder", "sphere", "mesh"});
    o.shape = s == 0   ? Obstacle::Shape::box
              : s == 1 ? Obstacle::Shape::cylinder
              : s == 2 ? Obstacle::Shape::sphere
                       : Obstacle::Shape::mesh;
  }
  switch (o.shape) {
    case Obstacle::Shape::box:
      n.expect_object({"shape", "min", "max", "wall_layers", "dummy_layers", "motion"});
      o.box = read_box(n);
      break;
    case Obstacle::Shape::cylinder: {
      n.expect_object({"shape", "center", "radius", "z", "wall_layers", "dummy_layers", "motion"});
      const auto c = read_numbers(n["center"], 2);
      o.center = {static_cast<float>(c[0]), static_cast<float>(c[1]), 0.f};
      o.radius = read_positive(n["radius"]);
      const auto z = read_numbers(n["z"], 2);
      o.z_min = static_cast<float>(z[0]);
      o.z_max = static_cast<float>(z[1]);
      if (!(o.z_min < o.z_max)) n["z"].fail_value("expected [z_min, z_max] with z_min < z_max");
      break;
    }
    case Obstacle::Shape::sphere:
      n.expect_object({"shape", "center", "radius", "wall_layers", "dummy_layers", "motion"});
      o.center = read_vec3(n["center"]);
      o.radius = read_positive(n["radius"]);
      break;
    case Obstacle::Shape::mesh:
      n.expect_object({"shape", "mesh", "scale", "rotate", "translate", "side", "wall_layers", "dummy_layers", "motion"});
      o.mesh = read_mesh_spec(n);
      if (n.has("side")) o.outside = read_choice(n["side"], {"inside", "outside"}) == 1;
      break;
  }
  if (n.has("wall_layers")) o.wall_layers = read_layers(n["wall_layers"], 1);
  if (n.has("dummy_layers")) o.dummy_layers = read_layers(n["dummy_layers"], 0);
  if (n.has("motion")) o.motion = read_motion(n["motion"]);
  return o;
}

Emitter read_emitter(const Node& n) {
  if (!n.value().is_object()) n.fail_value("expected an object");
  Emitter e;
  if (n.has("shape")) e.shape = read_choice(n["shape"], {"disc", "rect"}) == 0 ? Emitter::Shape::disc : Emitter::Shape::rect;
  n.expect_object(e.shape == Emitter::Shape::disc
                      ? std::initializer_list<const char*>{"shape", "center", "velocity", "radius", "start", "end"}
                      : std::initializer_list<const char*>{"shape", "center", "velocity", "size", "start", "end"});
  e.center = read_vec3(n["center"]);
  e.velocity = read_vec3(n["velocity"]);
  if (!(norm2(e.velocity) > 0.f)) n["velocity"].fail_value("must not be zero (the direction of the inflow)");
  if (e.shape == Emitter::Shape::disc) {
    e.radius = read_positive(n["radius"]);
  } else {
    const int axes = (e.velocity.x != 0.f) + (e.velocity.y != 0.f) + (e.velocity.z != 0.f);
    if (axes != 1) n["velocity"].fail_value("must lie along a coordinate axis for a rect emitter (use a disc otherwise)");
    const auto v = read_numbers(n["size"], 2);
    if (!(v[0] > 0 && v[1] > 0)) n["size"].fail_value("expected [a, b] with both positive");
    e.size[0] = static_cast<float>(v[0]);
    e.size[1] = static_cast<float>(v[1]);
  }
  if (n.has("start")) e.start = read_non_negative(n["start"]);
  if (n.has("end")) e.end = read_float(n["end"]);
  if (!(e.end > e.start)) n["end"].fail_value(detail::concat("must exceed start (", e.start, " s)"));
  return e;
}

Sink read_sink(const Node& n) {
  n.expect_object({"min", "max"});
  return {read_box(n)};
}

MpsSettings read_mps(const Node& n) {
  n.expect_object({"re_number_density", "re_laplacian", "collision_distance", "restitution", "surface_beta", "gamma",
                   "cg_tolerance", "cg_relative", "cg_max_iterations", "cg_jacobi", "cg_warm_start"});
  MpsSettings m;
  const auto radius = [](const Node& r) {
    // In units of l0: the nearest lattice neighbour (at 1 l0) must lie inside.
    const float v = read_float(r);
    if (!(v > 1.f)) r.fail_value("must exceed 1 (a radius in units of l0)");
    return v;
  };
  if (n.has("re_number_density")) m.re_number_density = radius(n["re_number_density"]);
  if (n.has("re_laplacian")) m.re_laplacian = radius(n["re_laplacian"]);
  if (n.has("collision_distance")) m.collision_distance = read_in_range(n["collision_distance"], 0.f, 1.f, true);
  if (n.has("restitution")) m.restitution = read_in_range(n["restitution"], 0.f, 1.f);
  if (n.has("surface_beta")) m.surface_beta = read_in_range(n["surface_beta"], 0.f, 1.f, true);
  if (n.has("gamma")) m.gamma = read_in_range(n["gamma"], 0.f, 1.f);
  if (n.has("cg_tolerance")) {
    m.cg_tolerance = read_double(n["cg_tolerance"]);
    if (!(m.cg_tolerance > 0.0)) n["cg_tolerance"].fail_value("must be positive");
  }
  if (n.has("cg_relative")) m.cg_relative = read_bool(n["cg_relative"]);
  if (n.has("cg_max_iterations"))
    m.cg_max_iterations = static_cast<int>(read_integer(n["cg_max_iterations"], 1, std::numeric_limits<int>::max()));
  if (n.has("cg_jacobi")) m.cg_jacobi = read_bool(n["cg_jacobi"]);
  if (n.has("cg_warm_start")) m.cg_warm_start = read_bool(n["cg_warm_start"]);
  return m;
}

SolverSettings read_solver(const Node& n) {
  n.expect_object({"type", "max_speed", "mps", "fgn"});
  SolverSettings s;
  if (n.has("type"))
    s.type = read_choice(n["type"], {"mps", "fgn"}) == 0 ? SolverSettings::Type::mps : SolverSettings::Type::fgn;
  if (n.has("max_speed")) s.max_speed = read_positive(n["max_speed"]);
  if (n.has("mps")) s.mps = read_mps(n["mps"]);
  if (n.has("fgn")) {
    n["fgn"].expect_object({"model"});
    if (n["fgn"].has("model")) s.fgn.model = read_string(n["fgn"]["model"]);
  }
  return s;
}

// A file named in a scene, relative to the scene file's folder (so a scene can be run from any
// working directory), as a path usable from the working directory.
std::string beside_scene(const std::string& origin, const std::string& file) {
  const std::filesystem::path p(file);
  return (p.is_absolute() ? p : (std::filesystem::path(origin).parent_path() / p).lexically_normal()).string();
}

template <class T, class Read>
std::vector<T> read_list(const Node& n, Read&& read) {
  if (!n.value().is_array()) n.fail_value("expected an array");
  std::vector<T> out;
  for (std::size_t i = 0; i < n.value().size(); ++i) out.push_back(read(n.element(i)));
  return out;
}

// nlohmann::json keeps the last of two equal keys without a word; a scene with a duplicated key is
// almost always an edit gone wrong, so the parser callback tracks key paths and reports the first.
class DuplicateKeyFinder {
 public:
  bool operator()(int, json::parse_event_t event, json& parsed) {
    using E = json::parse_event_t;
    switch (event) {
      case E::object_start: stack_.push_back({child_path(), false, 0, {}, {}}); break;
      case E::array_start: stack_.push_back({child_path(), true, 0, {}, {}}); break;
      case E::key: {
        Frame& f = stack_.back();
        f.key = parsed.get<std::string>();
        if (!f.keys.insert(f.key).second && duplicate_.empty()) duplicate_ = join_key(f.path, f.key);
        break;
      }
      case E::object_end:
      case E::array_end:
        stack_.pop_back();
        if (!stack_.empty() && stack_.back().is_array) ++stack_.back().index;
        break;
      case E::value:
        if (!stack_.empty() && stack_.back().is_array) ++stack_.back().index;
        break;
    }
    return true;
  }
  const std::string& duplicate() const { return duplicate_; }

 private:
  struct Frame {
    std::string path;
    bool is_array;
    std::size_t index;
    std::string key;
    std::set<std::string> keys;
  };
  std::string child_path() const {
    if (stack_.empty()) return "";
    const Frame& f = stack_.back();
    return f.is_array ? detail::concat(f.path, "[", f.index, "]") : join_key(f.path, f.key);
  }
  std::vector<Frame> stack_;
  std::string duplicate_;
};

json parse_json(const std::string& text, const std::string& origin) {
  // The callback is copied into the parser; keep its state outside so it can be read afterwards.
  auto finder = std::make_shared<DuplicateKeyFinder>();
  json doc;
  try {
    doc = json::parse(text, [finder](int depth, json::parse_event_t e, json& v) { return (*finder)(depth, e, v); });
  } catch (const json::parse_error& e) {
    // what() is "[json.exception.parse_error.101] parse error at line L, column C: ..."; keep the part
    // after the id and add the byte offset.
    std::string msg = e.what();
    if (const auto pos = msg.find("] "); pos != std::string::npos) msg = msg.substr(pos + 2);
    throw Error(detail::concat(origin, ": invalid JSON (byte ", e.byte, "): ", msg));
  } catch (const json::exception& e) {
    // e.g. out_of_range.406 "number overflow parsing '1e400'" (no position is reported for it)
    std::string msg = e.what();
    if (const auto pos = msg.find("] "); pos != std::string::npos) msg = msg.substr(pos + 2);
    throw Error(detail::concat(origin, ": invalid JSON: ", msg));
  }
  if (!finder->duplicate().empty()) throw Error(detail::concat(origin, ": ", finder->duplicate(), ": duplicate key"));
  return doc;
}

}  // namespace

Scene parse_scene(const std::string& json_text, const std::string& origin) {
  const json doc = parse_json(json_text, origin);
  const Node root(doc, "", origin);
  root.expect_object({"name", "description", "physics", "lattice_origin", "container", "fluid", "obstacles",
                      "emitters", "sinks", "initial_velocity", "domain", "particles_file", "solver", "run", "output"});

  Scene s;
  s.source = origin;
  s.name = std::filesystem::path(origin).stem().string();
  if (root.has("name")) {
    s.name = read_string(root["name"]);
    if (s.name.empty()) root["name"].fail_value("must not be empty");
  }
  if (root.has("description")) s.description = read_string(root["description"]);
  if (root.has("physics")) s.physics = read_physics(root["physics"]);
  if (root.has("lattice_origin")) s.lattice_origin = read_vec3(root["lattice_origin"]);
  if (root.has("container")) s.container = read_container(root["container"]);
  if (root.has("fluid")) s.fluid = read_list<FluidBlock>(root["fluid"], read_fluid);
  if (root.has("obstacles")) s.obstacles = read_list<Obstacle>(root["obstacles"], read_obstacle);
  if (root.has("emitters")) {
    s.emitters = read_list<Emitter>(root["emitters"], read_emitter);
    if (s.emitters.size() > max_emitters)
      root["emitters"].fail(detail::concat("at most ", max_emitters, " emitters, got ", s.emitters.size()));
  }
  if (root.has("sinks")) {
    s.sinks = read_list<Sink>(root["sinks"], read_sink);
    if (s.sinks.size() > max_sinks) root["sinks"].fail(detail::concat("at most ", max_sinks, " sinks, got ", s.sinks.size()));
  }
  for (std::size_t k = 0; k < s.emitters.size(); ++k)
    if (emitter_layer(s.emitters[k], s.physics.l0).empty())
      root["emitters"].element(k).fail("its layer holds no particle at l0 (smaller than l0?)");
  if (root.has("initial_velocity")) s.initial_velocity = read_velocity(root["initial_velocity"]);
  if (root.has("domain")) {
    root["domain"].expect_object({"min", "max"});
    s.domain = read_box(root["domain"]);
  }
  // Mesh files are relative to the scene file's folder, like particles_file, and must exist.
  const auto resolve_mesh = [&](MeshSpec& m, const Node& n) {
    m.file = beside_scene(origin, m.file);
    std::error_code ec;
    if (!std::filesystem::is_regular_file(m.file, ec)) n["mesh"].fail_value("no such mesh file (" + m.file + ")");
  };
  for (std::size_t i = 0; i < s.fluid.size(); ++i)
    if (s.fluid[i].shape == FluidBlock::Shape::mesh) resolve_mesh(s.fluid[i].mesh, root["fluid"].element(i));
  for (std::size_t j = 0; j < s.obstacles.size(); ++j)
    if (s.obstacles[j].shape == Obstacle::Shape::mesh) resolve_mesh(s.obstacles[j].mesh, root["obstacles"].element(j));
  if (root.has("particles_file")) {
    const Node n = root["particles_file"];
    const std::string file = read_string(n);
    if (file.empty()) n.fail_value("must not be empty");
    s.particles_file = beside_scene(origin, file);
    // Geometry keys would be silently ignored next to a particle file: refuse them instead.
    for (const char* key : {"lattice_origin", "container", "fluid", "obstacles", "initial_velocity"})
      if (root.has(key)) root[key].fail("cannot be combined with particles_file (the particles come from the file)");
  }
  if (root.has("solver")) s.solver = read_solver(root["solver"]);
  if (root.has("run")) {
    root["run"].expect_object({"steps"});
    if (root["run"].has("steps"))
      s.run.steps = read_integer(root["run"]["steps"], 0, std::numeric_limits<std::int64_t>::max());
  }
  if (root.has("output")) {
    const Node out = root["output"];
    out.expect_object({"path", "every"});
    if (out.has("path")) s.output.path = read_string(out["path"]);
    if (out.has("every")) s.output.every = read_integer(out["every"], 1, std::numeric_limits<std::int64_t>::max());
  }

  if (moving_bodies(s).size() > max_moving_bodies)
    root.fail(detail::concat("at most ", max_moving_bodies, " moving bodies (container and obstacles with a motion), got ",
                             moving_bodies(s).size()));
  if (s.fluid.empty() && !s.particles_file && !s.container.present && s.obstacles.empty() && s.emitters.empty())
    root.fail("nothing to simulate: the scene has no fluid, no emitter, no particles_file, no container and no obstacles");
  return s;
}

std::vector<Vec3> emitter_layer(const Emitter& e, float l0) {
  // Unit vectors a, b spanning the plane normal to the velocity.
  const Vec3 n = (1.f / norm(e.velocity)) * e.velocity;
  std::vector<Vec3> out;
  if (e.shape == Emitter::Shape::rect) {
    const int axis = e.velocity.x != 0.f ? 0 : e.velocity.y != 0.f ? 1 : 2;
    const int ua = axis == 0 ? 1 : 0, ub = axis == 2 ? 1 : 2;
    const auto count = [&](float extent) { return static_cast<long>(std::floor(extent / l0 + 1e-4)); };
    const long na = count(e.size[0]), nb = count(e.size[1]);
    if (static_cast<double>(na) * static_cast<double>(nb) > 1e8) return out;
    for (long j = 0; j < nb; ++j)
      for (long i = 0; i < na; ++i) {
        float c[3] = {e.center.x, e.center.y, e.center.z};
        c[ua] += (static_cast<float>(i) + 0.5f) * l0 - 0.5f * static_cast<float>(na) * l0;
        c[ub] += (static_cast<float>(j) + 0.5f) * l0 - 0.5f * static_cast<float>(nb) * l0;
        out.push_back({c[0], c[1], c[2]});
      }
    return out;
  }
  // Disc: a = the unit vector of the coordinate axis least aligned with n, made normal to it; b = n × a.
  const float ax = std::fabs(n.x), ay = std::fabs(n.y), az = std::fabs(n.z);
  const Vec3 pick = ax <= ay && ax <= az ? Vec3{1, 0, 0} : ay <= az ? Vec3{0, 1, 0} : Vec3{0, 0, 1};
  Vec3 a = pick - dot(pick, n) * n;
  a = (1.f / norm(a)) * a;
  const Vec3 b{n.y * a.z - n.z * a.y, n.z * a.x - n.x * a.z, n.x * a.y - n.y * a.x};
  const long m = static_cast<long>(std::ceil(e.radius / l0));
  if (static_cast<double>(m) * static_cast<double>(m) > 1e8) return out;
  for (long j = -m; j <= m; ++j)
    for (long i = -m; i <= m; ++i) {
      const float di = static_cast<float>(i) * l0, dj = static_cast<float>(j) * l0;
      if (di * di + dj * dj < e.radius * e.radius) out.push_back(e.center + di * a + dj * b);
    }
  return out;
}

std::int64_t emitter_layers_by(const Emitter& e, float l0, double t) {
  if (t < e.start) return 0;
  const double per_layer = static_cast<double>(l0) / static_cast<double>(norm(e.velocity));
  const double until = std::min(t, e.end) - e.start;
  if (until < 0) return 0;
  // The tolerance absorbs the rounding of float l0, dt and speeds (layer times fall on step times).
  return static_cast<std::int64_t>(std::floor(until / per_layer + 1e-6)) + 1;
}

Scene load_scene(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw Error(detail::concat(path, ": scene file not found"));
  if (std::filesystem::is_directory(path, ec)) throw Error(detail::concat(path, ": is a directory, not a scene file"));
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(detail::concat(path, ": cannot open the scene file"));
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw Error(detail::concat(path, ": cannot read the scene file"));
  return parse_scene(text.str(), path);
}

std::vector<Motion> moving_bodies(const Scene& scene) {
  std::vector<Motion> out;
  if (scene.container.present && scene.container.motion.moves()) out.push_back(scene.container.motion);
  for (const Obstacle& o : scene.obstacles)
    if (o.motion.moves()) out.push_back(o.motion);
  return out;
}

bool has_moving_boundaries(const Scene& scene) { return !moving_bodies(scene).empty(); }

std::vector<std::string> thin_wall_warnings(const Scene& scene) {
  const auto shape_name = [](Obstacle::Shape sh) {
    switch (sh) {
      case Obstacle::Shape::box: return "box";
      case Obstacle::Shape::cylinder: return "cylinder";
      case Obstacle::Shape::sphere: return "sphere";
      default: return "mesh";
    }
  };
  std::vector<std::string> out;
  const float l0 = scene.physics.l0, two = 2.f * l0 * (1.f - 1e-4f);
  const auto single_layer = [](int wall, int dummy) { return wall + dummy < 2; };
  const std::string advice = ": fluid particles can pass between its particles; give it two particle layers or more";
  if (scene.container.present && single_layer(scene.container.wall_layers, scene.container.dummy_layers))
    out.push_back(scene.origin() + ": container: one particle layer (wall_layers + dummy_layers = 1)" + advice);
  for (std::size_t j = 0; j < scene.obstacles.size(); ++j) {
    const Obstacle& o = scene.obstacles[j];
    const std::string name = detail::concat(scene.origin(), ": obstacles[", j, "] (", shape_name(o.shape), ")");
    if (single_layer(o.wall_layers, o.dummy_layers)) {
      out.push_back(name + ": one particle layer (wall_layers + dummy_layers = 1)" + advice);
      continue;
    }
    std::string thin;
    if (o.shape == Obstacle::Shape::box) {
      const Vec3 d = o.box.max - o.box.min;
      if (d.x < two) thin += "x";
      if (d.y < two) thin += thin.empty() ? "y" : ", y";
      if (d.z < two) thin += thin.empty() ? "z" : ", z";
      if (!thin.empty()) thin = "less than 2 l0 across " + thin;
    } else if ((o.shape == Obstacle::Shape::cylinder || o.shape == Obstacle::Shape::sphere) && o.radius < two) {
      thin = detail::concat("radius ", o.radius, " m, less than 2 l0");
    }
    if (!thin.empty()) out.push_back(name + ": one particle thick (" + thin + ")" + advice);
  }
  return out;
}

std::size_t emitted_in_steps(const Scene& scene, std::int64_t steps) {
  std::size_t n = 0;
  if (steps <= 0) return 0;
  for (const Emitter& e : scene.emitters)
    n += emitter_layer(e, scene.physics.l0).size() *
         static_cast<std::size_t>(emitter_layers_by(e, scene.physics.l0, static_cast<double>(steps - 1) * scene.physics.dt));
  return n;
}

}  // namespace fgn
