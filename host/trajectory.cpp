// Trajectory files (docs/trajectory_format.md).
//
// Kill safety. The file is created with the newest HDF5 format, every dataset is made up front, and
// the constructor closes the file again. Each frame is then appended in a session of its own:
// open in SWMR-write mode, grow and write the /fluid arrays and flush each of them, flush the file,
// then grow and write the /frames table (count last) and flush it, close. Why:
//  - SWMR mode makes HDF5 order its metadata writes (flush dependencies) so that the file is
//    consistent at every instant between two writes, and H5Dflush puts a dataset's data before its
//    new extent; the file flush keeps particle data and table entries out of any single write().
//    A kill between two writes therefore leaves /frames entries that point at data on disk.
//  - A kill can also stop inside a write(): Linux copies it into the page cache page by page and
//    gives up between pages. Blocks rewritten in place (chunk index blocks holding older frames'
//    chunks) would then be left half new and fail their checksum. Paged aggregation with the OS
//    page size keeps every metadata block smaller than a page within one page, so such a write is
//    all or nothing. Data already listed is never rewritten with other bytes: uncompressed chunks
//    are written in place, old elements with their old bytes; compressed frames start on a fresh
//    chunk, so no written chunk is re-encoded.
//  - Between frames the file is closed, so its superblock carries no "open for writing" flags. A
//    run killed while computing (nearly all of its time) leaves a file any HDF5 reader opens,
//    h5py.File(path, "r") included. Killed inside a frame write, the flags stay set; HDF5 1.10 then
//    refuses a plain open, while a SWMR-read open works, which TrajectoryReader uses.
//  - Entries of /frames not written yet read as fill values (-1 offset and count, INT64_MIN step,
//    NaN time), so a reader that sees a grown table before its values recognises the unfinished
//    frame.
// File locking is off for the writer: a reader that holds the file open between frames (and the
// flock() HDF5 takes) must not make the next frame's open fail.
#include "fgn/trajectory.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <system_error>
#include <thread>

#include "fgn/build_info.hpp"
#include "fgn/config.hpp"
#include "fgn/error.hpp"
#include "hdf5_util.hpp"

namespace fgn {
namespace {

static_assert(sizeof(Vec3) == 3 * sizeof(float), "Vec3 arrays are written as (N, 3) float32");

constexpr const char* format_name = "fgn-trajectory";
constexpr hsize_t frame_chunk_rows = 1024;
constexpr std::int64_t unwritten_index = -1;
constexpr std::int64_t unwritten_step = std::numeric_limits<std::int64_t>::min();
// SWMR-read metadata retries (the sleep doubles from 1 ns): enough to ride over a live writer's
// in-flight write, few enough (~30 ms in all) that a corrupted file fails at once.
constexpr unsigned swmr_read_attempts = 24;
// Page of the file space (paged aggregation): the OS page, see h5::FileCreation.
constexpr hsize_t os_page_size = 4096;

const char* const path_fluid_position = "/fluid/position";
const char* const path_fluid_velocity = "/fluid/velocity";
const char* const path_fluid_pressure = "/fluid/pressure";
const char* const path_fluid_number_density = "/fluid/number_density";
const char* const path_fluid_id = "/fluid/id";
const char* const path_frames_step = "/frames/step";
const char* const path_frames_time = "/frames/time";
const char* const path_frames_offset = "/frames/offset";
const char* const path_frames_count = "/frames/count";
const char* const path_boundary_position = "/boundary/position";
const char* const path_boundary_kind = "/boundary/kind";
// Moving boundaries: the boundary's positions at every frame, frame k in rows k Nb … (k + 1) Nb − 1.
const char* const path_boundary_frame_position = "/boundary/frame_position";

struct FrameRecord {
  std::int64_t step = 0;
  double time = 0;
  std::uint64_t offset = 0, count = 0;
};

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

const float* floats(Span<const Vec3> v) { return reinterpret_cast<const float*>(v.data()); }
float* floats(std::vector<Vec3>& v) { return reinterpret_cast<float*>(v.data()); }

// --- XDMF sidecar ------------------------------------------------------------------------------

std::string xml_escape(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (char c : s) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&apos;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string format_double(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

// A HyperSlab selecting rows [offset, offset + count) of a (rows, columns) or (rows,) dataset of
// 4-byte elements. The source item declares rows = offset + count, the length the dataset had when
// the frame was written, so that a frame's text never changes once written (readers select the
// slab from the dataset as it is; ParaView's XDMF reader was checked to read this exactly).
void append_hyperslab(std::string& x, const std::string& indent, const std::string& file, const char* dataset,
                      std::uint64_t offset, std::uint64_t count, int columns, const char* number_type) {
  const std::string type = std::string(" NumberType=\"") + number_type + "\" Precision=\"4\"";
  const std::string n = std::to_string(count), o = std::to_string(offset), m = std::to_string(offset + count);
  const std::string c = columns > 1 ? " " + std::to_string(columns) : "";
  x += indent + "<DataItem ItemType=\"HyperSlab\" Dimensions=\"" + n + c + "\"" + type + ">\n";
  if (columns > 1)
    x += indent + " <DataItem Dimensions=\"3 2\" Format=\"XML\">" + o + " 0 1 1 " + n + c + "</DataItem>\n";
  else
    x += indent + " <DataItem Dimensions=\"3 1\" Format=\"XML\">" + o + " 1 " + n + "</DataItem>\n";
  x += indent + " <DataItem Dimensions=\"" + m + c + "\"" + type + " Format=\"HDF\">" + file + ":" + dataset +
       "</DataItem>\n";
  x += indent + "</DataItem>\n";
}

// The sidecar is a temporal collection with one time step per frame. Each time step is a spatial
// collection of the fluid and the (static) boundary: ParaView's XDMF readers drop grids without a
// Time of their own once a file has time steps, so one boundary grid outside the temporal
// collection would never be shown. The fluid arrays are HyperSlabs of the /fluid datasets, which
// only ParaView's "XDMF Reader" reads (its Xdmf3 readers skip HyperSlab items).
const char* const xdmf_header =
    "<?xml version=\"1.0\" ?>\n"
    "<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n"
    "<Xdmf Version=\"2.0\">\n"
    " <Domain>\n"
    "  <Grid Name=\"trajectory\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
const char* const xdmf_footer =
    "  </Grid>\n"
    " </Domain>\n"
    "</Xdmf>\n";

// The time step of one frame (its text depends on that frame alone). `moving_frame`: the frame's
// index when the boundary moves (its positions are that frame's rows of /boundary/frame_position), else −1.
std::string xdmf_frame(const std::string& file, std::uint64_t boundary_count, const FrameRecord& f,
                       std::int64_t moving_frame) {
  std::string x;
  x.reserve(2048);
  const std::string n = std::to_string(f.count);
  x += "   <Grid Name=\"step_" + std::to_string(f.step) + "\" GridType=\"Collection\" CollectionType=\"Spatial\">\n";
  x += "    <Time Value=\"" + format_double(f.time) + "\"/>\n";
  // A frame without particles has no fluid grid: XDMF readers reject empty arrays (ParaView's
  // XDMF3 reader aborts on an empty DataItem).
  if (f.count > 0) {
    x += "    <Grid Name=\"fluid\" GridType=\"Uniform\">\n";
    x += "     <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" + n + "\" NodesPerElement=\"1\"/>\n";
    x += "     <Geometry GeometryType=\"XYZ\">\n";
    append_hyperslab(x, "      ", file, path_fluid_position, f.offset, f.count, 3, "Float");
    x += "     </Geometry>\n";
    const struct {
      const char* name;
      const char* type;
      const char* dataset;
      int columns;
      const char* number_type;
    } attributes[] = {{"velocity", "Vector", path_fluid_velocity, 3, "Float"},
                      {"pressure", "Scalar", path_fluid_pressure, 1, "Float"},
                      {"number_density", "Scalar", path_fluid_number_density, 1, "Float"},
                      {"id", "Scalar", path_fluid_id, 1, "UInt"}};
    for (const auto& a : attributes) {
      x += std::string("     <Attribute Name=\"") + a.name + "\" AttributeType=\"" + a.type + "\" Center=\"Node\">\n";
      append_hyperslab(x, "      ", file, a.dataset, f.offset, f.count, a.columns, a.number_type);
      x += "     </Attribute>\n";
    }
    x += "    </Grid>\n";
  }
  if (boundary_count > 0) {
    const std::string nb = std::to_string(boundary_count);
    x += "    <Grid Name=\"boundary\" GridType=\"Uniform\">\n";
    x += "     <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" + nb + "\" NodesPerElement=\"1\"/>\n";
    x += "     <Geometry GeometryType=\"XYZ\">\n";
    if (moving_frame >= 0)
      append_hyperslab(x, "      ", file, path_boundary_frame_position,
                       static_cast<std::uint64_t>(moving_frame) * boundary_count, boundary_count, 3, "Float");
    else
      x += "      <DataItem Dimensions=\"" + nb + " 3\" NumberType=\"Float\" Precision=\"4\" Format=\"HDF\">" + file +
           ":" + path_boundary_position + "</DataItem>\n";
    x += "     </Geometry>\n";
    x += "     <Attribute Name=\"kind\" AttributeType=\"Scalar\" Center=\"Node\">\n";
    x += "      <DataItem Dimensions=\"" + nb + "\" NumberType=\"UChar\" Precision=\"1\" Format=\"HDF\">" + file + ":" +
         path_boundary_kind + "</DataItem>\n";
    x += "     </Attribute>\n";
    x += "    </Grid>\n";
  }
  x += "   </Grid>\n";
  return x;
}

// Replaces the sidecar atomically (write a temporary file, rename it over the old one), so that a
// reader or a kill never meets a half-written sidecar. `frames` is the text of every time step.
void replace_xdmf_file(const std::string& xdmf_path, const std::string& frames) {
  const std::string tmp = xdmf_path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out << xdmf_header;
    out.write(frames.data(), static_cast<std::streamsize>(frames.size()));
    out << xdmf_footer;
    out.close();
    if (!out) throw Error(tmp + ": cannot write the XDMF sidecar");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, xdmf_path, ec);
  if (ec) throw Error(xdmf_path + ": cannot replace the XDMF sidecar: " + ec.message());
}

h5::PropList writer_fapl() { return h5::file_access({/*latest_format=*/true, /*file_locking=*/false, 0}); }

}  // namespace

std::string trajectory_xdmf_path(const std::string& path) {
  return std::filesystem::path(path).replace_extension(".xdmf").string();
}

// --- writer ------------------------------------------------------------------------------------

struct TrajectoryWriter::Impl {
  std::string path, xdmf_path;
  TrajectoryWriterOptions options;
  std::uint64_t boundary_count = 0;
  bool moving_boundary = false;  // /boundary/frame_position exists
  std::uint64_t fluid_rows = 0;  // current length of the /fluid arrays
  std::vector<FrameRecord> frames;
  std::string xdmf_file;    // the .h5 file's name as the sidecar names it (XML-escaped)
  std::string xdmf_frames;  // the sidecar's time steps, one per frame written
  bool closed = false, failed = false;

  void create(const TrajectoryMetadata& md, const HostParticles& boundary);
  // reopen(): the frames up to keep_through and the file's layout, then the table cut in place.
  void keep_frames(std::int64_t keep_through);
  void cut_frame_table();
  void rebuild();
  void append(std::int64_t step, double time, std::uint64_t offset, Span<const Vec3> position,
              Span<const Vec3> velocity, Span<const float> pressure, Span<const float> number_density,
              Span<const std::uint32_t> id, Span<const Vec3> boundary_position);
  std::string xdmf_of(std::size_t k) const {
    return xdmf_frame(xdmf_file, boundary_count, frames[k], moving_boundary ? static_cast<std::int64_t>(k) : -1);
  }
};

void TrajectoryWriter::Impl::create(const TrajectoryMetadata& md, const HostParticles& boundary) {
  h5::PropList fapl = writer_fapl();
  h5::PropList fcpl = h5::file_creation({os_page_size});
  h5::File file = h5::create_file(path, options.overwrite, fapl, fcpl);

  std::vector<Vec3> bpos;
  std::vector<std::uint8_t> bkind;
  for (std::size_t i = 0; i < boundary.size(); ++i) {
    if (boundary.kind[i] == ParticleKind::fluid) continue;
    bpos.push_back(boundary.position[i]);
    bkind.push_back(static_cast<std::uint8_t>(boundary.kind[i]));
  }
  boundary_count = bpos.size();

  const hsize_t chunk = static_cast<hsize_t>(options.chunk_particles);
  const h5::DatasetOptions fluid_opt{chunk, options.compress, /*extendible=*/true};
  const h5::DatasetOptions frame_opt{frame_chunk_rows, false, /*extendible=*/true};
  const h5::DatasetOptions boundary_opt{options.compress ? chunk : 0, options.compress, false};

  h5::create_group(file, "fluid");
  h5::create_group(file, "frames");
  h5::create_group(file, "boundary");

  h5::write_attribute_string(h5::create_dataset<float>(file, path_fluid_position, 0, 3, fluid_opt), "units", "m");
  h5::write_attribute_string(h5::create_dataset<float>(file, path_fluid_velocity, 0, 3, fluid_opt), "units", "m/s");
  h5::write_attribute_string(h5::create_dataset<float>(file, path_fluid_pressure, 0, 0, fluid_opt), "units", "Pa");
  h5::write_attribute_string(h5::create_dataset<float>(file, path_fluid_number_density, 0, 0, fluid_opt), "units", "1");
  h5::create_dataset<std::uint32_t>(file, path_fluid_id, 0, 0, fluid_opt);

  h5::create_dataset<std::int64_t>(file, path_frames_step, 0, 0, frame_opt, &unwritten_step);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  h5::write_attribute_string(h5::create_dataset<double>(file, path_frames_time, 0, 0, frame_opt, &nan), "units", "s");
  h5::create_dataset<std::int64_t>(file, path_frames_offset, 0, 0, frame_opt, &unwritten_index);
  h5::create_dataset<std::int64_t>(file, path_frames_count, 0, 0, frame_opt, &unwritten_index);

  h5::write_attribute_string(
      h5::write_dataset<float>(file, path_boundary_position, floats(Span<const Vec3>(bpos.data(), bpos.size())),
                               boundary_count, 3, boundary_opt),
      "units", "m");
  h5::write_dataset<std::uint8_t>(file, path_boundary_kind, bkind.data(), boundary_count, 0, boundary_opt);
  moving_boundary = options.moving_boundary;
  if (moving_boundary) {
    // One chunk per frame: compressed, a written chunk is never re-encoded (see the file comment).
    const h5::DatasetOptions moving_opt{std::max<hsize_t>(boundary_count, 1), options.compress, /*extendible=*/true};
    h5::write_attribute_string(h5::create_dataset<float>(file, path_boundary_frame_position, 0, 3, moving_opt), "units",
                               "m");
  }

  h5::write_attribute_string(file, "format", format_name);
  h5::write_attribute_int64(file, "format_version", trajectory_format_version);
  h5::write_attribute_string(file, "units", "SI");
  h5::write_attribute_double(file, "l0", md.l0);
  h5::write_attribute_double(file, "dt", md.dt);
  h5::write_attribute_double(file, "density", md.density);
  h5::write_attribute_double(file, "viscosity", md.viscosity);
  h5::write_attribute_doubles(file, "gravity", {md.gravity.x, md.gravity.y, md.gravity.z});
  h5::write_attribute_string(file, "scene", md.scene);
  h5::write_attribute_string(file, "solver", md.solver);
  h5::write_attribute_string(file, "backend", md.backend);
  h5::write_attribute_string(file, "git_commit", md.git_commit);
  h5::write_attribute_string(file, "created", utc_timestamp());
  h5::write_attribute_string(file, "fgn_version", version_string);

  h5::check(file.close(), path, "cannot close the new trajectory file");
  xdmf_file = xml_escape(std::filesystem::path(path).filename().string());
  if (options.xdmf) replace_xdmf_file(xdmf_path, xdmf_frames);
}

void TrajectoryWriter::Impl::append(std::int64_t step, double time, std::uint64_t offset, Span<const Vec3> position,
                                    Span<const Vec3> velocity, Span<const float> pressure,
                                    Span<const float> number_density, Span<const std::uint32_t> id,
                                    Span<const Vec3> boundary_position) {
  const hsize_t n = position.size();
  h5::PropList fapl = writer_fapl();
  h5::File file = h5::open_file(path, H5F_ACC_RDWR | H5F_ACC_SWMR_WRITE, fapl);

  // Particle data first, each dataset flushed (data, then its new extent) before the frame table
  // grows, so no /frames entry can reach the disk ahead of the rows it points at.
  const auto put_rows = [&](const char* name, auto* data) {
    using T = std::remove_const_t<std::remove_pointer_t<decltype(data)>>;
    h5::Dataset ds = h5::open_dataset(file, name);
    if (n > 0) h5::write_rows_extending<T>(ds, offset, data, n);
    h5::flush(ds);
  };
  put_rows(path_fluid_position, floats(position));
  put_rows(path_fluid_velocity, floats(velocity));
  put_rows(path_fluid_pressure, pressure.data());
  put_rows(path_fluid_number_density, number_density.data());
  put_rows(path_fluid_id, id.data());
  if (moving_boundary && boundary_count > 0) {
    h5::Dataset ds = h5::open_dataset(file, path_boundary_frame_position);
    h5::write_rows_extending<float>(ds, frames.size() * boundary_count, floats(boundary_position), boundary_count);
    h5::flush(ds);
  }
  // Everything of the particle data on disk before the table changes: HDF5 may merge adjacent
  // metadata into one write(), and no write may carry both a new table entry and data it needs.
  h5::check(H5Fflush(file, H5F_SCOPE_LOCAL), path, "cannot flush frame " + std::to_string(frames.size()));

  // The frame table; count last: an entry with its count written is a finished frame.
  const hsize_t k = frames.size();
  const auto put_entry = [&](const char* name, auto value) {
    h5::Dataset ds = h5::open_dataset(file, name);
    h5::write_rows_extending<decltype(value)>(ds, k, &value, 1);
    h5::flush(ds);
  };
  put_entry(path_frames_step, step);
  put_entry(path_frames_time, time);
  put_entry(path_frames_offset, static_cast<std::int64_t>(offset));
  put_entry(path_frames_count, static_cast<std::int64_t>(n));

  h5::check(file.close(), path, "cannot close the trajectory file after writing frame " + std::to_string(k));
}

TrajectoryWriter::TrajectoryWriter(const std::string& path, const TrajectoryMetadata& metadata,
                                   const HostParticles& boundary, const TrajectoryWriterOptions& options)
    : impl_(std::make_unique<Impl>()) {
  FGN_EXPECTS(!path.empty(), "trajectory writer: empty file path");
  FGN_EXPECTS(options.chunk_particles >= 1, path, ": chunk_particles must be >= 1 (got ", options.chunk_particles, ")");
  FGN_EXPECTS(!ends_with(path, ".xdmf"), path, ": a trajectory file must not end in .xdmf (the sidecar's name)");
  FGN_EXPECTS(boundary.kind.size() == boundary.size(), path, ": boundary particles have ", boundary.size(),
              " positions but ", boundary.kind.size(), " kinds");
  Impl& m = *impl_;
  m.path = path;
  m.xdmf_path = trajectory_xdmf_path(path);
  m.options = options;

  std::error_code ec;
  if (!options.overwrite && std::filesystem::exists(path, ec))
    throw Error(path + ": the file already exists; refusing to overwrite it (set the overwrite option)");
  if (options.xdmf && !options.overwrite && std::filesystem::exists(m.xdmf_path, ec))
    throw Error(m.xdmf_path + ": the XDMF sidecar of " + path +
                " already exists; refusing to overwrite it (set the overwrite option)");
  // An old sidecar describes the file being replaced.
  if (options.overwrite) std::filesystem::remove(m.xdmf_path, ec);
  try {
    m.create(metadata, boundary);
  } catch (...) {
    // Half-made files would only make the next attempt refuse to overwrite them.
    std::filesystem::remove(path, ec);
    std::filesystem::remove(m.xdmf_path, ec);
    throw;
  }
}

void TrajectoryWriter::Impl::keep_frames(std::int64_t keep_through) {
  const TrajectoryReader r(path);
  frames.clear();
  fluid_rows = 0;
  for (std::size_t k = 0; k < r.num_frames(); ++k) {
    const TrajectoryFrameInfo f = r.frame_info(k);
    if (f.step > keep_through) break;
    frames.push_back({f.step, f.time, f.offset, f.count});
    if (f.count > 0) fluid_rows = f.offset + f.count;
  }
}

// In one SWMR session: read the layout, then shrink the four /frames datasets to the frames kept
// (count first; a reader takes the shortest of them, so each step leaves a consistent table). The
// /fluid arrays keep their length: rows past the last frame kept belong to no frame, and the next
// frames overwrite them as a killed frame's rows would be. Nothing a kept frame uses is rewritten.
void TrajectoryWriter::Impl::cut_frame_table() {
  h5::PropList fapl = writer_fapl();
  // The property h5clear sets: clear the superblock's "open for writing" flags that a writer killed
  // inside a frame leaves (HDF5 refuses to open such a file for writing otherwise).
  hbool_t clear_flags = 1;
  if (H5Pset(fapl, "clear_status_flags", &clear_flags) < 0) H5Eclear2(H5E_DEFAULT);
  h5::File file = h5::open_file(path, H5F_ACC_RDWR | H5F_ACC_SWMR_WRITE, fapl);
  // Such a writer may also have left blocks past the end of allocation the superblock records (its
  // data and metadata reach the disk before the superblock's new end): move that end to the end of
  // the file, rounded up to a page, so that new allocations cannot overlap them (h5clear --increment).
  haddr_t eoa = 0;
  h5::check(H5Fget_eoa(file, &eoa), path, "cannot get the end of allocation");
  std::error_code ec;
  const std::uintmax_t eof = std::filesystem::file_size(path, ec);
  if (ec) throw Error(path + ": cannot get the file size: " + ec.message());
  const hsize_t end = std::max<hsize_t>(eoa, eof);
  h5::check(H5Fincrement_filesize(file, (os_page_size - end % os_page_size) % os_page_size), path,
            "cannot extend the end of allocation to the end of the file");

  h5::Dataset position = h5::open_dataset(file, path_fluid_position);
  h5::PropList dcpl(h5::check_id(H5Dget_create_plist(position), position, "", "cannot get the creation properties"));
  hsize_t chunk[2] = {0, 0};
  if (H5Pget_chunk(dcpl, 2, chunk) < 1 || chunk[0] < 1 || chunk[0] > static_cast<hsize_t>(std::numeric_limits<int>::max()))
    throw Error(h5::where(position) + ": not a chunked dataset (cannot continue the trajectory)");
  options.chunk_particles = static_cast<int>(chunk[0]);
  options.compress = H5Pget_nfilters(dcpl) > 0;
  h5::Dataset boundary = h5::open_dataset(file, path_boundary_position);
  boundary_count = h5::shape(boundary).at(0);
  moving_boundary = h5::has_dataset(file, path_boundary_frame_position);

  for (const char* name : {path_frames_count, path_frames_offset, path_frames_time, path_frames_step}) {
    h5::Dataset ds = h5::open_dataset(file, name);
    if (h5::shape(ds).at(0) != frames.size()) h5::set_rows(ds, frames.size());
    h5::flush(ds);
  }
  h5::check(H5Fflush(file, H5F_SCOPE_LOCAL), path, "cannot flush the cut frame table");
  h5::check(file.close(), path, "cannot close the trajectory file after cutting its frame table");
}

// A file HDF5 will not open for writing (a writer killed at the moment its superblock claimed more
// bytes than were written yet): its frames are copied into a new file that replaces it.
void TrajectoryWriter::Impl::rebuild() {
  const std::string tmp = path + ".rebuild.tmp";
  {
    const TrajectoryReader r(path);
    TrajectoryWriterOptions o;
    o.overwrite = true;
    o.xdmf = false;
    {
      // The layout of the old file, read through the SWMR reader's open.
      h5::PropList fapl = h5::file_access({false, /*file_locking=*/false, swmr_read_attempts});
      h5::File file = h5::open_file(path, H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, fapl);
      h5::Dataset position = h5::open_dataset(file, path_fluid_position);
      h5::PropList dcpl(h5::check_id(H5Dget_create_plist(position), position, "", "cannot get the creation properties"));
      hsize_t chunk[2] = {0, 0};
      if (H5Pget_chunk(dcpl, 2, chunk) >= 1 && chunk[0] >= 1 &&
          chunk[0] <= static_cast<hsize_t>(std::numeric_limits<int>::max()))
        o.chunk_particles = static_cast<int>(chunk[0]);
      o.compress = H5Pget_nfilters(dcpl) > 0;
    }
    o.moving_boundary = r.moving_boundary();
    TrajectoryWriter w(tmp, r.metadata(), r.boundary(), o);
    for (std::size_t k = 0; k < frames.size(); ++k) w.write_frame(r.read_frame(k));
    w.close();
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw Error(path + ": cannot replace the trajectory with its rebuilt copy: " + ec.message());
}

TrajectoryWriter TrajectoryWriter::reopen(const std::string& path, std::int64_t keep_through,
                                          const TrajectoryWriterOptions& options) {
  FGN_EXPECTS(!path.empty(), "trajectory writer: empty file path");
  FGN_EXPECTS(!ends_with(path, ".xdmf"), path, ": a trajectory file must not end in .xdmf (the sidecar's name)");
  TrajectoryWriter w;
  w.impl_ = std::make_unique<Impl>();
  Impl& m = *w.impl_;
  m.path = path;
  m.xdmf_path = trajectory_xdmf_path(path);
  m.options = options;
  m.keep_frames(keep_through);
  try {
    m.cut_frame_table();
  } catch (const Error& first) {
    try {
      m.rebuild();
      m.keep_frames(keep_through);
      m.cut_frame_table();
    } catch (const Error& second) {
      throw Error(std::string("cannot continue the trajectory: ") + first.what() + "; rebuilding it failed too: " +
                  second.what());
    }
  }
  m.xdmf_file = xml_escape(std::filesystem::path(path).filename().string());
  for (std::size_t k = 0; k < m.frames.size(); ++k) m.xdmf_frames += m.xdmf_of(k);
  if (m.options.xdmf) replace_xdmf_file(m.xdmf_path, m.xdmf_frames);
  return w;
}

TrajectoryWriter::~TrajectoryWriter() = default;
TrajectoryWriter::TrajectoryWriter(TrajectoryWriter&&) noexcept = default;
TrajectoryWriter& TrajectoryWriter::operator=(TrajectoryWriter&&) noexcept = default;

void TrajectoryWriter::write_frame(std::int64_t step, double time, Span<const Vec3> position, Span<const Vec3> velocity,
                                   Span<const float> pressure, Span<const float> number_density,
                                   Span<const std::uint32_t> id, Span<const Vec3> boundary_position) {
  FGN_EXPECTS(impl_, "trajectory writer: use of a moved-from writer");
  Impl& m = *impl_;
  FGN_EXPECTS(!m.closed, m.path, ": write_frame after close()");
  FGN_EXPECTS(!m.failed, m.path, ": an earlier frame failed to write; the writer accepts no more frames");
  const std::size_t n = position.size();
  FGN_EXPECTS(velocity.size() == n && pressure.size() == n && number_density.size() == n && id.size() == n, m.path,
              ": frame at step ", step, ": array sizes differ (position ", n, ", velocity ", velocity.size(),
              ", pressure ", pressure.size(), ", number_density ", number_density.size(), ", id ", id.size(), ")");
  FGN_EXPECTS(m.frames.empty() || step > m.frames.back().step, m.path, ": frame steps must increase (step ", step,
              " after step ", m.frames.empty() ? 0 : m.frames.back().step, ")");
  FGN_EXPECTS(std::isfinite(time), m.path, ": frame at step ", step, ": time is not finite (", time, ")");
  FGN_EXPECTS(step != unwritten_step, m.path, ": step ", step, " is reserved (it marks unwritten entries)");
  const std::size_t nb_expected = m.moving_boundary ? static_cast<std::size_t>(m.boundary_count) : 0;
  FGN_EXPECTS(boundary_position.size() == nb_expected, m.path, ": frame at step ", step, ": ",
              boundary_position.size(), " boundary positions given, expected ", nb_expected,
              m.moving_boundary ? " (the file stores the moving boundary with every frame)" : " (the boundary is static)");

  // Compressed chunks are re-encoded when rewritten; starting each frame on a fresh chunk means a
  // written chunk is never touched again (see the file comment).
  std::uint64_t offset = m.fluid_rows;
  if (m.options.compress && n > 0) {
    const std::uint64_t c = static_cast<std::uint64_t>(m.options.chunk_particles);
    offset = (offset + c - 1) / c * c;
  }
  try {
    m.append(step, time, offset, position, velocity, pressure, number_density, id, boundary_position);
  } catch (...) {
    m.failed = true;
    throw;
  }
  m.frames.push_back({step, time, offset, n});
  if (n > 0) m.fluid_rows = offset + n;
  if (m.options.xdmf) {
    m.xdmf_frames += m.xdmf_of(m.frames.size() - 1);
    replace_xdmf_file(m.xdmf_path, m.xdmf_frames);
  }
}

void TrajectoryWriter::write_frame(const TrajectoryFrame& f) {
  write_frame(f.step, f.time, {f.position.data(), f.position.size()}, {f.velocity.data(), f.velocity.size()},
              {f.pressure.data(), f.pressure.size()}, {f.number_density.data(), f.number_density.size()},
              {f.id.data(), f.id.size()}, {f.boundary_position.data(), f.boundary_position.size()});
}

std::size_t TrajectoryWriter::frames_written() const { return impl_ ? impl_->frames.size() : 0; }

const std::string& TrajectoryWriter::path() const {
  FGN_EXPECTS(impl_, "trajectory writer: use of a moved-from writer");
  return impl_->path;
}

void TrajectoryWriter::close() {
  if (impl_) impl_->closed = true;
}

// --- reader ------------------------------------------------------------------------------------

struct TrajectoryReader::Impl {
  std::string path;
  h5::File file;
  TrajectoryMetadata metadata;
  std::vector<FrameRecord> frames;
  h5::Dataset position, velocity, pressure, number_density, id;
  h5::Dataset boundary_position, boundary_kind, boundary_frame_position;  // the last one only when moving
  std::uint64_t boundary_count = 0;

  [[noreturn]] void bad(const std::string& what) const { throw Error(path + ": " + what); }
  std::uint64_t file_size() const {
    std::error_code ec;
    const std::uintmax_t size = std::filesystem::file_size(path, ec);
    if (ec) bad("cannot get the file size: " + ec.message());
    return size;
  }
  void open();
  void read_metadata();
  void read_frame_table();
};

void TrajectoryReader::Impl::open() {
  // Files with the newest superblock (all that the writer makes) are opened for SWMR reading, which
  // works whether the writer finished, died, or is still writing. A plain open would fail on a file
  // left by a writer killed inside a frame (its "open for writing" flags stay set), and on a live
  // file would trust the superblock's end of file, which lags behind the frames the writer adds.
  // Other HDF5 files get a plain open, and with it a clear message from the checks below.
  if (h5::superblock_version(path) < 3) {
    h5::PropList fapl = h5::file_access({false, /*file_locking=*/false, 0});
    try {
      file = h5::open_file(path, H5F_ACC_RDONLY, fapl);
    } catch (const Error& e) {
      throw Error(std::string("cannot read trajectory: ") + e.what());
    }
    return;
  }
  h5::PropList fapl = h5::file_access({false, /*file_locking=*/false, swmr_read_attempts});
  // A live writer closing the file after a frame briefly leaves a superblock that claims more bytes
  // than the file has yet (HDF5 then reports a truncated file): try again for a moment.
  constexpr int attempts = 10;
  for (int attempt = 1;; ++attempt) {
    try {
      file = h5::open_file(path, H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, fapl);
      return;
    } catch (const Error& e) {
      if (attempt == attempts) throw Error(std::string("cannot read trajectory: ") + e.what());
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

void TrajectoryReader::Impl::read_metadata() {
  if (!h5::has_attribute(file, "format"))
    bad("not an fgn trajectory file (no 'format' attribute at the root)");
  const std::string format = h5::read_attribute_string(file, "format");
  if (format != format_name) bad("not an fgn trajectory file (format is '" + format + "', expected '" + format_name + "')");
  const std::int64_t version = h5::read_attribute_int64(file, "format_version");
  if (version != trajectory_format_version)
    bad("unsupported trajectory format_version " + std::to_string(version) + " (this build reads version " +
        std::to_string(trajectory_format_version) + ")");
  const std::string units = h5::read_attribute_string(file, "units");
  if (units != "SI") bad("units is '" + units + "', expected 'SI'");
  TrajectoryMetadata& md = metadata;
  md.l0 = h5::read_attribute_double(file, "l0");
  md.dt = h5::read_attribute_double(file, "dt");
  md.density = h5::read_attribute_double(file, "density");
  md.viscosity = h5::read_attribute_double(file, "viscosity");
  const std::vector<double> g = h5::read_attribute_doubles(file, "gravity");
  if (g.size() != 3) bad("attribute 'gravity' has " + std::to_string(g.size()) + " elements, expected 3");
  md.gravity = {static_cast<float>(g[0]), static_cast<float>(g[1]), static_cast<float>(g[2])};
  md.scene = h5::read_attribute_string(file, "scene");
  md.solver = h5::read_attribute_string(file, "solver");
  md.backend = h5::read_attribute_string(file, "backend");
  md.git_commit = h5::read_attribute_string(file, "git_commit");
  md.created = h5::read_attribute_string(file, "created");
}

void TrajectoryReader::Impl::read_frame_table() {
  // The frame table first, the particle arrays' lengths after it: the writer grows them in the
  // opposite order, so with a live writer every entry read here has its rows within the lengths
  // read next. (HDF5 takes a dataset's shape when the dataset is opened.)
  h5::Dataset step_ds = h5::open_dataset(file, path_frames_step);
  h5::Dataset time_ds = h5::open_dataset(file, path_frames_time);
  h5::Dataset offset_ds = h5::open_dataset(file, path_frames_offset);
  h5::Dataset count_ds = h5::open_dataset(file, path_frames_count);
  const hsize_t rows = std::min({h5::require<std::int64_t>(step_ds, 0), h5::require<double>(time_ds, 0),
                                 h5::require<std::int64_t>(offset_ds, 0), h5::require<std::int64_t>(count_ds, 0)});
  std::vector<std::int64_t> step(rows), offset(rows), count(rows);
  std::vector<double> time(rows);
  h5::read_rows<std::int64_t>(step_ds, 0, rows, step.data());
  h5::read_rows<double>(time_ds, 0, rows, time.data());
  h5::read_rows<std::int64_t>(offset_ds, 0, rows, offset.data());
  h5::read_rows<std::int64_t>(count_ds, 0, rows, count.data());

  position = h5::open_dataset(file, path_fluid_position);
  velocity = h5::open_dataset(file, path_fluid_velocity);
  pressure = h5::open_dataset(file, path_fluid_pressure);
  number_density = h5::open_dataset(file, path_fluid_number_density);
  id = h5::open_dataset(file, path_fluid_id);
  // After a kill inside a frame the arrays may differ in length; only rows every one of them holds
  // can belong to a finished frame.
  const std::uint64_t fluid_rows =
      std::min({h5::require<float>(position, 3), h5::require<float>(velocity, 3), h5::require<float>(pressure, 0),
                h5::require<float>(number_density, 0), h5::require<std::uint32_t>(id, 0)});

  // The writer appends one entry at a time, so only the last entry can be unfinished (some of its
  // values still the fill values). Anything else out of order is damage, not an interrupted write.
  std::size_t n = rows;
  const auto unwritten = [&](std::size_t k) {
    return step[k] == unwritten_step || offset[k] == unwritten_index || count[k] == unwritten_index ||
           std::isnan(time[k]);
  };
  if (n > 0 && unwritten(n - 1)) --n;
  std::uint64_t end = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const std::string frame = "frame " + std::to_string(k) + " (step " + std::to_string(step[k]) + ")";
    if (unwritten(k)) bad(frame + ": unwritten entry in /frames before the last frame (corrupted frame table)");
    if (offset[k] < 0 || count[k] < 0)
      bad(frame + ": negative offset " + std::to_string(offset[k]) + " or count " + std::to_string(count[k]));
    const auto off = static_cast<std::uint64_t>(offset[k]), cnt = static_cast<std::uint64_t>(count[k]);
    if (off < end)
      bad(frame + ": offset " + std::to_string(off) + " overlaps the previous frame (which ends at row " +
          std::to_string(end) + ")");
    if (cnt > fluid_rows || off > fluid_rows - cnt)
      bad(frame + ": rows [" + std::to_string(off) + ", " + std::to_string(off + cnt) +
          ") lie beyond the /fluid arrays (" + std::to_string(fluid_rows) + " rows)");
    if (k > 0 && step[k] <= step[k - 1])
      bad(frame + ": steps do not increase (previous frame is step " + std::to_string(step[k - 1]) + ")");
    if (!std::isfinite(time[k])) bad(frame + ": time is not finite");
    if (cnt > 0) end = off + cnt;
    frames.push_back({step[k], time[k], off, cnt});
  }

  boundary_position = h5::open_dataset(file, path_boundary_position);
  boundary_kind = h5::open_dataset(file, path_boundary_kind);
  boundary_count = h5::require<float>(boundary_position, 3);
  const hsize_t kinds = h5::require<std::uint8_t>(boundary_kind, 0);
  if (kinds != boundary_count)
    bad("/boundary/kind has " + std::to_string(kinds) + " entries but /boundary/position " +
        std::to_string(boundary_count) + " rows");
  if (h5::has_dataset(file, path_boundary_frame_position)) {
    boundary_frame_position = h5::open_dataset(file, path_boundary_frame_position);
    const hsize_t moving_rows = h5::require<float>(boundary_frame_position, 3);
    if (moving_rows < frames.size() * boundary_count)
      bad("/boundary/frame_position has " + std::to_string(moving_rows) + " rows, fewer than the " +
          std::to_string(frames.size()) + " frames of " + std::to_string(boundary_count) + " boundary particles need");
  }
}

TrajectoryReader::TrajectoryReader(const std::string& path) : impl_(std::make_unique<Impl>()) {
  impl_->path = path;
  impl_->open();
  impl_->read_metadata();
  impl_->read_frame_table();
}

TrajectoryReader::~TrajectoryReader() = default;
TrajectoryReader::TrajectoryReader(TrajectoryReader&&) noexcept = default;
TrajectoryReader& TrajectoryReader::operator=(TrajectoryReader&&) noexcept = default;

const TrajectoryMetadata& TrajectoryReader::metadata() const { return impl_->metadata; }
std::size_t TrajectoryReader::num_frames() const { return impl_->frames.size(); }
const std::string& TrajectoryReader::path() const { return impl_->path; }

TrajectoryFrameInfo TrajectoryReader::frame_info(std::size_t k) const {
  FGN_EXPECTS(k < impl_->frames.size(), impl_->path, ": frame ", k, " out of range (the file has ",
              impl_->frames.size(), " frames)");
  const FrameRecord& f = impl_->frames[k];
  return {f.step, f.time, static_cast<std::size_t>(f.count), f.offset};
}

TrajectoryFrame TrajectoryReader::read_frame(std::size_t k) const {
  const Impl& m = *impl_;
  FGN_EXPECTS(k < m.frames.size(), m.path, ": frame ", k, " out of range (the file has ", m.frames.size(), " frames)");
  const FrameRecord& f = m.frames[k];
  const std::size_t n = static_cast<std::size_t>(f.count);
  TrajectoryFrame out;
  out.step = f.step;
  out.time = f.time;
  out.position.resize(n);
  out.velocity.resize(n);
  out.pressure.resize(n);
  out.number_density.resize(n);
  out.id.resize(n);
  // Checked first: chunks lost to truncation or never written would otherwise read as zeros.
  const std::uint64_t size = m.file_size();
  for (hid_t ds : {m.position.get(), m.velocity.get(), m.pressure.get(), m.number_density.get(), m.id.get()})
    h5::require_rows_stored(ds, f.offset, n, size);
  h5::read_rows<float>(m.position, f.offset, n, floats(out.position));
  h5::read_rows<float>(m.velocity, f.offset, n, floats(out.velocity));
  h5::read_rows<float>(m.pressure, f.offset, n, out.pressure.data());
  h5::read_rows<float>(m.number_density, f.offset, n, out.number_density.data());
  h5::read_rows<std::uint32_t>(m.id, f.offset, n, out.id.data());
  if (m.boundary_frame_position.valid() && m.boundary_count > 0) {
    const std::uint64_t nb = m.boundary_count;
    out.boundary_position.resize(static_cast<std::size_t>(nb));
    h5::require_rows_stored(m.boundary_frame_position, k * nb, nb, size);
    h5::read_rows<float>(m.boundary_frame_position, k * nb, nb, floats(out.boundary_position));
  }
  return out;
}

bool TrajectoryReader::moving_boundary() const { return impl_->boundary_frame_position.valid(); }

HostParticles TrajectoryReader::boundary_at(std::size_t k) const {
  HostParticles b = boundary();
  const Impl& m = *impl_;
  if (!moving_boundary() || m.boundary_count == 0) return b;
  FGN_EXPECTS(k < m.frames.size(), m.path, ": frame ", k, " out of range (the file has ", m.frames.size(), " frames)");
  // This frame's boundary rows alone, not its fluid.
  const std::uint64_t nb = m.boundary_count;
  h5::require_rows_stored(m.boundary_frame_position, k * nb, nb, m.file_size());
  h5::read_rows<float>(m.boundary_frame_position, k * nb, nb, floats(b.position));
  return b;
}

void TrajectoryReader::write_xdmf() const {
  const Impl& m = *impl_;
  const std::string file = xml_escape(std::filesystem::path(m.path).filename().string());
  std::string frames;
  for (std::size_t k = 0; k < m.frames.size(); ++k)
    frames += xdmf_frame(file, m.boundary_count, m.frames[k], moving_boundary() ? static_cast<std::int64_t>(k) : -1);
  replace_xdmf_file(trajectory_xdmf_path(m.path), frames);
}

HostParticles TrajectoryReader::boundary() const {
  const Impl& m = *impl_;
  const std::size_t n = static_cast<std::size_t>(m.boundary_count);
  std::vector<Vec3> pos(n);
  std::vector<std::uint8_t> kind(n);
  const std::uint64_t size = m.file_size();
  h5::require_rows_stored(m.boundary_position, 0, n, size);
  h5::require_rows_stored(m.boundary_kind, 0, n, size);
  h5::read_rows<float>(m.boundary_position, 0, n, floats(pos));
  h5::read_rows<std::uint8_t>(m.boundary_kind, 0, n, kind.data());
  HostParticles p;
  p.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    if (kind[i] != static_cast<std::uint8_t>(ParticleKind::wall) && kind[i] != static_cast<std::uint8_t>(ParticleKind::dummy))
      m.bad("/boundary/kind[" + std::to_string(i) + "] = " + std::to_string(kind[i]) +
            " is not a boundary kind (2 wall, 3 dummy)");
    p.push_back(pos[i], Vec3{}, static_cast<ParticleKind>(kind[i]));
  }
  return p;
}

}  // namespace fgn
