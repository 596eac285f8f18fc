// Helper of the input fuzz tests: copies an HDF5 file and applies one structured mutation to the copy,
// so that the file stays valid HDF5 while one of its fields is wrong (this project's checks are under
// test, not the HDF5 library's parser).
//   fgn_test_hdf5_mutate IN OUT K
// Every dataset and every attribute (of the root and of each group and dataset), in name order, is a
// target with 4 mutations, numbered K = 4·target + kind:
//   dataset:   0 deleted, 1 its first dimension one shorter, 2 same shape and type filled with NaN
//              (floats) or 0x7f bytes (integers, strings), 3 replaced by a scalar string
//   attribute: 0 deleted, 1 replaced by the string "x", 2 by the double NaN, 3 by the int64 −1
// Prints what it did; exit status 0 after a mutation, 3 when K is past the last, 1 on an error.
#include <hdf5.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

namespace {

struct Target {
  std::string object;     // path of the dataset, or of the attribute's owner
  std::string attribute;  // empty for a dataset
};

herr_t collect_attribute(hid_t, const char* name, const H5A_info_t*, void* data) {
  static_cast<std::vector<std::string>*>(data)->push_back(name);
  return 0;
}

#if H5_VERSION_GE(1, 12, 0)
using ObjectInfo = H5O_info2_t;
#define FGN_H5OVISIT H5Ovisit3
#else
using ObjectInfo = H5O_info_t;
#define FGN_H5OVISIT H5Ovisit2
#endif

herr_t collect_object(hid_t, const char* name, const ObjectInfo* info, void* data) {
  auto* objects = static_cast<std::vector<std::pair<std::string, H5O_type_t>>*>(data);
  objects->emplace_back(name, info->type);
  return 0;
}

void add_string(hid_t loc, const char* name, bool attribute) {
  const hid_t type = H5Tcopy(H5T_C_S1);
  H5Tset_size(type, 2);
  const hid_t space = H5Screate(H5S_SCALAR);
  const char value[2] = {'x', '\0'};
  if (attribute) {
    const hid_t a = H5Acreate2(loc, name, type, space, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, type, value);
    H5Aclose(a);
  } else {
    const hid_t d = H5Dcreate2(loc, name, type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    H5Dwrite(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, value);
    H5Dclose(d);
  }
  H5Sclose(space);
  H5Tclose(type);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: %s IN OUT K\n", argv[0]);
    return 1;
  }
  const std::string out = argv[2];
  const long k = std::stol(argv[3]);
  std::error_code ec;
  std::filesystem::copy_file(argv[1], out, std::filesystem::copy_options::overwrite_existing, ec);
  if (ec) {
    std::fprintf(stderr, "cannot copy %s: %s\n", argv[1], ec.message().c_str());
    return 1;
  }
  const hid_t file = H5Fopen(out.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  if (file < 0) return 1;
  std::vector<std::pair<std::string, H5O_type_t>> objects;
  FGN_H5OVISIT(file, H5_INDEX_NAME, H5_ITER_INC, collect_object, &objects, H5O_INFO_BASIC);
  std::vector<Target> targets;
  for (const auto& [name, type] : objects) {
    if (type == H5O_TYPE_DATASET) targets.push_back({name, ""});
    std::vector<std::string> attrs;
    H5Aiterate_by_name(file, name.c_str(), H5_INDEX_NAME, H5_ITER_INC, nullptr, collect_attribute, &attrs, H5P_DEFAULT);
    for (const std::string& a : attrs) targets.push_back({name, a});
  }
  if (k < 0 || static_cast<std::size_t>(k / 4) >= targets.size()) {
    H5Fclose(file);
    return 3;
  }
  const Target& t = targets[static_cast<std::size_t>(k / 4)];
  const int kind = static_cast<int>(k % 4);
  if (!t.attribute.empty()) {
    const hid_t owner = H5Oopen(file, t.object.c_str(), H5P_DEFAULT);
    H5Adelete(owner, t.attribute.c_str());
    const hid_t scalar = H5Screate(H5S_SCALAR);
    if (kind == 1) add_string(owner, t.attribute.c_str(), true);
    if (kind == 2 || kind == 3) {
      const hid_t type = kind == 2 ? H5T_NATIVE_DOUBLE : H5T_NATIVE_INT64;
      const hid_t a = H5Acreate2(owner, t.attribute.c_str(), type, scalar, H5P_DEFAULT, H5P_DEFAULT);
      const double nan = std::numeric_limits<double>::quiet_NaN();
      const long long minus_one = -1;
      H5Awrite(a, type, kind == 2 ? static_cast<const void*>(&nan) : static_cast<const void*>(&minus_one));
      H5Aclose(a);
    }
    H5Sclose(scalar);
    H5Oclose(owner);
    std::printf("%s attribute %s: mutation %d\n", t.object.c_str(), t.attribute.c_str(), kind);
  } else {
    const hid_t d = H5Dopen2(file, t.object.c_str(), H5P_DEFAULT);
    const hid_t type = H5Dget_type(d);
    const hid_t space = H5Dget_space(d);
    const int rank = H5Sget_simple_extent_ndims(space);
    std::vector<hsize_t> dims(static_cast<std::size_t>(std::max(rank, 0)));
    if (rank > 0) H5Sget_simple_extent_dims(space, dims.data(), nullptr);
    H5Sclose(space);
    H5Dclose(d);
    H5Ldelete(file, t.object.c_str(), H5P_DEFAULT);
    if (kind == 1 || kind == 2) {
      if (kind == 1 && !dims.empty() && dims[0] > 0) --dims[0];
      const hid_t s = dims.empty() ? H5Screate(H5S_SCALAR) : H5Screate_simple(rank, dims.data(), nullptr);
      const hid_t nd = H5Dcreate2(file, t.object.c_str(), type, s, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
      if (kind == 2) {
        hsize_t n = 1;
        for (hsize_t v : dims) n *= v;
        const std::size_t size = H5Tget_size(type);
        std::vector<unsigned char> buf(static_cast<std::size_t>(n) * size, 0x7f);
        if (H5Tget_class(type) == H5T_FLOAT && (size == 4 || size == 8))
          for (hsize_t i = 0; i < n; ++i) {
            if (size == 4) {
              const float v = std::numeric_limits<float>::quiet_NaN();
              std::memcpy(buf.data() + i * 4, &v, 4);
            } else {
              const double v = std::numeric_limits<double>::quiet_NaN();
              std::memcpy(buf.data() + i * 8, &v, 8);
            }
          }
        if (H5Tget_class(type) != H5T_VLEN && !H5Tis_variable_str(type) && n > 0)
          H5Dwrite(nd, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data());
      }
      H5Dclose(nd);
      H5Sclose(s);
    }
    if (kind == 3) add_string(file, t.object.c_str(), false);
    H5Tclose(type);
    std::printf("%s dataset: mutation %d\n", t.object.c_str(), kind);
  }
  H5Fclose(file);
  return 0;
}
