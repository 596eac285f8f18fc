// Thin layer over the HDF5 C API shared by every HDF5 file the project reads or writes (trajectories,
// models, datasets): owning handles for hid_t, checked calls that throw fgn::Error naming the file and
// the object path with HDF5's own error stack appended, scalar attributes, and 1-D/2-D datasets.
//
// Private to fgn_core (HDF5 is linked privately): include it only from host/ sources or from tools
// that add HDF5's include directories themselves. HDF5 as packaged on Debian/Ubuntu is not built
// thread-safe, so calls into it must not run concurrently from several threads.
#pragma once

#include <hdf5.h>

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace fgn::h5 {

// Turns off HDF5's printing of its error stack to stderr: failures are reported through fgn::Error
// instead. Cheap and idempotent; every function here that opens or creates a file calls it.
void silence_errors();

// Throws fgn::Error("<where>: <what> (HDF5: <error stack>)") and clears HDF5's error stack. `where`
// names the file and object, e.g. "run.h5:/fluid/position". Call it right after the failing HDF5
// call: any other HDF5 API call in between clears the stack it reports.
[[noreturn]] void fail(const std::string& where, const std::string& what);
// The same, naming the object `obj` (and its child `child`, when not empty) as where(obj, child) does.
[[noreturn]] void fail(hid_t obj, const std::string& child, const std::string& what);

// "file:/path" of an open object (file, group, dataset), for messages; "file:/path/child" with a
// child name. Never throws (falls back to "<unknown>").
std::string where(hid_t obj, const std::string& child = {});

// Owning handle of one kind of HDF5 identifier, released with Close. Move-only. The destructor
// ignores a failing close (it cannot report it); call close() where a failure matters (files: the
// final flush happens there).
template <herr_t (*Close)(hid_t)>
class Handle {
 public:
  Handle() = default;
  explicit Handle(hid_t id) : id_(id) {}
  ~Handle() { reset(); }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  Handle(Handle&& o) noexcept : id_(std::exchange(o.id_, H5I_INVALID_HID)) {}
  Handle& operator=(Handle&& o) noexcept {
    if (this != &o) {
      reset();
      id_ = std::exchange(o.id_, H5I_INVALID_HID);
    }
    return *this;
  }

  hid_t get() const { return id_; }
  operator hid_t() const { return id_; }  // NOLINT: handles are passed straight to H5* calls
  bool valid() const { return id_ >= 0; }

  void reset() noexcept {
    if (id_ >= 0) Close(id_);
    id_ = H5I_INVALID_HID;
  }
  // Closes now; returns HDF5's status (negative on failure). The handle is empty afterwards.
  herr_t close() noexcept {
    const herr_t r = id_ >= 0 ? Close(id_) : 0;
    id_ = H5I_INVALID_HID;
    return r;
  }

 private:
  hid_t id_ = H5I_INVALID_HID;
};

using File = Handle<H5Fclose>;
using Group = Handle<H5Gclose>;
using Dataset = Handle<H5Dclose>;
using Dataspace = Handle<H5Sclose>;
using Datatype = Handle<H5Tclose>;
using PropList = Handle<H5Pclose>;
using Attribute = Handle<H5Aclose>;

// Throw via fail() when an HDF5 call returned a negative identifier or status; return it otherwise.
// The location is given as an object (and child name) rather than a where() string so that no HDF5
// call runs between the failing one and the capture of its error stack.
hid_t check_id(hid_t id, hid_t obj, const std::string& child, const std::string& what);
hid_t check_id(hid_t id, const std::string& where, const std::string& what);
void check(herr_t status, hid_t obj, const std::string& child, const std::string& what);
void check(herr_t status, const std::string& where, const std::string& what);

// --- files -------------------------------------------------------------------------------------

struct FileAccess {
  // Write the newest file format (superblock version 3 and the newer object layouts). Required for
  // SWMR; readable by HDF5 >= 1.10 and h5py built against it.
  bool latest_format = false;
  // HDF5 (>= 1.10) takes flock() locks on open files. Off lets a process open a file that another
  // process holds open, which SWMR writers and readers that open and close repeatedly need.
  bool file_locking = true;
  // Metadata read attempts in SWMR read mode: HDF5 retries a metadata block with a bad checksum,
  // doubling a sleep each time, so the default of 100 would hang for ever on a corrupted file. 0
  // keeps HDF5's default.
  unsigned swmr_read_attempts = 0;
};
PropList file_access(const FileAccess& opt);

struct FileCreation {
  // Paged aggregation with pages of this many bytes (0: HDF5's default allocation). HDF5 then never
  // lets a metadata block smaller than a page cross a page boundary. With 4096 (the OS page size)
  // an in-place update of such a block cannot be torn by a kill: Linux copies a write() into the
  // page cache page by page and stops between pages when the process is killed, so a block that
  // crossed a boundary could be left half new, half old and fail its checksum.
  hsize_t page_size = 0;
};
PropList file_creation(const FileCreation& opt);

// Creates a new file. Refuses an existing path (fgn::Error saying so) unless `overwrite`.
File create_file(const std::string& path, bool overwrite, hid_t fapl = H5P_DEFAULT, hid_t fcpl = H5P_DEFAULT);
// Opens a file with H5F_ACC_* flags; a missing path and a file that is not HDF5 get their own
// messages, any other failure HDF5's.
File open_file(const std::string& path, unsigned flags, hid_t fapl = H5P_DEFAULT);
// Whether the file starts with the HDF5 signature (at 0 or at a user-block offset 512, 1024, ...).
bool has_hdf5_signature(const std::string& path);
// Version of the file's superblock (3 for files written with the newest format, as SWMR needs), or
// -1 when the file has no HDF5 signature.
int superblock_version(const std::string& path);

// --- groups and links --------------------------------------------------------------------------

Group create_group(hid_t loc, const std::string& name);
Group open_group(hid_t loc, const std::string& name);
// Whether every component of the relative or absolute path `path` exists below `loc`.
bool exists(hid_t loc, const std::string& path);

// --- types -------------------------------------------------------------------------------------

// Element types supported by the dataset helpers: native type for memory, little-endian standard
// type for files, numpy-style name for messages.
template <class T>
struct TypeOf;
template <>
struct TypeOf<float> {
  static hid_t native() { return H5T_NATIVE_FLOAT; }
  static hid_t file() { return H5T_IEEE_F32LE; }
  static constexpr const char* name = "float32";
};
template <>
struct TypeOf<double> {
  static hid_t native() { return H5T_NATIVE_DOUBLE; }
  static hid_t file() { return H5T_IEEE_F64LE; }
  static constexpr const char* name = "float64";
};
template <>
struct TypeOf<std::uint8_t> {
  static hid_t native() { return H5T_NATIVE_UINT8; }
  static hid_t file() { return H5T_STD_U8LE; }
  static constexpr const char* name = "uint8";
};
template <>
struct TypeOf<std::uint32_t> {
  static hid_t native() { return H5T_NATIVE_UINT32; }
  static hid_t file() { return H5T_STD_U32LE; }
  static constexpr const char* name = "uint32";
};
template <>
struct TypeOf<std::int64_t> {
  static hid_t native() { return H5T_NATIVE_INT64; }
  static hid_t file() { return H5T_STD_I64LE; }
  static constexpr const char* name = "int64";
};

// Numpy-style name of a stored type ("float32", "uint8", "string", "compound", ...).
std::string type_name(hid_t type);
// Whether a stored type holds exactly T's values: same class, size and signedness (any byte order).
template <class T>
bool type_is(hid_t type);

// --- attributes (on a file's root, a group or a dataset) --------------------------------------------

bool has_attribute(hid_t obj, const std::string& name);
// Whether `path` (absolute, its groups existing) names a link in the file of `obj`.
bool has_dataset(hid_t obj, const std::string& path);
// Writers replace an attribute of the same name. Strings are variable-length UTF-8 (h5py reads them
// as str); readers also accept fixed-length strings. Numbers must be stored as a scalar (or a
// single element) of the right class: any float type for double, any integer type for int64 (whose
// values fit).
void write_attribute_double(hid_t obj, const std::string& name, double value);
void write_attribute_int64(hid_t obj, const std::string& name, std::int64_t value);
void write_attribute_string(hid_t obj, const std::string& name, const std::string& value);
// A 1-D array attribute of float64.
void write_attribute_doubles(hid_t obj, const std::string& name, const std::vector<double>& values);
double read_attribute_double(hid_t obj, const std::string& name);
std::int64_t read_attribute_int64(hid_t obj, const std::string& name);
std::string read_attribute_string(hid_t obj, const std::string& name);
std::vector<double> read_attribute_doubles(hid_t obj, const std::string& name);

// --- datasets (1-D (rows) or 2-D (rows, columns), rows along the first dimension) -----------------

struct DatasetOptions {
  // Rows per chunk; 0 stores the dataset contiguously (fixed size, not extendible).
  hsize_t chunk_rows = 0;
  // Byte shuffle + deflate (level 4) on the chunks; needs chunk_rows > 0.
  bool compress = false;
  // Unlimited first dimension (extendible with set_rows / write_rows_extending); needs chunk_rows > 0.
  bool extendible = false;
};

Dataset open_dataset(hid_t loc, const std::string& name);
// Creates a dataset of `rows` x `columns` elements of T (columns == 0: 1-D of `rows`). `fill`, when
// given, is the fill value HDF5 returns for elements never written.
template <class T>
Dataset create_dataset(hid_t loc, const std::string& name, hsize_t rows, hsize_t columns,
                       const DatasetOptions& opt = {}, const T* fill = nullptr);
// Creates and writes a whole dataset in one go; `data` holds rows*columns elements, row-major.
template <class T>
Dataset write_dataset(hid_t loc, const std::string& name, const T* data, hsize_t rows, hsize_t columns,
                      const DatasetOptions& opt = {});

// Current shape.
std::vector<hsize_t> shape(hid_t dataset);
// Checks that the dataset stores T with rank 1 (columns == 0) or rank 2 with `columns` columns, and
// returns its number of rows; fgn::Error naming the dataset, its dtype and shape otherwise.
template <class T>
hsize_t require(hid_t dataset, hsize_t columns);

// Changes the number of rows of an extendible dataset.
void set_rows(hid_t dataset, hsize_t rows);
// Writes `rows` rows starting at row `first` (within the current extent).
template <class T>
void write_rows(hid_t dataset, hsize_t first, const T* data, hsize_t rows);
// Grows the dataset to at least first + rows rows, then writes them.
template <class T>
void write_rows_extending(hid_t dataset, hsize_t first, const T* data, hsize_t rows);
// Reads `rows` rows starting at `first` into `out` (rows * columns elements). The dataset's type is
// converted to T by HDF5; call require<T> first when the stored type must match.
template <class T>
void read_rows(hid_t dataset, hsize_t first, hsize_t rows, T* out);
// Reads the whole dataset (after require<T>(dataset, columns)).
template <class T>
std::vector<T> read_all(hid_t dataset, hsize_t columns);

// Checks that rows [first, first + rows) are stored within the first `file_size` bytes of the file:
// their chunks (or the contiguous block) allocated and not past the end. HDF5 returns fill values
// for chunks never written and zeros past the end of a file whose end-of-file check it skipped
// (SWMR reading), so a damaged or truncated file would otherwise read back silently wrong data.
void require_rows_stored(hid_t dataset, hsize_t first, hsize_t rows, std::uint64_t file_size);

// Writes the dataset's cached raw data and metadata to the file (H5Dflush).
void flush(hid_t dataset);

}  // namespace fgn::h5
