// Checkpoint files (docs/checkpoint_format.md): a solver state and the run it belongs to, written to
// a temporary file and renamed over the previous checkpoint, so that a kill at any moment leaves one
// complete checkpoint (the old or the new one).
#include "fgn/checkpoint.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <system_error>
#include <utility>

#include "fgn/build_info.hpp"
#include "fgn/config.hpp"
#include "fgn/error.hpp"
#include "hdf5_util.hpp"

namespace fgn {
namespace {

static_assert(sizeof(Vec3) == 3 * sizeof(float), "Vec3 arrays are written as (N, 3) float32");
static_assert(sizeof(ParticleKind) == 1, "kinds are written as uint8");

constexpr const char* format_name = "fgn-checkpoint";

std::string format_value(double v, int digits) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.*g", digits, v);
  return buf;
}

// Two values for a message: as short as they can be while they still read as different.
std::pair<std::string, std::string> format_pair(double a, double b) {
  for (int digits : {6, 9, 17})
    if (format_value(a, digits) != format_value(b, digits) || digits == 17)
      return {format_value(a, digits), format_value(b, digits)};
  return {};
}

const float* floats(const std::vector<Vec3>& v) { return reinterpret_cast<const float*>(v.data()); }
float* floats(std::vector<Vec3>& v) { return reinterpret_cast<float*>(v.data()); }

}  // namespace

std::string checkpoint_path(const std::string& trajectory) {
  return std::filesystem::path(trajectory).replace_extension(".ckpt.h5").string();
}

std::string file_content_hash(const std::vector<std::string>& paths) {
  // FNV-1a, 64 bit.
  std::uint64_t h = 14695981039346656037ull;
  std::vector<char> buf(1 << 16);
  for (const std::string& path : paths) {
    std::ifstream in(path, std::ios::binary);
    FGN_EXPECTS(in.good(), path, ": cannot read the file to hash it");
    while (in) {
      in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
      const std::streamsize got = in.gcount();
      for (std::streamsize i = 0; i < got; ++i) {
        h ^= static_cast<unsigned char>(buf[static_cast<std::size_t>(i)]);
        h *= 1099511628211ull;
      }
    }
    FGN_EXPECTS(in.eof(), path, ": read error while hashing the file");
  }
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(h));
  return std::string("fnv1a64:") + hex;
}

void write_checkpoint(const std::string& path, const Checkpoint& ck) {
  const SolverState& s = ck.state;
  check_solver_state(s, path);
  const std::string tmp = path + ".tmp";
  std::error_code ec;
  try {
    h5::File file = h5::create_file(tmp, /*overwrite=*/true);
    const hsize_t n = s.particles.size();
    h5::create_group(file, "particles");
    h5::write_dataset<float>(file, "/particles/position", floats(s.particles.position), n, 3);
    h5::write_dataset<float>(file, "/particles/velocity", floats(s.particles.velocity), n, 3);
    h5::write_dataset<std::uint8_t>(file, "/particles/kind",
                                    reinterpret_cast<const std::uint8_t*>(s.particles.kind.data()), n, 0);
    h5::write_dataset<float>(file, "/particles/pressure", s.pressure.data(), n, 0);
    h5::write_dataset<float>(file, "/particles/number_density", s.number_density.data(), n, 0);
    h5::write_dataset<std::uint32_t>(file, "/particles/id", s.id.data(), n, 0);

    const CheckpointRun& r = ck.run;
    h5::write_attribute_string(file, "format", format_name);
    h5::write_attribute_int64(file, "format_version", checkpoint_format_version);
    h5::write_attribute_int64(file, "step", s.step);
    h5::write_attribute_double(file, "time", static_cast<double>(s.step) * r.dt);
    h5::write_attribute_int64(file, "removed", static_cast<std::int64_t>(s.removed));
    h5::write_attribute_double(file, "n0", s.lattice.n0);
    h5::write_attribute_double(file, "n0_lap", s.lattice.n0_lap);
    h5::write_attribute_double(file, "lambda", s.lattice.lambda);
    h5::write_attribute_int64(file, "reference_particle", static_cast<std::int64_t>(s.lattice.reference_particle));
    h5::write_attribute_doubles(file, "domain_min", {s.domain.min.x, s.domain.min.y, s.domain.min.z});
    h5::write_attribute_doubles(file, "domain_max", {s.domain.max.x, s.domain.max.y, s.domain.max.z});
    h5::write_attribute_string(file, "solver", r.solver);
    h5::write_attribute_string(file, "backend", r.backend);
    h5::write_attribute_string(file, "scene_file", r.scene_file);
    h5::write_attribute_string(file, "scene_hash", r.scene_hash);
    h5::write_attribute_string(file, "scene_text", ck.scene_text);
    h5::write_attribute_string(file, "model_file", r.model_file);
    h5::write_attribute_string(file, "model_hash", r.model_hash);
    h5::write_attribute_double(file, "dt", r.dt);
    h5::write_attribute_double(file, "cg_tolerance", r.cg_tolerance);
    h5::write_attribute_int64(file, "cg_max_iterations", r.cg_max_iterations);
    h5::write_attribute_int64(file, "guard", r.guard ? 1 : 0);
    h5::write_attribute_string(file, "git_commit", git_commit());
    h5::write_attribute_string(file, "created", utc_timestamp());
    h5::write_attribute_string(file, "fgn_version", version_string);
    h5::check(file.close(), tmp, "cannot close the new checkpoint file");
  } catch (const Error& e) {
    std::filesystem::remove(tmp, ec);
    throw Error(std::string("cannot write checkpoint ") + path + ": " + e.what());
  }
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
    throw Error(path + ": cannot replace the checkpoint: " + ec.message());
  }
}

Checkpoint read_checkpoint(const std::string& path) {
  const auto bad = [&](const std::string& what) { return Error(path + ": " + what); };
  h5::File file;
  try {
    file = h5::open_file(path, H5F_ACC_RDONLY);
  } catch (const Error& e) {
    throw Error(std::string("cannot read checkpoint: ") + e.what());
  }
  if (!h5::has_attribute(file, "format") || h5::read_attribute_string(file, "format") != format_name)
    throw bad(std::string("not an fgn checkpoint file (no 'format' attribute \"") + format_name + "\")");
  const std::int64_t version = h5::read_attribute_int64(file, "format_version");
  if (version != checkpoint_format_version)
    throw bad("unsupported checkpoint format_version " + std::to_string(version) + " (this build reads version " +
              std::to_string(checkpoint_format_version) + ")");

  Checkpoint ck;
  SolverState& s = ck.state;
  CheckpointRun& r = ck.run;
  s.step = h5::read_attribute_int64(file, "step");
  const std::int64_t removed = h5::read_attribute_int64(file, "removed");
  if (removed < 0) throw bad("negative removed count " + std::to_string(removed));
  s.removed = static_cast<std::size_t>(removed);
  s.lattice.n0 = h5::read_attribute_double(file, "n0");
  s.lattice.n0_lap = h5::read_attribute_double(file, "n0_lap");
  s.lattice.lambda = h5::read_attribute_double(file, "lambda");
  const std::int64_t ref = h5::read_attribute_int64(file, "reference_particle");
  s.lattice.reference_particle = static_cast<std::size_t>(std::max<std::int64_t>(ref, 0));
  const std::vector<double> lo = h5::read_attribute_doubles(file, "domain_min");
  const std::vector<double> hi = h5::read_attribute_doubles(file, "domain_max");
  if (lo.size() != 3 || hi.size() != 3) throw bad("domain_min and domain_max must have 3 elements");
  s.domain.min = {static_cast<float>(lo[0]), static_cast<float>(lo[1]), static_cast<float>(lo[2])};
  s.domain.max = {static_cast<float>(hi[0]), static_cast<float>(hi[1]), static_cast<float>(hi[2])};
  r.solver = h5::read_attribute_string(file, "solver");
  r.backend = h5::read_attribute_string(file, "backend");
  r.scene_file = h5::read_attribute_string(file, "scene_file");
  r.scene_hash = h5::read_attribute_string(file, "scene_hash");
  ck.scene_text = h5::read_attribute_string(file, "scene_text");
  r.model_file = h5::read_attribute_string(file, "model_file");
  r.model_hash = h5::read_attribute_string(file, "model_hash");
  r.dt = h5::read_attribute_double(file, "dt");
  r.cg_tolerance = h5::read_attribute_double(file, "cg_tolerance");
  r.cg_max_iterations = h5::read_attribute_int64(file, "cg_max_iterations");
  r.guard = h5::read_attribute_int64(file, "guard") != 0;
  ck.git_commit = h5::read_attribute_string(file, "git_commit");
  ck.created = h5::read_attribute_string(file, "created");

  h5::Dataset pos = h5::open_dataset(file, "/particles/position");
  const hsize_t n = h5::require<float>(pos, 3);
  const auto rows = [&](hsize_t got, const char* name) {
    if (got != n)
      throw bad(std::string("/particles/") + name + " has " + std::to_string(got) + " rows, /particles/position " +
                std::to_string(n));
  };
  h5::Dataset vel = h5::open_dataset(file, "/particles/velocity");
  h5::Dataset kind = h5::open_dataset(file, "/particles/kind");
  h5::Dataset prs = h5::open_dataset(file, "/particles/pressure");
  h5::Dataset nd = h5::open_dataset(file, "/particles/number_density");
  h5::Dataset id = h5::open_dataset(file, "/particles/id");
  rows(h5::require<float>(vel, 3), "velocity");
  rows(h5::require<std::uint8_t>(kind, 0), "kind");
  rows(h5::require<float>(prs, 0), "pressure");
  rows(h5::require<float>(nd, 0), "number_density");
  rows(h5::require<std::uint32_t>(id, 0), "id");
  const std::size_t count = static_cast<std::size_t>(n);
  s.particles.position.resize(count);
  s.particles.velocity.resize(count);
  s.particles.kind.resize(count);
  s.pressure.resize(count);
  s.number_density.resize(count);
  s.id.resize(count);
  h5::read_rows<float>(pos, 0, n, floats(s.particles.position));
  h5::read_rows<float>(vel, 0, n, floats(s.particles.velocity));
  h5::read_rows<std::uint8_t>(kind, 0, n, reinterpret_cast<std::uint8_t*>(s.particles.kind.data()));
  h5::read_rows<float>(prs, 0, n, s.pressure.data());
  h5::read_rows<float>(nd, 0, n, s.number_density.data());
  h5::read_rows<std::uint32_t>(id, 0, n, s.id.data());
  check_solver_state(s, path);
  return ck;
}

std::vector<std::string> checkpoint_mismatches(const CheckpointRun& saved, const CheckpointRun& now) {
  std::vector<std::string> d;
  const auto differ = [&](const std::string& what, const std::string& a, const std::string& b) {
    d.push_back(what + " is " + a + " in the checkpoint, " + b + " now");
  };
  if (saved.solver != now.solver) differ("the solver", saved.solver, now.solver);
  if (saved.backend != now.backend)
    differ("the backend", saved.backend, now.backend + " (pass --backend " + saved.backend + ")");
  if (saved.scene_hash != now.scene_hash)
    d.push_back("the scene file " + now.scene_file + " (content " + now.scene_hash +
                ") differs from the one the checkpoint was written from (" + saved.scene_file + ", content " +
                saved.scene_hash + ")");
  if (saved.solver == now.solver && now.solver == "fgn" && saved.model_hash != now.model_hash)
    d.push_back("the model " + now.model_file + " (content " + now.model_hash +
                ") differs from the one the checkpoint was written with (" + saved.model_file + ", content " +
                saved.model_hash + ")");
  if (saved.dt != now.dt) {
    const auto [a, b] = format_pair(saved.dt, now.dt);
    differ("dt", a + " s", b + " s");
  }
  if (saved.solver == now.solver && now.solver == "mps") {
    if (saved.cg_tolerance != now.cg_tolerance) {
      const auto [a, b] = format_pair(saved.cg_tolerance, now.cg_tolerance);
      differ("the CG tolerance", a, b);
    }
    if (saved.cg_max_iterations != now.cg_max_iterations)
      differ("the CG iteration cap", std::to_string(saved.cg_max_iterations), std::to_string(now.cg_max_iterations));
  }
  if (saved.guard != now.guard) differ("guard mode", saved.guard ? "on" : "off", now.guard ? "on" : "off");
  return d;
}

}  // namespace fgn
