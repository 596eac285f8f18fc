// Reference scenes (.npz): a zip archive of .npy arrays, read without Python. The zip reader takes
// the central directory (local headers only locate the data), stored and deflated entries (zlib raw
// inflate), zip64 sizes and offsets (numpy writes zip64 extra fields), and checks each entry's CRC-32.
// The .npy reader parses the header dictionary and checks dtype, shape and fortran_order.
#include <zlib.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "fgn/error.hpp"
#include "fgn/scene.hpp"

namespace fgn {
namespace {

using Bytes = std::vector<unsigned char>;

[[noreturn]] void fail(const std::string& file, const std::string& what) {
  throw Error(detail::concat(file, ": ", what));
}

// Little-endian reads with bounds checks: a truncated archive is an error, never a read past the end.
class Reader {
 public:
  Reader(const Bytes& data, const std::string& file) : data_(data), file_(file) {}
  bool fits(std::uint64_t offset, std::uint64_t count) const {
    return offset <= data_.size() && count <= data_.size() - offset;
  }
  std::uint64_t uint(std::uint64_t offset, int bytes) const {
    if (!fits(offset, static_cast<std::uint64_t>(bytes)))
      fail(file_, detail::concat("truncated zip archive (a record at byte ", offset, " runs past the end of the ",
                                 data_.size(), "-byte file)"));
    std::uint64_t v = 0;
    for (int b = bytes - 1; b >= 0; --b) v = (v << 8) | data_[offset + static_cast<std::uint64_t>(b)];
    return v;
  }
  std::uint32_t u16(std::uint64_t o) const { return static_cast<std::uint32_t>(uint(o, 2)); }
  std::uint32_t u32(std::uint64_t o) const { return static_cast<std::uint32_t>(uint(o, 4)); }
  std::uint64_t u64(std::uint64_t o) const { return uint(o, 8); }
  std::size_t size() const { return data_.size(); }
  const unsigned char* at(std::uint64_t o) const { return data_.data() + o; }

 private:
  const Bytes& data_;
  const std::string& file_;
};

constexpr std::uint32_t sig_local = 0x04034b50, sig_central = 0x02014b50, sig_end = 0x06054b50,
                        sig_end64 = 0x06064b50, sig_locator64 = 0x07064b50;
constexpr std::uint32_t u32_max = 0xFFFFFFFFu;

struct ZipEntry {
  std::string name;
  std::uint32_t method = 0, flags = 0, crc = 0;
  std::uint64_t compressed = 0, size = 0, local_offset = 0;
};

std::map<std::string, ZipEntry> read_central_directory(const Reader& r, const std::string& file) {
  // End of central directory: 22 bytes plus a comment of at most 65535 bytes, found from the back.
  if (r.size() < 22) fail(file, detail::concat("not a zip archive (", r.size(), " bytes, too short)"));
  std::optional<std::uint64_t> eocd;
  const std::uint64_t lowest = r.size() > 22 + 65535 ? r.size() - 22 - 65535 : 0;
  for (std::uint64_t o = r.size() - 22;; --o) {
    if (r.u32(o) == sig_end && o + 22 + r.u16(o + 20) <= r.size()) {
      eocd = o;
      break;
    }
    if (o == lowest) break;
  }
  if (!eocd) fail(file, "not a zip archive (no end-of-central-directory record; truncated?)");
  std::uint64_t entries = r.u16(*eocd + 10), dir_size = r.u32(*eocd + 12), dir_offset = r.u32(*eocd + 16);
  if (entries == 0xFFFF || dir_size == u32_max || dir_offset == u32_max) {
    if (*eocd < 20 || r.u32(*eocd - 20) != sig_locator64) fail(file, "zip64 archive without its zip64 locator");
    const std::uint64_t e64 = r.u64(*eocd - 20 + 8);
    if (r.u32(e64) != sig_end64) fail(file, "zip64 end-of-central-directory record not found");
    entries = r.u64(e64 + 32);
    dir_size = r.u64(e64 + 40);
    dir_offset = r.u64(e64 + 48);
  }
  if (!r.fits(dir_offset, dir_size)) fail(file, "truncated zip archive (the central directory lies past the end)");

  std::map<std::string, ZipEntry> out;
  std::uint64_t o = dir_offset;
  for (std::uint64_t n = 0; n < entries; ++n) {
    if (r.u32(o) != sig_central) fail(file, detail::concat("corrupt zip central directory (entry ", n, ")"));
    ZipEntry e;
    e.flags = r.u16(o + 8);
    e.method = r.u16(o + 10);
    e.crc = r.u32(o + 16);
    e.compressed = r.u32(o + 20);
    e.size = r.u32(o + 24);
    const std::uint32_t name_len = r.u16(o + 28), extra_len = r.u16(o + 30), comment_len = r.u16(o + 32);
    e.local_offset = r.u32(o + 42);
    if (!r.fits(o + 46, std::uint64_t{name_len} + extra_len + comment_len))
      fail(file, "truncated zip central directory");
    e.name.assign(reinterpret_cast<const char*>(r.at(o + 46)), name_len);
    // Zip64 extra field (id 1): the 64-bit values of the fields set to 0xFFFFFFFF, in this order.
    for (std::uint64_t x = o + 46 + name_len; x + 4 <= o + 46 + name_len + extra_len;) {
      const std::uint32_t id = r.u16(x), len = r.u16(x + 2);
      if (id == 1) {
        std::uint64_t f = x + 4;
        if (e.size == u32_max) e.size = r.u64(f), f += 8;
        if (e.compressed == u32_max) e.compressed = r.u64(f), f += 8;
        if (e.local_offset == u32_max) e.local_offset = r.u64(f);
      }
      x += 4 + len;
    }
    out[e.name] = e;
    o += 46 + std::uint64_t{name_len} + extra_len + comment_len;
  }
  return out;
}

Bytes read_entry(const Reader& r, const ZipEntry& e, const std::string& file) {
  const std::string where = file + ": " + e.name;
  if (e.flags & 1u) fail(where, "encrypted zip entries are not supported");
  if (r.u32(e.local_offset) != sig_local) fail(where, "corrupt zip archive (no local header where the directory points)");
  const std::uint64_t data = e.local_offset + 30 + r.u16(e.local_offset + 26) + r.u16(e.local_offset + 28);
  if (!r.fits(data, e.compressed))
    fail(where, detail::concat("truncated zip archive (the entry's ", e.compressed, " bytes run past the end)"));
  // Check the sizes before allocating: a corrupt size must give a message, not std::bad_alloc.
  // Deflate expands at most about 1032:1.
  if (e.method == 0 && e.compressed != e.size) fail(where, "corrupt zip entry (stored, but the sizes differ)");
  if (e.method == 8 && e.size > e.compressed * 1032 + 1024)
    fail(where, detail::concat("corrupt zip entry (", e.compressed, " deflated bytes cannot hold ", e.size, ")"));
  if (e.method != 0 && e.method != 8)
    fail(where, detail::concat("unsupported zip compression method ", e.method, " (only stored and deflate)"));
  Bytes out(static_cast<std::size_t>(e.size));
  if (e.method == 0) {
    std::copy_n(r.at(data), out.size(), out.begin());
  } else {
    z_stream z{};
    if (inflateInit2(&z, -15) != Z_OK) fail(where, "zlib inflateInit2 failed");
    // zlib counts in uInt: feed and drain in pieces so entries over 4 GiB work too.
    std::uint64_t in_left = e.compressed, out_left = e.size;
    z.next_in = const_cast<Bytef*>(r.at(data));
    z.next_out = out.data();
    int rc = Z_OK;
    while (rc == Z_OK) {  // Z_BUF_ERROR (no progress: input exhausted early) ends the loop too
      const auto chunk = [](std::uint64_t left) { return static_cast<uInt>(std::min<std::uint64_t>(left, 1u << 30)); };
      const uInt in_now = chunk(in_left), out_now = chunk(out_left);
      z.avail_in = in_now;
      z.avail_out = out_now;
      rc = inflate(&z, Z_NO_FLUSH);
      in_left -= in_now - z.avail_in;
      out_left -= out_now - z.avail_out;
    }
    const std::string zlib_message = z.msg ? z.msg : "unexpected end of the stream";
    inflateEnd(&z);
    if (rc != Z_STREAM_END || out_left != 0) fail(where, "corrupt deflate data (zlib: " + zlib_message + ")");
  }
  // crc32 takes uInt lengths: sum in pieces.
  uLong crc = crc32(0L, Z_NULL, 0);
  for (std::size_t o = 0; o < out.size(); o += 1u << 30)
    crc = crc32(crc, out.data() + o, static_cast<uInt>(std::min<std::size_t>(out.size() - o, 1u << 30)));
  if (crc != e.crc) fail(where, "CRC-32 mismatch: the archive is corrupt");
  return out;
}

// --- .npy -----------------------------------------------------------------------------------------

struct NpyArray {
  char kind = 0;        // 'f', 'i' or 'u'
  int item_size = 0;
  bool fortran_order = false;
  std::vector<std::uint64_t> shape;
  const unsigned char* data = nullptr;

  // Number of elements, saturating (a corrupt shape must not wrap around to a small count).
  std::uint64_t count() const {
    std::uint64_t n = 1;
    for (auto d : shape) {
      if (d != 0 && n > std::numeric_limits<std::uint64_t>::max() / d) return std::numeric_limits<std::uint64_t>::max();
      n *= d;
    }
    return n;
  }
  // Element [row][col] of a 2-D array (C order: rows contiguous; Fortran order: columns contiguous).
  std::uint64_t offset2(std::uint64_t row, std::uint64_t col) const {
    return fortran_order ? col * shape[0] + row : row * shape[1] + col;
  }
  double number(std::uint64_t element) const {
    const unsigned char* p = data + element * static_cast<std::uint64_t>(item_size);
    std::uint64_t bits = 0;
    for (int b = item_size - 1; b >= 0; --b) bits = (bits << 8) | p[b];
    if (kind == 'f') {
      if (item_size == 4) {
        float f;
        const auto u = static_cast<std::uint32_t>(bits);
        std::memcpy(&f, &u, 4);
        return f;
      }
      double d;
      std::memcpy(&d, &bits, 8);
      return d;
    }
    if (kind == 'i' && item_size < 8 && (bits >> (8 * item_size - 1)) & 1u) bits |= ~std::uint64_t{0} << (8 * item_size);
    return kind == 'i' ? static_cast<double>(static_cast<std::int64_t>(bits)) : static_cast<double>(bits);
  }
};

// The header is a Python dict literal, e.g. {'descr': '<f4', 'fortran_order': False, 'shape': (3, 3), }.
class HeaderParser {
 public:
  HeaderParser(std::string text, std::string where) : s_(std::move(text)), where_(std::move(where)) {}

  NpyArray parse() {
    NpyArray a;
    bool have_descr = false, have_order = false, have_shape = false;
    expect('{');
    while (!peek('}')) {
      const std::string key = quoted();
      expect(':');
      if (key == "descr") {
        parse_descr(quoted(), a);
        have_descr = true;
      } else if (key == "fortran_order") {
        a.fortran_order = boolean();
        have_order = true;
      } else if (key == "shape") {
        a.shape = tuple();
        have_shape = true;
      } else {
        bad(detail::concat("unknown header key '", key, "'"));
      }
      if (!peek('}')) expect(',');
    }
    if (!have_descr || !have_order || !have_shape) bad("header lacks descr, fortran_order or shape");
    return a;
  }

 private:
  [[noreturn]] void bad(const std::string& what) const { fail(where_, "bad .npy header: " + what + " in: " + s_); }
  void skip() {
    while (p_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[p_]))) ++p_;
  }
  bool peek(char c) {
    skip();
    return p_ < s_.size() && s_[p_] == c;
  }
  void expect(char c) {
    if (!peek(c)) bad(detail::concat("expected '", c, "'"));
    ++p_;
  }
  std::string quoted() {
    skip();
    if (p_ >= s_.size() || (s_[p_] != '\'' && s_[p_] != '"')) bad("expected a quoted string");
    const char q = s_[p_++];
    const auto end = s_.find(q, p_);
    if (end == std::string::npos) bad("unterminated string");
    std::string v = s_.substr(p_, end - p_);
    p_ = end + 1;
    return v;
  }
  bool boolean() {
    skip();
    for (const auto& [word, value] : {std::pair<const char*, bool>{"True", true}, {"False", false}})
      if (s_.compare(p_, std::strlen(word), word) == 0) {
        p_ += std::strlen(word);
        return value;
      }
    bad("expected True or False");
  }
  std::vector<std::uint64_t> tuple() {
    std::vector<std::uint64_t> dims;
    expect('(');
    while (!peek(')')) {
      std::uint64_t v = 0;
      std::size_t digits = 0;
      while (p_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[p_]))) {
        if (v > (std::numeric_limits<std::uint64_t>::max() - 9) / 10) bad("dimension too large");
        v = v * 10 + static_cast<std::uint64_t>(s_[p_++] - '0');
        ++digits;
      }
      if (p_ < s_.size() && s_[p_] == 'L') ++p_;  // Python 2 long suffix
      if (digits == 0) bad("expected a dimension");
      dims.push_back(v);
      if (!peek(')')) expect(',');
    }
    ++p_;
    return dims;
  }
  void parse_descr(const std::string& d, NpyArray& a) const {
    if (d.size() < 3) bad("unsupported dtype '" + d + "'");
    const char order = d[0], kind = d[1];
    const std::string size = d.substr(2);
    if (size.size() > 2 || size.find_first_not_of("0123456789") != std::string::npos)
      bad("unsupported dtype '" + d + "'");
    a.kind = kind;
    a.item_size = std::stoi(size);
    const bool known = (kind == 'f' && (a.item_size == 4 || a.item_size == 8)) ||
                       ((kind == 'i' || kind == 'u') &&
                        (a.item_size == 1 || a.item_size == 2 || a.item_size == 4 || a.item_size == 8));
    if (!known) fail(where_, "unsupported dtype '" + d + "' (need float32/float64 or an integer type)");
    if (order == '>' && a.item_size > 1) fail(where_, "big-endian dtype '" + d + "' is not supported");
    if (order != '<' && order != '|' && order != '=' && order != '>') bad("unsupported dtype '" + d + "'");
  }

  std::string s_;
  std::string where_;
  std::size_t p_ = 0;
};

NpyArray parse_npy(const Bytes& b, const std::string& where) {
  static const unsigned char magic[6] = {0x93, 'N', 'U', 'M', 'P', 'Y'};
  if (b.size() < 10 || !std::equal(magic, magic + 6, b.begin())) fail(where, "not a .npy array (bad magic)");
  const int major = b[6];
  if (major < 1 || major > 3) fail(where, detail::concat("unsupported .npy format version ", major));
  const std::size_t len_bytes = major == 1 ? 2 : 4;
  if (b.size() < 8 + len_bytes) fail(where, "truncated .npy header");
  std::size_t header_len = 0;
  for (std::size_t i = len_bytes; i-- > 0;) header_len = (header_len << 8) | b[8 + i];
  const std::size_t start = 8 + len_bytes;
  if (header_len > b.size() - start) fail(where, "truncated .npy header");
  NpyArray a = HeaderParser(std::string(b.begin() + static_cast<std::ptrdiff_t>(start),
                                        b.begin() + static_cast<std::ptrdiff_t>(start + header_len)),
                            where)
                   .parse();
  const std::size_t data_offset = start + header_len;
  const std::uint64_t n = a.count();
  if (n > (b.size() - data_offset) / static_cast<std::uint64_t>(a.item_size) ||
      n * static_cast<std::uint64_t>(a.item_size) != b.size() - data_offset)
    fail(where, detail::concat("array data has ", b.size() - data_offset, " bytes, the header promises ", n, " × ",
                               a.item_size));
  a.data = b.data() + data_offset;
  return a;
}

std::string shape_string(const std::vector<std::uint64_t>& s) {
  std::string out = "(";
  for (std::size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + std::to_string(s[i]);
  return out + (s.size() == 1 ? ",)" : ")");
}

}  // namespace

HostParticles load_npz_particles(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, "cannot open the particle file (missing?)");
  const Bytes bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) fail(path, "cannot read the particle file");
  const Reader reader(bytes, path);
  const auto entries = read_central_directory(reader, path);

  // Entries stay alive while their arrays are read (NpyArray points into them).
  std::map<std::string, Bytes> raw;
  std::map<std::string, NpyArray> arrays;
  for (const char* name : {"pos", "vel", "ptype"}) {
    const auto it = entries.find(std::string(name) + ".npy");
    if (it == entries.end()) {
      if (std::strcmp(name, "vel") == 0) continue;  // optional: zero velocity
      fail(path, detail::concat("no array '", name, "' in the archive (need pos (N,3), ptype (N,), optional vel (N,3))"));
    }
    raw[name] = read_entry(reader, it->second, path);
    arrays[name] = parse_npy(raw[name], path + ": " + it->first);
  }
  const NpyArray& pos = arrays["pos"];
  const NpyArray& type = arrays["ptype"];
  if (pos.kind != 'f' || pos.shape.size() != 2 || pos.shape[1] != 3)
    fail(path, "pos must be a float array of shape (N, 3), got shape " + shape_string(pos.shape));
  const std::uint64_t n = pos.shape[0];
  if (n >= std::numeric_limits<std::uint32_t>::max()) fail(path, detail::concat("too many particles (", n, ")"));
  if ((type.kind != 'i' && type.kind != 'u') || type.shape.size() != 1 || type.shape[0] != n)
    fail(path, detail::concat("ptype must be an integer array of shape (", n, ",), got shape ", shape_string(type.shape)));
  const NpyArray* vel = arrays.count("vel") ? &arrays["vel"] : nullptr;
  if (vel && (vel->kind != 'f' || vel->shape.size() != 2 || vel->shape[0] != n || vel->shape[1] != 3))
    fail(path, detail::concat("vel must be a float array of shape (", n, ", 3), got shape ", shape_string(vel->shape)));

  HostParticles p;
  p.reserve(static_cast<std::size_t>(n));
  for (std::uint64_t i = 0; i < n; ++i) {
    const auto vec = [i](const NpyArray& a) {
      return Vec3{static_cast<float>(a.number(a.offset2(i, 0))), static_cast<float>(a.number(a.offset2(i, 1))),
                  static_cast<float>(a.number(a.offset2(i, 2)))};
    };
    const Vec3 x = vec(pos);
    const Vec3 v = vel ? vec(*vel) : Vec3{};
    if (!std::isfinite(x.x) || !std::isfinite(x.y) || !std::isfinite(x.z) || !std::isfinite(v.x) ||
        !std::isfinite(v.y) || !std::isfinite(v.z))
      fail(path, detail::concat("particle ", i, " has a non-finite position or velocity"));
    const double t = type.number(i);
    if (!(t >= 1 && t <= 3))
      fail(path, detail::concat("ptype[", i, "] = ", t, ": expected 1 (fluid), 2 (wall) or 3 (dummy)"));
    p.push_back(x, v, static_cast<ParticleKind>(static_cast<int>(t)));
  }
  p.sort_by_kind();
  return p;
}

}  // namespace fgn
