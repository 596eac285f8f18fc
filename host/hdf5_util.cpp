#include "hdf5_util.hpp"

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <system_error>
#include <type_traits>

#include "fgn/error.hpp"

#if !H5_VERSION_GE(1, 10, 7)
#error "fgn needs HDF5 >= 1.10.7 (SWMR and H5Pset_file_locking)"
#endif

namespace fgn::h5 {
namespace {

herr_t collect_error(unsigned /*n*/, const H5E_error2_t* err, void* data) {
  auto* out = static_cast<std::vector<std::string>*>(data);
  if (err && err->desc && *err->desc && (out->empty() || out->back() != err->desc)) out->emplace_back(err->desc);
  return 0;
}

// The current thread's HDF5 error stack as one line, outermost (the API call) first and the
// innermost (usually the actual reason, e.g. "truncated file: eof = ...") last; then cleared.
// H5Ewalk2 does not clear the stack, so it must be the first HDF5 call after the failure.
std::string take_error_stack() {
  std::vector<std::string> entries;
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_DOWNWARD, collect_error, &entries);
  H5Eclear2(H5E_DEFAULT);
  std::string s;
  for (const auto& e : entries) {
    if (!s.empty()) s += "; ";
    s += e;
  }
  return s;
}

[[noreturn]] void throw_error(const std::string& where_text, const std::string& what, const std::string& stack) {
  std::string msg = where_text + ": " + what;
  if (!stack.empty()) msg += " (HDF5: " + stack + ")";
  throw Error(msg);
}

std::string shape_text(const std::vector<hsize_t>& dims) {
  std::string s = "(";
  for (std::size_t i = 0; i < dims.size(); ++i) s += (i ? ", " : "") + std::to_string(dims[i]);
  return s + (dims.size() == 1 ? ",)" : ")");
}

std::string expected_shape_text(hsize_t columns) {
  return columns == 0 ? "(n,)" : "(n, " + std::to_string(columns) + ")";
}

Attribute open_attribute(hid_t obj, const std::string& name) {
  const htri_t ex = H5Aexists(obj, name.c_str());
  if (ex < 0) fail(obj, "", "cannot look up attribute '" + name + "'");
  if (ex == 0) fail(where(obj), "attribute '" + name + "' is missing");
  return Attribute(check_id(H5Aopen(obj, name.c_str(), H5P_DEFAULT), obj, "", "cannot open attribute '" + name + "'"));
}

// Number of elements of an attribute's dataspace (scalar: 1).
hssize_t attribute_points(hid_t obj, const std::string& name, hid_t attr) {
  Dataspace space(check_id(H5Aget_space(attr), obj, "", "cannot get the dataspace of attribute '" + name + "'"));
  const hssize_t n = H5Sget_simple_extent_npoints(space);
  if (n < 0) fail(obj, "", "cannot get the size of attribute '" + name + "'");
  return n;
}

Datatype attribute_type(hid_t obj, const std::string& name, hid_t attr) {
  return Datatype(check_id(H5Aget_type(attr), obj, "", "cannot get the type of attribute '" + name + "'"));
}

void require_single(hid_t obj, const std::string& name, hid_t attr) {
  const hssize_t n = attribute_points(obj, name, attr);
  if (n != 1) fail(where(obj), "attribute '" + name + "' has " + std::to_string(n) + " elements, expected one");
}

void require_class(hid_t obj, const std::string& name, hid_t type, H5T_class_t cls, const char* expected) {
  if (H5Tget_class(type) != cls)
    fail(where(obj), "attribute '" + name + "' has type " + type_name(type) + ", expected " + expected);
}

void write_attribute_raw(hid_t obj, const std::string& name, hid_t file_type, hid_t mem_type, hid_t space,
                         const void* data) {
  const htri_t ex = H5Aexists(obj, name.c_str());
  if (ex < 0) fail(obj, "", "cannot look up attribute '" + name + "'");
  if (ex > 0) check(H5Adelete(obj, name.c_str()), obj, "", "cannot replace attribute '" + name + "'");
  Attribute attr(check_id(H5Acreate2(obj, name.c_str(), file_type, space, H5P_DEFAULT, H5P_DEFAULT), obj, "",
                          "cannot create attribute '" + name + "'"));
  check(H5Awrite(attr, mem_type, data), obj, "", "cannot write attribute '" + name + "'");
}

// File and memory dataspaces selecting rows [first, first + rows) of a 1-D or 2-D dataset.
std::pair<Dataspace, Dataspace> row_selection(hid_t dataset, hsize_t first, hsize_t rows, const char* verb) {
  Dataspace file_space(check_id(H5Dget_space(dataset), dataset, "", "cannot get the dataspace"));
  const int rank = H5Sget_simple_extent_ndims(file_space);
  if (rank != 1 && rank != 2) fail(where(dataset), "rank " + std::to_string(rank) + " is not supported (1 or 2)");
  hsize_t dims[2] = {0, 0};
  H5Sget_simple_extent_dims(file_space, dims, nullptr);
  if (first > dims[0] || rows > dims[0] - first)
    fail(where(dataset), std::string("cannot ") + verb + " rows [" + std::to_string(first) + ", " +
                             std::to_string(first + rows) + "): the dataset has " + std::to_string(dims[0]) + " rows");
  const hsize_t start[2] = {first, 0};
  const hsize_t count[2] = {rows, dims[1]};
  check(H5Sselect_hyperslab(file_space, H5S_SELECT_SET, start, nullptr, count, nullptr), dataset, "",
        "cannot select rows");
  Dataspace mem_space(check_id(H5Screate_simple(rank, count, nullptr), dataset, "", "cannot create a dataspace"));
  return {std::move(file_space), std::move(mem_space)};
}

}  // namespace

void silence_errors() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

void fail(const std::string& where_text, const std::string& what) {
  const std::string stack = take_error_stack();
  throw_error(where_text, what, stack);
}

void fail(hid_t obj, const std::string& child, const std::string& what) {
  const std::string stack = take_error_stack();
  throw_error(where(obj, child), what, stack);
}

std::string where(hid_t obj, const std::string& child) {
  std::string file = "<unknown>", path;
  const ssize_t fn = H5Fget_name(obj, nullptr, 0);
  if (fn > 0) {
    std::string buf(static_cast<std::size_t>(fn) + 1, '\0');
    H5Fget_name(obj, buf.data(), buf.size());
    file.assign(buf.c_str());
  }
  // A file identifier names the root group; other objects their path (H5Iget_name).
  if (H5Iget_type(obj) == H5I_FILE) {
    path = "/";
  } else {
    const ssize_t pn = H5Iget_name(obj, nullptr, 0);
    if (pn > 0) {
      std::string buf(static_cast<std::size_t>(pn) + 1, '\0');
      H5Iget_name(obj, buf.data(), buf.size());
      path.assign(buf.c_str());
    }
  }
  H5Eclear2(H5E_DEFAULT);
  if (!child.empty()) path += (path.empty() || path.back() != '/' ? "/" : "") + child;
  return file + ":" + (path.empty() ? "/" : path);
}

hid_t check_id(hid_t id, hid_t obj, const std::string& child, const std::string& what) {
  if (id < 0) fail(obj, child, what);
  return id;
}
hid_t check_id(hid_t id, const std::string& where_text, const std::string& what) {
  if (id < 0) fail(where_text, what);
  return id;
}
void check(herr_t status, hid_t obj, const std::string& child, const std::string& what) {
  if (status < 0) fail(obj, child, what);
}
void check(herr_t status, const std::string& where_text, const std::string& what) {
  if (status < 0) fail(where_text, what);
}

// --- files -------------------------------------------------------------------------------------

PropList file_access(const FileAccess& opt) {
  silence_errors();
  PropList fapl(check_id(H5Pcreate(H5P_FILE_ACCESS), "HDF5", "cannot create a file access property list"));
  if (opt.latest_format)
    check(H5Pset_libver_bounds(fapl, H5F_LIBVER_LATEST, H5F_LIBVER_LATEST), "HDF5", "cannot set the format bounds");
  if (!opt.file_locking) check(H5Pset_file_locking(fapl, false, true), "HDF5", "cannot turn file locking off");
  if (opt.swmr_read_attempts > 0)
    check(H5Pset_metadata_read_attempts(fapl, opt.swmr_read_attempts), "HDF5", "cannot set the read attempts");
  return fapl;
}

PropList file_creation(const FileCreation& opt) {
  silence_errors();
  PropList fcpl(check_id(H5Pcreate(H5P_FILE_CREATE), "HDF5", "cannot create a file creation property list"));
  if (opt.page_size > 0) {
    check(H5Pset_file_space_strategy(fcpl, H5F_FSPACE_STRATEGY_PAGE, false, 1), "HDF5",
          "cannot select paged aggregation");
    check(H5Pset_file_space_page_size(fcpl, opt.page_size), "HDF5", "cannot set the file space page size");
  }
  return fcpl;
}

File create_file(const std::string& path, bool overwrite, hid_t fapl, hid_t fcpl) {
  silence_errors();
  std::error_code ec;
  if (!overwrite && std::filesystem::exists(path, ec))
    throw Error(path + ": the file already exists; refusing to overwrite it");
  // H5F_ACC_EXCL also guards against a file appearing between the check and the creation.
  const hid_t f = H5Fcreate(path.c_str(), overwrite ? H5F_ACC_TRUNC : H5F_ACC_EXCL, fcpl, fapl);
  if (f < 0) fail(path, "cannot create the HDF5 file");
  return File(f);
}

int superblock_version(const std::string& path) {
  static const char signature[8] = {'\x89', 'H', 'D', 'F', '\r', '\n', '\x1a', '\n'};
  std::ifstream in(path, std::ios::binary);
  if (!in) return -1;
  in.seekg(0, std::ios::end);
  const auto size = static_cast<std::uint64_t>(in.tellg());
  // The superblock sits at 0 or after a user block of 512, 1024, 2048, ... bytes; its version byte
  // follows the signature.
  for (std::uint64_t off = 0; off + sizeof signature < size; off = off == 0 ? 512 : off * 2) {
    char buf[sizeof signature + 1];
    in.seekg(static_cast<std::streamoff>(off));
    if (!in.read(buf, sizeof buf)) return -1;
    if (std::memcmp(buf, signature, sizeof signature) == 0) return static_cast<unsigned char>(buf[sizeof signature]);
  }
  return -1;
}

bool has_hdf5_signature(const std::string& path) { return superblock_version(path) >= 0; }

File open_file(const std::string& path, unsigned flags, hid_t fapl) {
  silence_errors();
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (!std::filesystem::exists(status)) throw Error(path + ": no such file");
  if (!std::filesystem::is_regular_file(status)) throw Error(path + ": not a regular file");
  if (!has_hdf5_signature(path)) throw Error(path + ": not an HDF5 file (no HDF5 signature)");
  const hid_t f = H5Fopen(path.c_str(), flags, fapl);
  if (f < 0) fail(path, "cannot open the HDF5 file");
  return File(f);
}

// --- groups and links --------------------------------------------------------------------------

Group create_group(hid_t loc, const std::string& name) {
  return Group(check_id(H5Gcreate2(loc, name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), loc, name,
                        "cannot create the group"));
}

Group open_group(hid_t loc, const std::string& name) {
  if (!exists(loc, name)) fail(where(loc, name), "the group is missing");
  return Group(check_id(H5Gopen2(loc, name.c_str(), H5P_DEFAULT), loc, name, "cannot open the group"));
}

bool exists(hid_t loc, const std::string& path) {
  // H5Lexists fails rather than answering "no" when an intermediate group is missing, so walk the
  // path one component at a time.
  std::string prefix = !path.empty() && path[0] == '/' ? "/" : "";
  std::size_t pos = prefix.size();
  while (pos < path.size()) {
    const std::size_t next = std::min(path.find('/', pos), path.size());
    if (next > pos) {
      if (!prefix.empty() && prefix.back() != '/') prefix += '/';
      prefix.append(path, pos, next - pos);
      const htri_t r = H5Lexists(loc, prefix.c_str(), H5P_DEFAULT);
      if (r <= 0) {
        H5Eclear2(H5E_DEFAULT);
        return false;
      }
    }
    pos = next + 1;
  }
  return true;
}

// --- types -------------------------------------------------------------------------------------

std::string type_name(hid_t type) {
  const std::string bits = std::to_string(8 * H5Tget_size(type));
  switch (H5Tget_class(type)) {
    case H5T_INTEGER: return (H5Tget_sign(type) == H5T_SGN_NONE ? "uint" : "int") + bits;
    case H5T_FLOAT: return "float" + bits;
    case H5T_STRING: return "string";
    case H5T_COMPOUND: return "compound";
    case H5T_ENUM: return "enum";
    case H5T_ARRAY: return "array";
    case H5T_VLEN: return "vlen";
    case H5T_OPAQUE: return "opaque";
    case H5T_BITFIELD: return "bitfield";
    case H5T_REFERENCE: return "reference";
    case H5T_TIME: return "time";
    default: return "unknown type";
  }
}

template <class T>
bool type_is(hid_t type) {
  const H5T_class_t cls = H5Tget_class(type);
  if (H5Tget_size(type) != sizeof(T)) return false;
  if constexpr (std::is_floating_point_v<T>) {
    return cls == H5T_FLOAT;
  } else {
    return cls == H5T_INTEGER && (H5Tget_sign(type) == H5T_SGN_2) == std::is_signed_v<T>;
  }
}

// --- attributes --------------------------------------------------------------------------------

bool has_attribute(hid_t obj, const std::string& name) {
  const htri_t ex = H5Aexists(obj, name.c_str());
  if (ex < 0) fail(obj, "", "cannot look up attribute '" + name + "'");
  return ex > 0;
}

bool has_dataset(hid_t obj, const std::string& path) {
  const htri_t ex = H5Lexists(obj, path.c_str(), H5P_DEFAULT);
  if (ex < 0) fail(obj, "", "cannot look up '" + path + "'");
  return ex > 0;
}

void write_attribute_double(hid_t obj, const std::string& name, double value) {
  Dataspace space(check_id(H5Screate(H5S_SCALAR), obj, "", "cannot create a dataspace"));
  write_attribute_raw(obj, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, space, &value);
}

void write_attribute_int64(hid_t obj, const std::string& name, std::int64_t value) {
  Dataspace space(check_id(H5Screate(H5S_SCALAR), obj, "", "cannot create a dataspace"));
  write_attribute_raw(obj, name, H5T_STD_I64LE, H5T_NATIVE_INT64, space, &value);
}

void write_attribute_string(hid_t obj, const std::string& name, const std::string& value) {
  Dataspace space(check_id(H5Screate(H5S_SCALAR), obj, "", "cannot create a dataspace"));
  Datatype type(check_id(H5Tcopy(H5T_C_S1), obj, "", "cannot create a string type"));
  check(H5Tset_size(type, H5T_VARIABLE), obj, "", "cannot create a string type");
  check(H5Tset_cset(type, H5T_CSET_UTF8), obj, "", "cannot create a string type");
  const char* p = value.c_str();
  write_attribute_raw(obj, name, type, type, space, &p);
}

void write_attribute_doubles(hid_t obj, const std::string& name, const std::vector<double>& values) {
  const hsize_t n = values.size();
  Dataspace space(check_id(H5Screate_simple(1, &n, nullptr), obj, "", "cannot create a dataspace"));
  write_attribute_raw(obj, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, space, values.data());
}

double read_attribute_double(hid_t obj, const std::string& name) {
  Attribute attr = open_attribute(obj, name);
  Datatype type = attribute_type(obj, name, attr);
  require_class(obj, name, type, H5T_FLOAT, "a float");
  require_single(obj, name, attr);
  double v = 0;
  check(H5Aread(attr, H5T_NATIVE_DOUBLE, &v), obj, "", "cannot read attribute '" + name + "'");
  return v;
}

std::int64_t read_attribute_int64(hid_t obj, const std::string& name) {
  Attribute attr = open_attribute(obj, name);
  Datatype type = attribute_type(obj, name, attr);
  require_class(obj, name, type, H5T_INTEGER, "an integer");
  require_single(obj, name, attr);
  if (H5Tget_sign(type) == H5T_SGN_NONE && H5Tget_size(type) >= 8) {
    std::uint64_t u = 0;
    check(H5Aread(attr, H5T_NATIVE_UINT64, &u), obj, "", "cannot read attribute '" + name + "'");
    if (u > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))
      fail(where(obj), "attribute '" + name + "' = " + std::to_string(u) + " does not fit int64");
    return static_cast<std::int64_t>(u);
  }
  std::int64_t v = 0;
  check(H5Aread(attr, H5T_NATIVE_INT64, &v), obj, "", "cannot read attribute '" + name + "'");
  return v;
}

std::string read_attribute_string(hid_t obj, const std::string& name) {
  Attribute attr = open_attribute(obj, name);
  Datatype type = attribute_type(obj, name, attr);
  require_class(obj, name, type, H5T_STRING, "a string");
  require_single(obj, name, attr);
  const htri_t vlen = H5Tis_variable_str(type);
  if (vlen < 0) fail(obj, "", "cannot inspect the type of attribute '" + name + "'");
  Datatype mem(check_id(H5Tcopy(H5T_C_S1), obj, "", "cannot create a string type"));
  check(H5Tset_cset(mem, H5Tget_cset(type)), obj, "", "cannot create a string type");
  if (vlen > 0) {
    check(H5Tset_size(mem, H5T_VARIABLE), obj, "", "cannot create a string type");
    char* p = nullptr;
    check(H5Aread(attr, mem, &p), obj, "", "cannot read attribute '" + name + "'");
    std::string s = p ? p : "";
    H5free_memory(p);
    return s;
  }
  const std::size_t size = H5Tget_size(type);
  check(H5Tset_size(mem, size), obj, "", "cannot create a string type");
  check(H5Tset_strpad(mem, H5T_STR_NULLPAD), obj, "", "cannot create a string type");
  std::string s(size, '\0');
  check(H5Aread(attr, mem, s.data()), obj, "", "cannot read attribute '" + name + "'");
  s.resize(std::strlen(s.c_str()));
  if (H5Tget_strpad(type) == H5T_STR_SPACEPAD) s.erase(s.find_last_not_of(' ') + 1);
  return s;
}

std::vector<double> read_attribute_doubles(hid_t obj, const std::string& name) {
  Attribute attr = open_attribute(obj, name);
  Datatype type = attribute_type(obj, name, attr);
  require_class(obj, name, type, H5T_FLOAT, "a float array");
  std::vector<double> v(static_cast<std::size_t>(attribute_points(obj, name, attr)));
  if (!v.empty()) check(H5Aread(attr, H5T_NATIVE_DOUBLE, v.data()), obj, "", "cannot read attribute '" + name + "'");
  return v;
}

// --- datasets ----------------------------------------------------------------------------------

Dataset open_dataset(hid_t loc, const std::string& name) {
  if (!exists(loc, name)) fail(where(loc, name), "the dataset is missing");
  // H5Oopen yields whatever the object is; only a dataset is accepted. (H5Oget_info_by_name changed
  // signature between HDF5 1.10 and 1.12, this works with both.)
  const hid_t id = check_id(H5Oopen(loc, name.c_str(), H5P_DEFAULT), loc, name, "cannot open the object");
  if (H5Iget_type(id) != H5I_DATASET) {
    H5Oclose(id);
    fail(where(loc, name), "is not a dataset");
  }
  return Dataset(id);
}

template <class T>
Dataset create_dataset(hid_t loc, const std::string& name, hsize_t rows, hsize_t columns, const DatasetOptions& opt,
                       const T* fill) {
  const int rank = columns > 0 ? 2 : 1;
  const hsize_t dims[2] = {rows, columns};
  const hsize_t max_dims[2] = {opt.extendible ? H5S_UNLIMITED : rows, columns};
  // A fixed-size dimension must not be smaller than its chunk, and an empty fixed-size dataset cannot
  // be chunked at all (it is stored contiguously: there is nothing to compress).
  const hsize_t chunk_rows = opt.extendible ? opt.chunk_rows : std::min(opt.chunk_rows, rows);
  if ((opt.extendible || opt.compress) && opt.chunk_rows == 0)
    fail(where(loc, name), "an extendible or compressed dataset needs chunk_rows > 0");
  Dataspace space(check_id(H5Screate_simple(rank, dims, max_dims), loc, name, "cannot create the dataspace"));
  PropList dcpl(check_id(H5Pcreate(H5P_DATASET_CREATE), loc, name, "cannot create a property list"));
  if (chunk_rows > 0) {
    const hsize_t chunk[2] = {chunk_rows, columns};
    check(H5Pset_chunk(dcpl, rank, chunk), loc, name, "cannot set the chunk size");
    if (opt.compress) {
      if (H5Zfilter_avail(H5Z_FILTER_DEFLATE) <= 0) fail(where(loc, name), "this HDF5 has no deflate filter");
      check(H5Pset_shuffle(dcpl), loc, name, "cannot set the shuffle filter");
      check(H5Pset_deflate(dcpl, 4), loc, name, "cannot set the deflate filter");
    }
  }
  if (fill) check(H5Pset_fill_value(dcpl, TypeOf<T>::native(), fill), loc, name, "cannot set the fill value");
  return Dataset(check_id(H5Dcreate2(loc, name.c_str(), TypeOf<T>::file(), space, H5P_DEFAULT, dcpl, H5P_DEFAULT),
                          loc, name, "cannot create the dataset"));
}

template <class T>
Dataset write_dataset(hid_t loc, const std::string& name, const T* data, hsize_t rows, hsize_t columns,
                      const DatasetOptions& opt) {
  Dataset ds = create_dataset<T>(loc, name, rows, columns, opt);
  write_rows<T>(ds, 0, data, rows);
  return ds;
}

std::vector<hsize_t> shape(hid_t dataset) {
  Dataspace space(check_id(H5Dget_space(dataset), dataset, "", "cannot get the dataspace"));
  const int rank = H5Sget_simple_extent_ndims(space);
  if (rank < 0) fail(dataset, "", "cannot get the rank");
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
  if (rank > 0 && H5Sget_simple_extent_dims(space, dims.data(), nullptr) < 0) fail(dataset, "", "cannot get the shape");
  return dims;
}

template <class T>
hsize_t require(hid_t dataset, hsize_t columns) {
  Datatype type(check_id(H5Dget_type(dataset), dataset, "", "cannot get the type"));
  if (!type_is<T>(type))
    fail(where(dataset), "dtype is " + type_name(type) + ", expected " + TypeOf<T>::name);
  const std::vector<hsize_t> dims = shape(dataset);
  const bool ok = columns == 0 ? dims.size() == 1 : dims.size() == 2 && dims[1] == columns;
  if (!ok) fail(where(dataset), "shape is " + shape_text(dims) + ", expected " + expected_shape_text(columns));
  return dims[0];
}

void set_rows(hid_t dataset, hsize_t rows) {
  std::vector<hsize_t> dims = shape(dataset);
  if (dims.empty()) fail(where(dataset), "a scalar dataset has no rows");
  dims[0] = rows;
  check(H5Dset_extent(dataset, dims.data()), dataset, "", "cannot change the number of rows to " + std::to_string(rows));
}

template <class T>
void write_rows(hid_t dataset, hsize_t first, const T* data, hsize_t rows) {
  if (rows == 0) return;
  auto [file_space, mem_space] = row_selection(dataset, first, rows, "write");
  check(H5Dwrite(dataset, TypeOf<T>::native(), mem_space, file_space, H5P_DEFAULT, data), dataset, "",
        "cannot write rows [" + std::to_string(first) + ", " + std::to_string(first + rows) + ")");
}

template <class T>
void write_rows_extending(hid_t dataset, hsize_t first, const T* data, hsize_t rows) {
  const std::vector<hsize_t> dims = shape(dataset);
  if (dims.empty()) fail(where(dataset), "a scalar dataset has no rows");
  if (first + rows > dims[0]) set_rows(dataset, first + rows);
  write_rows<T>(dataset, first, data, rows);
}

template <class T>
void read_rows(hid_t dataset, hsize_t first, hsize_t rows, T* out) {
  if (rows == 0) return;
  auto [file_space, mem_space] = row_selection(dataset, first, rows, "read");
  check(H5Dread(dataset, TypeOf<T>::native(), mem_space, file_space, H5P_DEFAULT, out), dataset, "",
        "cannot read rows [" + std::to_string(first) + ", " + std::to_string(first + rows) + ")");
}

template <class T>
std::vector<T> read_all(hid_t dataset, hsize_t columns) {
  const hsize_t rows = require<T>(dataset, columns);
  std::vector<T> v(static_cast<std::size_t>(rows * std::max<hsize_t>(columns, 1)));
  read_rows<T>(dataset, 0, rows, v.data());
  return v;
}

void require_rows_stored(hid_t dataset, hsize_t first, hsize_t rows, std::uint64_t file_size) {
  if (rows == 0) return;
  const std::string range = "rows [" + std::to_string(first) + ", " + std::to_string(first + rows) + ")";
  PropList dcpl(check_id(H5Dget_create_plist(dataset), dataset, "", "cannot get the creation properties"));
  const H5D_layout_t layout = H5Pget_layout(dcpl);
  if (layout == H5D_CONTIGUOUS) {
    const haddr_t addr = H5Dget_offset(dataset);
    const hsize_t size = H5Dget_storage_size(dataset);
    if (addr == HADDR_UNDEF) fail(where(dataset), range + " are not stored (no data block)");
    if (addr + size > file_size)
      fail(where(dataset), "the data block ends at byte " + std::to_string(addr + size) + ", past the end of the " +
                               std::to_string(file_size) + "-byte file (truncated?)");
  } else if (layout == H5D_CHUNKED) {
    hsize_t chunk[H5S_MAX_RANK] = {};
    const int rank = H5Pget_chunk(dcpl, H5S_MAX_RANK, chunk);
    if (rank < 1 || chunk[0] == 0) fail(dataset, "", "cannot get the chunk shape");
    for (hsize_t c = first / chunk[0]; c <= (first + rows - 1) / chunk[0]; ++c) {
      hsize_t coord[H5S_MAX_RANK] = {c * chunk[0]};
      unsigned filter_mask = 0;
      haddr_t addr = HADDR_UNDEF;
      hsize_t size = 0;
      check(H5Dget_chunk_info_by_coord(dataset, coord, &filter_mask, &addr, &size), dataset, "",
            "cannot look up the chunk at row " + std::to_string(coord[0]));
      if (addr == HADDR_UNDEF)
        fail(where(dataset), range + " are not stored (chunk at row " + std::to_string(coord[0]) + " missing)");
      if (addr + size > file_size)
        fail(where(dataset), "the chunk at row " + std::to_string(coord[0]) + " ends at byte " +
                                 std::to_string(addr + size) + ", past the end of the " + std::to_string(file_size) +
                                 "-byte file (truncated?)");
    }
  }
}

void flush(hid_t dataset) { check(H5Dflush(dataset), dataset, "", "cannot flush the dataset"); }

#define FGN_H5_INSTANTIATE(T)                                                                               \
  template bool type_is<T>(hid_t);                                                                          \
  template Dataset create_dataset<T>(hid_t, const std::string&, hsize_t, hsize_t, const DatasetOptions&,    \
                                     const T*);                                                             \
  template Dataset write_dataset<T>(hid_t, const std::string&, const T*, hsize_t, hsize_t,                  \
                                    const DatasetOptions&);                                                 \
  template hsize_t require<T>(hid_t, hsize_t);                                                              \
  template void write_rows<T>(hid_t, hsize_t, const T*, hsize_t);                                           \
  template void write_rows_extending<T>(hid_t, hsize_t, const T*, hsize_t);                                 \
  template void read_rows<T>(hid_t, hsize_t, hsize_t, T*);                                                  \
  template std::vector<T> read_all<T>(hid_t, hsize_t);

FGN_H5_INSTANTIATE(float)
FGN_H5_INSTANTIATE(double)
FGN_H5_INSTANTIATE(std::uint8_t)
FGN_H5_INSTANTIATE(std::uint32_t)
FGN_H5_INSTANTIATE(std::int64_t)
#undef FGN_H5_INSTANTIATE

}  // namespace fgn::h5
