// Training dataset files (docs/dataset_format.md).
#include "fgn/dataset.hpp"

#include <chrono>
#include <cstdio>
#include <utility>

#include "fgn/build_info.hpp"
#include "fgn/config.hpp"
#include "fgn/error.hpp"
#include "hdf5_util.hpp"

namespace fgn {

namespace {

constexpr const char* format_name = "fgn-dataset";
constexpr hsize_t chunk_rows = 32768;

std::string scene_group_name(std::size_t k) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%03zu", k);
  return buf;
}

const float* floats(const std::vector<Vec3>& v) { return reinterpret_cast<const float*>(v.data()); }
float* floats(std::vector<Vec3>& v) { return reinterpret_cast<float*>(v.data()); }

// The per-frame arrays of a scene, extendible along rows.
struct SceneDatasets {
  h5::Group group;
  h5::Dataset step, fluid_offset, fluid_count, wall_offset, wall_count;
  h5::Dataset id, x, v, a_adv, dv, n_star, p;
  h5::Dataset wall_index, wall_n_star, wall_p;
};

}  // namespace

DatasetSceneInfo dataset_scene_info(const Scene& scene, const LatticeConstants& lattice, const std::string& split) {
  DatasetSceneInfo info;
  info.name = scene.name;
  info.source = scene.source;
  info.split = split;
  info.physics = scene.physics;
  info.mps = scene.solver.mps;
  info.lattice = lattice;
  return info;
}

Scene scene_of(const DatasetSceneInfo& info) {
  Scene s;
  s.name = info.name;
  s.source = info.source;
  s.physics = info.physics;
  s.solver.mps = info.mps;
  return s;
}

IntermediateStates intermediate_states(const LabelFrame& f, float dt) {
  const std::size_t n = f.fluid();
  IntermediateStates s;
  s.x_star.resize(n);
  s.v_star.resize(n);
  s.x_2star.resize(n);
  s.v_2star.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    // The operations of detail/mps_ops.hpp (AdvectOp, ApplyCollisionOp), in the same order.
    const Vec3 vs = f.v[i] + dt * f.a_adv[i];
    const Vec3 xs = f.x[i] + dt * vs;
    s.v_star[i] = vs;
    s.x_star[i] = xs;
    s.v_2star[i] = vs + f.dv[i];
    s.x_2star[i] = xs + dt * f.dv[i];
  }
  return s;
}

// ---- writer -------------------------------------------------------------------------------------

struct DatasetWriter::Impl {
  std::string path;
  h5::File file;
  h5::Group scenes;
  std::size_t scene_count = 0;
  bool in_scene = false;
  SceneDatasets ds;
  std::int64_t frames = 0, fluid_rows = 0, wall_rows = 0, last_step = -1;
  DatasetSceneInfo info;
};

DatasetWriter::DatasetWriter(const std::string& path, bool overwrite) : impl_(std::make_unique<Impl>()) {
  impl_->path = path;
  impl_->file = h5::create_file(path, overwrite);
  h5::write_attribute_string(impl_->file, "format", format_name);
  h5::write_attribute_int64(impl_->file, "format_version", dataset_format_version);
  h5::write_attribute_string(impl_->file, "git_commit", git_commit());
  h5::write_attribute_string(impl_->file, "fgn_version", version_string);
  h5::write_attribute_string(impl_->file, "created", utc_timestamp());
  impl_->scenes = h5::create_group(impl_->file, "scenes");
}

DatasetWriter::~DatasetWriter() {
  try {
    close();
  } catch (...) {
  }
}
DatasetWriter::DatasetWriter(DatasetWriter&&) noexcept = default;
DatasetWriter& DatasetWriter::operator=(DatasetWriter&&) noexcept = default;

void DatasetWriter::begin_scene(const DatasetSceneInfo& info, const HostParticles& particles) {
  Impl& m = *impl_;
  FGN_EXPECTS(m.file.valid(), m.path, ": dataset writer is closed");
  FGN_EXPECTS(!m.in_scene, m.path, ": begin_scene while scene '", m.info.name, "' is open");
  m.info = info;
  m.ds = SceneDatasets{};
  m.ds.group = h5::create_group(m.scenes, scene_group_name(m.scene_count));
  hid_t g = m.ds.group;
  h5::write_attribute_string(g, "name", info.name);
  h5::write_attribute_string(g, "source", info.source);
  h5::write_attribute_string(g, "split", info.split);
  h5::write_attribute_double(g, "l0", info.physics.l0);
  h5::write_attribute_double(g, "dt", info.physics.dt);
  h5::write_attribute_double(g, "density", info.physics.density);
  h5::write_attribute_double(g, "viscosity", info.physics.viscosity);
  h5::write_attribute_doubles(g, "gravity", {info.physics.gravity.x, info.physics.gravity.y, info.physics.gravity.z});
  h5::write_attribute_double(g, "re_number_density", info.mps.re_number_density);
  h5::write_attribute_double(g, "re_laplacian", info.mps.re_laplacian);
  h5::write_attribute_double(g, "collision_distance", info.mps.collision_distance);
  h5::write_attribute_double(g, "restitution", info.mps.restitution);
  h5::write_attribute_double(g, "surface_beta", info.mps.surface_beta);
  h5::write_attribute_double(g, "gamma", info.mps.gamma);
  h5::write_attribute_double(g, "cg_tolerance", info.mps.cg_tolerance);
  h5::write_attribute_double(g, "n0", info.lattice.n0);
  h5::write_attribute_double(g, "n0_lap", info.lattice.n0_lap);
  h5::write_attribute_double(g, "lambda", info.lattice.lambda);

  // Static boundary, once.
  std::vector<Vec3> bpos;
  std::vector<std::uint8_t> bkind;
  for (std::size_t i = 0; i < particles.size(); ++i) {
    if (particles.kind[i] == ParticleKind::fluid) continue;
    bpos.push_back(particles.position[i]);
    bkind.push_back(static_cast<std::uint8_t>(particles.kind[i]));
  }
  h5::Group b = h5::create_group(g, "boundary");
  h5::DatasetOptions packed;
  packed.chunk_rows = std::max<hsize_t>(1, std::min<hsize_t>(chunk_rows, bpos.size()));
  packed.compress = true;
  h5::write_dataset(b, "position", floats(bpos), bpos.size(), 3, packed);
  h5::write_dataset(b, "kind", bkind.data(), bkind.size(), 0, packed);

  h5::DatasetOptions table;
  table.chunk_rows = 1024;
  table.extendible = true;
  h5::Group fr = h5::create_group(g, "frames");
  m.ds.step = h5::create_dataset<std::int64_t>(fr, "step", 0, 0, table);
  m.ds.fluid_offset = h5::create_dataset<std::int64_t>(fr, "fluid_offset", 0, 0, table);
  m.ds.fluid_count = h5::create_dataset<std::int64_t>(fr, "fluid_count", 0, 0, table);
  m.ds.wall_offset = h5::create_dataset<std::int64_t>(fr, "wall_offset", 0, 0, table);
  m.ds.wall_count = h5::create_dataset<std::int64_t>(fr, "wall_count", 0, 0, table);
  h5::DatasetOptions rows;
  rows.chunk_rows = chunk_rows;
  rows.extendible = true;
  rows.compress = true;
  h5::Group f = h5::create_group(g, "fluid");
  m.ds.id = h5::create_dataset<std::uint32_t>(f, "id", 0, 0, rows);
  m.ds.x = h5::create_dataset<float>(f, "x", 0, 3, rows);
  m.ds.v = h5::create_dataset<float>(f, "v", 0, 3, rows);
  m.ds.a_adv = h5::create_dataset<float>(f, "a_adv", 0, 3, rows);
  m.ds.dv = h5::create_dataset<float>(f, "dv", 0, 3, rows);
  m.ds.n_star = h5::create_dataset<float>(f, "n_star", 0, 0, rows);
  m.ds.p = h5::create_dataset<float>(f, "p", 0, 0, rows);
  h5::Group w = h5::create_group(g, "wall");
  m.ds.wall_index = h5::create_dataset<std::uint32_t>(w, "index", 0, 0, rows);
  m.ds.wall_n_star = h5::create_dataset<float>(w, "n_star", 0, 0, rows);
  m.ds.wall_p = h5::create_dataset<float>(w, "p", 0, 0, rows);
  m.frames = m.fluid_rows = m.wall_rows = 0;
  m.last_step = -1;
  m.in_scene = true;
}

void DatasetWriter::write_frame(const LabelFrame& f) {
  Impl& m = *impl_;
  FGN_EXPECTS(m.in_scene, m.path, ": write_frame outside a scene");
  const std::size_t n = f.fluid(), nw = f.wall_index.size();
  FGN_EXPECTS(f.x.size() == n && f.v.size() == n && f.a_adv.size() == n && f.dv.size() == n && f.n_star.size() == n &&
                  f.p.size() == n && f.wall_n_star.size() == nw && f.wall_p.size() == nw,
              m.path, ": frame of step ", f.step, " has arrays of different lengths");
  FGN_EXPECTS(f.step > m.last_step, m.path, ": frame steps must increase (", f.step, " after ", m.last_step, ")");
  const auto r0 = static_cast<hsize_t>(m.fluid_rows), w0 = static_cast<hsize_t>(m.wall_rows);
  if (n > 0) {
    h5::write_rows_extending(m.ds.id, r0, f.id.data(), n);
    h5::write_rows_extending(m.ds.x, r0, floats(f.x), n);
    h5::write_rows_extending(m.ds.v, r0, floats(f.v), n);
    h5::write_rows_extending(m.ds.a_adv, r0, floats(f.a_adv), n);
    h5::write_rows_extending(m.ds.dv, r0, floats(f.dv), n);
    h5::write_rows_extending(m.ds.n_star, r0, f.n_star.data(), n);
    h5::write_rows_extending(m.ds.p, r0, f.p.data(), n);
  }
  if (nw > 0) {
    h5::write_rows_extending(m.ds.wall_index, w0, f.wall_index.data(), nw);
    h5::write_rows_extending(m.ds.wall_n_star, w0, f.wall_n_star.data(), nw);
    h5::write_rows_extending(m.ds.wall_p, w0, f.wall_p.data(), nw);
  }
  const auto k = static_cast<hsize_t>(m.frames);
  const std::int64_t vals[5] = {f.step, m.fluid_rows, static_cast<std::int64_t>(n), m.wall_rows,
                                static_cast<std::int64_t>(nw)};
  h5::write_rows_extending(m.ds.step, k, &vals[0], 1);
  h5::write_rows_extending(m.ds.fluid_offset, k, &vals[1], 1);
  h5::write_rows_extending(m.ds.fluid_count, k, &vals[2], 1);
  h5::write_rows_extending(m.ds.wall_offset, k, &vals[3], 1);
  h5::write_rows_extending(m.ds.wall_count, k, &vals[4], 1);
  m.fluid_rows += static_cast<std::int64_t>(n);
  m.wall_rows += static_cast<std::int64_t>(nw);
  ++m.frames;
  m.last_step = f.step;
}

void DatasetWriter::end_scene(const std::string& stopped) {
  Impl& m = *impl_;
  if (!m.in_scene) return;
  h5::write_attribute_int64(m.ds.group, "frames", m.frames);
  h5::write_attribute_string(m.ds.group, "stopped", stopped);
  m.ds = SceneDatasets{};
  m.in_scene = false;
  ++m.scene_count;
  h5::check(H5Fflush(m.file, H5F_SCOPE_GLOBAL), m.path, "flush");
}

void DatasetWriter::close() {
  if (!impl_ || !impl_->file.valid()) return;
  end_scene();
  impl_->scenes.reset();
  h5::check(impl_->file.close(), impl_->path, "close");
}

std::size_t DatasetWriter::scenes_written() const { return impl_->scene_count; }
std::size_t DatasetWriter::frames_in_scene() const { return static_cast<std::size_t>(impl_->frames); }

// ---- reader -------------------------------------------------------------------------------------

struct DatasetReader::Impl {
  std::string path;
  h5::File file;
  struct SceneData {
    DatasetSceneInfo info;
    HostParticles boundary;
    std::vector<std::int64_t> step, fluid_offset, fluid_count, wall_offset, wall_count;
    h5::Group group;
    h5::Dataset id, x, v, a_adv, dv, n_star, p, wall_index, wall_n_star, wall_p;
  };
  std::vector<SceneData> scenes;
};

DatasetReader::DatasetReader(const std::string& path) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.path = path;
  m.file = h5::open_file(path, H5F_ACC_RDONLY);
  FGN_EXPECTS(h5::has_attribute(m.file, "format") && h5::read_attribute_string(m.file, "format") == format_name, path,
              ": not an fgn dataset (root attribute 'format' is not '", format_name, "')");
  const std::int64_t version = h5::read_attribute_int64(m.file, "format_version");
  FGN_EXPECTS(version == dataset_format_version, path, ": dataset format_version ", version,
              " is not supported (this build reads version ", dataset_format_version, ")");
  h5::Group scenes = h5::open_group(m.file, "scenes");
  for (std::size_t k = 0;; ++k) {
    const std::string name = scene_group_name(k);
    if (!h5::exists(scenes, name)) break;
    Impl::SceneData s;
    s.group = h5::open_group(scenes, name);
    hid_t g = s.group;
    DatasetSceneInfo& info = s.info;
    info.name = h5::read_attribute_string(g, "name");
    info.source = h5::read_attribute_string(g, "source");
    info.split = h5::read_attribute_string(g, "split");
    info.physics.l0 = static_cast<float>(h5::read_attribute_double(g, "l0"));
    info.physics.dt = static_cast<float>(h5::read_attribute_double(g, "dt"));
    info.physics.density = static_cast<float>(h5::read_attribute_double(g, "density"));
    info.physics.viscosity = static_cast<float>(h5::read_attribute_double(g, "viscosity"));
    const auto grav = h5::read_attribute_doubles(g, "gravity");
    FGN_EXPECTS(grav.size() == 3, h5::where(g), ": attribute 'gravity' must hold 3 values");
    info.physics.gravity = {static_cast<float>(grav[0]), static_cast<float>(grav[1]), static_cast<float>(grav[2])};
    info.mps.re_number_density = static_cast<float>(h5::read_attribute_double(g, "re_number_density"));
    info.mps.re_laplacian = static_cast<float>(h5::read_attribute_double(g, "re_laplacian"));
    info.mps.collision_distance = static_cast<float>(h5::read_attribute_double(g, "collision_distance"));
    info.mps.restitution = static_cast<float>(h5::read_attribute_double(g, "restitution"));
    info.mps.surface_beta = static_cast<float>(h5::read_attribute_double(g, "surface_beta"));
    info.mps.gamma = static_cast<float>(h5::read_attribute_double(g, "gamma"));
    info.mps.cg_tolerance = h5::read_attribute_double(g, "cg_tolerance");
    info.lattice.n0 = h5::read_attribute_double(g, "n0");
    info.lattice.n0_lap = h5::read_attribute_double(g, "n0_lap");
    info.lattice.lambda = h5::read_attribute_double(g, "lambda");
    info.stopped = h5::has_attribute(g, "stopped") ? h5::read_attribute_string(g, "stopped") : "";

    h5::Dataset bp = h5::open_dataset(g, "boundary/position");
    h5::Dataset bk = h5::open_dataset(g, "boundary/kind");
    const hsize_t nb = h5::require<float>(bp, 3);
    FGN_EXPECTS(h5::require<std::uint8_t>(bk, 0) == nb, h5::where(bk), ": ", h5::require<std::uint8_t>(bk, 0),
                " kinds for ", nb, " boundary positions");
    const auto pos = h5::read_all<float>(bp, 3);
    const auto kinds = h5::read_all<std::uint8_t>(bk, 0);
    for (hsize_t i = 0; i < nb; ++i) {
      FGN_EXPECTS(kinds[i] == 2 || kinds[i] == 3, h5::where(bk), ": row ", i, " has kind ", int(kinds[i]),
                  " (boundary particles are 2 wall or 3 dummy)");
      s.boundary.push_back({pos[3 * i], pos[3 * i + 1], pos[3 * i + 2]}, {}, static_cast<ParticleKind>(kinds[i]));
    }
    auto table = [&](const char* n) {
      h5::Dataset d = h5::open_dataset(g, std::string("frames/") + n);
      h5::require<std::int64_t>(d, 0);
      return h5::read_all<std::int64_t>(d, 0);
    };
    s.step = table("step");
    s.fluid_offset = table("fluid_offset");
    s.fluid_count = table("fluid_count");
    s.wall_offset = table("wall_offset");
    s.wall_count = table("wall_count");
    const std::size_t nf = s.step.size();
    FGN_EXPECTS(s.fluid_offset.size() == nf && s.fluid_count.size() == nf && s.wall_offset.size() == nf &&
                    s.wall_count.size() == nf,
                h5::where(g), ": frame tables differ in length");
    auto open_rows = [&](const char* n, hsize_t cols, bool is_u32, std::int64_t need) {
      h5::Dataset d = h5::open_dataset(g, n);
      const hsize_t rows = is_u32 ? h5::require<std::uint32_t>(d, cols) : h5::require<float>(d, cols);
      FGN_EXPECTS(static_cast<std::int64_t>(rows) >= need, h5::where(d), ": holds ", rows, " rows, the frame table needs ",
                  need);
      return d;
    };
    const std::int64_t fluid_need = nf ? s.fluid_offset.back() + s.fluid_count.back() : 0;
    const std::int64_t wall_need = nf ? s.wall_offset.back() + s.wall_count.back() : 0;
    for (std::size_t f = 0; f < nf; ++f)
      FGN_EXPECTS(s.fluid_offset[f] >= 0 && s.fluid_count[f] >= 0 && s.wall_offset[f] >= 0 && s.wall_count[f] >= 0 &&
                      s.fluid_offset[f] + s.fluid_count[f] <= fluid_need && s.wall_offset[f] + s.wall_count[f] <= wall_need,
                  h5::where(g), ": frame ", f, " has an inconsistent offset or count");
    s.id = open_rows("fluid/id", 0, true, fluid_need);
    s.x = open_rows("fluid/x", 3, false, fluid_need);
    s.v = open_rows("fluid/v", 3, false, fluid_need);
    s.a_adv = open_rows("fluid/a_adv", 3, false, fluid_need);
    s.dv = open_rows("fluid/dv", 3, false, fluid_need);
    s.n_star = open_rows("fluid/n_star", 0, false, fluid_need);
    s.p = open_rows("fluid/p", 0, false, fluid_need);
    s.wall_index = open_rows("wall/index", 0, true, wall_need);
    s.wall_n_star = open_rows("wall/n_star", 0, false, wall_need);
    s.wall_p = open_rows("wall/p", 0, false, wall_need);
    m.scenes.push_back(std::move(s));
  }
}

DatasetReader::~DatasetReader() = default;
DatasetReader::DatasetReader(DatasetReader&&) noexcept = default;
DatasetReader& DatasetReader::operator=(DatasetReader&&) noexcept = default;

std::size_t DatasetReader::num_scenes() const { return impl_->scenes.size(); }
const DatasetSceneInfo& DatasetReader::scene(std::size_t k) const {
  FGN_EXPECTS(k < impl_->scenes.size(), impl_->path, ": no scene ", k, " (", impl_->scenes.size(), " scenes)");
  return impl_->scenes[k].info;
}
std::size_t DatasetReader::num_frames(std::size_t k) const {
  scene(k);
  return impl_->scenes[k].step.size();
}
const HostParticles& DatasetReader::boundary(std::size_t k) const {
  scene(k);
  return impl_->scenes[k].boundary;
}
const std::string& DatasetReader::path() const { return impl_->path; }

LabelFrame DatasetReader::read_frame(std::size_t k, std::size_t f) const {
  FGN_EXPECTS(f < num_frames(k), impl_->path, ": scene ", k, " has no frame ", f, " (", num_frames(k), " frames)");
  const auto& s = impl_->scenes[k];
  LabelFrame out;
  out.step = s.step[f];
  const auto r0 = static_cast<hsize_t>(s.fluid_offset[f]), n = static_cast<hsize_t>(s.fluid_count[f]);
  const auto w0 = static_cast<hsize_t>(s.wall_offset[f]), nw = static_cast<hsize_t>(s.wall_count[f]);
  out.id.resize(n);
  out.x.resize(n);
  out.v.resize(n);
  out.a_adv.resize(n);
  out.dv.resize(n);
  out.n_star.resize(n);
  out.p.resize(n);
  out.wall_index.resize(nw);
  out.wall_n_star.resize(nw);
  out.wall_p.resize(nw);
  if (n > 0) {
    h5::read_rows(s.id, r0, n, out.id.data());
    h5::read_rows(s.x, r0, n, floats(out.x));
    h5::read_rows(s.v, r0, n, floats(out.v));
    h5::read_rows(s.a_adv, r0, n, floats(out.a_adv));
    h5::read_rows(s.dv, r0, n, floats(out.dv));
    h5::read_rows(s.n_star, r0, n, out.n_star.data());
    h5::read_rows(s.p, r0, n, out.p.data());
  }
  if (nw > 0) {
    h5::read_rows(s.wall_index, w0, nw, out.wall_index.data());
    h5::read_rows(s.wall_n_star, w0, nw, out.wall_n_star.data());
    h5::read_rows(s.wall_p, w0, nw, out.wall_p.data());
  }
  for (std::uint32_t wi : out.wall_index)
    FGN_EXPECTS(wi < s.boundary.size(), impl_->path, ": scene ", k, " frame ", f, ": wall index ", wi,
                " is outside the ", s.boundary.size(), " boundary particles");
  return out;
}

}  // namespace fgn
