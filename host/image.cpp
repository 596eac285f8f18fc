#include "fgn/image.hpp"

#include <zlib.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>

#include "fgn/error.hpp"

namespace fgn {

namespace {

// Glyphs of the built-in font, 8 rows of 5 pixels each (bit 4 = leftmost column). Rows 0-6 hold
// capitals and digits with the baseline under row 6; row 7 is for descenders (g j p q y , _).
constexpr int glyph_rows = 8;
constexpr int glyph_cols = 5;
constexpr int glyph_advance = glyph_cols + 1;
using Glyph = std::array<std::uint8_t, glyph_rows>;

constexpr Glyph ascii_glyphs[95] = {
    {0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00}, {0x04, 0x04, 0x04, 0x04, 0x04, 0x00, 0x04, 0x00},  // space !
    {0x0A, 0x0A, 0x0A, 0x00, 0x00, 0x00, 0x00, 0x00}, {0x0A, 0x0A, 0x1F, 0x0A, 0x1F, 0x0A, 0x0A, 0x00},  // " #
    {0x04, 0x0F, 0x14, 0x0E, 0x05, 0x1E, 0x04, 0x00}, {0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03, 0x00},  // $ %
    {0x0C, 0x12, 0x14, 0x08, 0x15, 0x12, 0x0D, 0x00}, {0x04, 0x04, 0x08, 0x00, 0x00, 0x00, 0x00, 0x00},  // & '
    {0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02, 0x00}, {0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08, 0x00},  // ( )
    {0x00, 0x04, 0x15, 0x0E, 0x15, 0x04, 0x00, 0x00}, {0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00, 0x00},  // * +
    {0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x04, 0x08}, {0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00, 0x00},  // , -
    {0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C, 0x00}, {0x00, 0x01, 0x02, 0x04, 0x08, 0x10, 0x00, 0x00},  // . /
    {0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E, 0x00}, {0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E, 0x00},  // 0 1
    {0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F, 0x00}, {0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E, 0x00},  // 2 3
    {0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02, 0x00}, {0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E, 0x00},  // 4 5
    {0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E, 0x00}, {0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08, 0x00},  // 6 7
    {0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E, 0x00}, {0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C, 0x00},  // 8 9
    {0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x0C, 0x00, 0x00}, {0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x04, 0x08, 0x00},  // : ;
    {0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02, 0x00}, {0x00, 0x00, 0x1F, 0x00, 0x1F, 0x00, 0x00, 0x00},  // < =
    {0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08, 0x00}, {0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00},  // > ?
    {0x0E, 0x11, 0x01, 0x0D, 0x15, 0x15, 0x0E, 0x00}, {0x0E, 0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x00},  // @ A
    {0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E, 0x00}, {0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E, 0x00},  // B C
    {0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C, 0x00}, {0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F, 0x00},  // D E
    {0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10, 0x00}, {0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F, 0x00},  // F G
    {0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11, 0x00}, {0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E, 0x00},  // H I
    {0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C, 0x00}, {0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11, 0x00},  // J K
    {0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F, 0x00}, {0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11, 0x00},  // L M
    {0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11, 0x00}, {0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E, 0x00},  // N O
    {0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10, 0x00}, {0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D, 0x00},  // P Q
    {0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11, 0x00}, {0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E, 0x00},  // R S
    {0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x00}, {0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E, 0x00},  // T U
    {0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04, 0x00}, {0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A, 0x00},  // V W
    {0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11, 0x00}, {0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04, 0x00},  // X Y
    {0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F, 0x00}, {0x0E, 0x08, 0x08, 0x08, 0x08, 0x08, 0x0E, 0x00},  // Z [
    {0x00, 0x10, 0x08, 0x04, 0x02, 0x01, 0x00, 0x00}, {0x0E, 0x02, 0x02, 0x02, 0x02, 0x02, 0x0E, 0x00},  // backslash ]
    {0x04, 0x0A, 0x11, 0x00, 0x00, 0x00, 0x00, 0x00}, {0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1F},  // ^ _
    {0x08, 0x04, 0x02, 0x00, 0x00, 0x00, 0x00, 0x00}, {0x00, 0x00, 0x0E, 0x01, 0x0F, 0x11, 0x0F, 0x00},  // ` a
    {0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x1E, 0x00}, {0x00, 0x00, 0x0E, 0x10, 0x10, 0x11, 0x0E, 0x00},  // b c
    {0x01, 0x01, 0x0D, 0x13, 0x11, 0x11, 0x0F, 0x00}, {0x00, 0x00, 0x0E, 0x11, 0x1F, 0x10, 0x0E, 0x00},  // d e
    {0x06, 0x09, 0x08, 0x1C, 0x08, 0x08, 0x08, 0x00}, {0x00, 0x00, 0x0F, 0x11, 0x11, 0x0F, 0x01, 0x0E},  // f g
    {0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x11, 0x00}, {0x04, 0x00, 0x0C, 0x04, 0x04, 0x04, 0x0E, 0x00},  // h i
    {0x02, 0x00, 0x06, 0x02, 0x02, 0x02, 0x12, 0x0C}, {0x10, 0x10, 0x12, 0x14, 0x18, 0x14, 0x12, 0x00},  // j k
    {0x0C, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E, 0x00}, {0x00, 0x00, 0x1A, 0x15, 0x15, 0x15, 0x15, 0x00},  // l m
    {0x00, 0x00, 0x16, 0x19, 0x11, 0x11, 0x11, 0x00}, {0x00, 0x00, 0x0E, 0x11, 0x11, 0x11, 0x0E, 0x00},  // n o
    {0x00, 0x00, 0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10}, {0x00, 0x00, 0x0F, 0x11, 0x11, 0x0F, 0x01, 0x01},  // p q
    {0x00, 0x00, 0x16, 0x19, 0x10, 0x10, 0x10, 0x00}, {0x00, 0x00, 0x0F, 0x10, 0x0E, 0x01, 0x1E, 0x00},  // r s
    {0x08, 0x08, 0x1C, 0x08, 0x08, 0x09, 0x06, 0x00}, {0x00, 0x00, 0x11, 0x11, 0x11, 0x13, 0x0D, 0x00},  // t u
    {0x00, 0x00, 0x11, 0x11, 0x11, 0x0A, 0x04, 0x00}, {0x00, 0x00, 0x11, 0x11, 0x15, 0x15, 0x0A, 0x00},  // v w
    {0x00, 0x00, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x00}, {0x00, 0x00, 0x11, 0x11, 0x11, 0x0F, 0x01, 0x0E},  // x y
    {0x00, 0x00, 0x1F, 0x02, 0x04, 0x08, 0x1F, 0x00}, {0x02, 0x04, 0x04, 0x08, 0x04, 0x04, 0x02, 0x00},  // z {
    {0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x00}, {0x08, 0x04, 0x04, 0x02, 0x04, 0x04, 0x08, 0x00},  // | }
    {0x00, 0x00, 0x08, 0x15, 0x02, 0x00, 0x00, 0x00},  // ~
};

struct ExtraGlyph {
  char32_t code;
  Glyph rows;
};
constexpr ExtraGlyph extra_glyphs[] = {
    {0x00B0, {0x0C, 0x12, 0x12, 0x0C, 0x00, 0x00, 0x00, 0x00}},  // degree
    {0x00B1, {0x04, 0x04, 0x1F, 0x04, 0x04, 0x00, 0x1F, 0x00}},  // plus-minus
    {0x00B2, {0x0C, 0x12, 0x04, 0x08, 0x1E, 0x00, 0x00, 0x00}},  // superscript 2
    {0x00B3, {0x1C, 0x02, 0x0C, 0x02, 0x1C, 0x00, 0x00, 0x00}},  // superscript 3
    {0x00B5, {0x00, 0x00, 0x11, 0x11, 0x11, 0x13, 0x1D, 0x10}},  // micro
    {0x00B7, {0x00, 0x00, 0x00, 0x0C, 0x0C, 0x00, 0x00, 0x00}},  // middle dot
    {0x00D7, {0x00, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x00, 0x00}},  // multiplication
    {0x0394, {0x04, 0x04, 0x0A, 0x0A, 0x11, 0x11, 0x1F, 0x00}},  // Delta
    {0x03C1, {0x00, 0x00, 0x0E, 0x11, 0x11, 0x1E, 0x10, 0x10}},  // rho
    {0x2212, {0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00, 0x00}},  // minus
};

// Drawn for code points the font lacks, so missing text is visible rather than silently dropped.
constexpr Glyph missing_glyph = {0x1F, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1F, 0x00};

const Glyph& glyph_for(char32_t code) {
  if (code >= 32 && code <= 126) return ascii_glyphs[code - 32];
  for (const ExtraGlyph& e : extra_glyphs)
    if (e.code == code) return e.rows;
  return missing_glyph;
}

// Decodes UTF-8 leniently: a malformed byte becomes one unknown code point instead of an error,
// since labels come from users and a wrong glyph is better than a failed report.
std::vector<char32_t> decode_utf8(std::string_view s) {
  std::vector<char32_t> out;
  for (std::size_t i = 0; i < s.size();) {
    const auto b = static_cast<unsigned char>(s[i]);
    const int len = b < 0x80 ? 1 : (b >> 5) == 0x6 ? 2 : (b >> 4) == 0xE ? 3 : (b >> 3) == 0x1E ? 4 : 0;
    if (len == 0 || i + len > s.size()) {
      out.push_back(0xFFFD);
      ++i;
      continue;
    }
    char32_t code = len == 1 ? b : b & (0x7F >> len);
    for (int k = 1; k < len; ++k) code = (code << 6) | (static_cast<unsigned char>(s[i + k]) & 0x3F);
    out.push_back(code);
    i += len;
  }
  return out;
}

// Coordinates may be far outside the image (a zoomed plot); clamp before converting to int.
int clamp_to_int(double v, int lo, int hi) {
  if (!(v > lo)) return lo;  // also NaN
  if (v > hi) return hi;
  return static_cast<int>(v);
}

double clamp01(double v) { return std::min(1.0, std::max(0.0, v)); }

double distance_to_segment(double px, double py, double x0, double y0, double x1, double y1) {
  const double dx = x1 - x0, dy = y1 - y0, len2 = dx * dx + dy * dy;
  const double t = len2 > 0 ? clamp01(((px - x0) * dx + (py - y0) * dy) / len2) : 0.0;
  return std::hypot(px - (x0 + t * dx), py - (y0 + t * dy));
}

void put_u32(std::vector<std::uint8_t>& out, std::uint32_t v) {
  for (int shift = 24; shift >= 0; shift -= 8) out.push_back(static_cast<std::uint8_t>(v >> shift));
}

void put_chunk(std::vector<std::uint8_t>& out, const char* type, const std::vector<std::uint8_t>& body) {
  put_u32(out, static_cast<std::uint32_t>(body.size()));
  const std::size_t start = out.size();
  out.insert(out.end(), type, type + 4);
  out.insert(out.end(), body.begin(), body.end());
  // The CRC covers the chunk type and data, not the length.
  put_u32(out, static_cast<std::uint32_t>(crc32(0L, out.data() + start, static_cast<uInt>(out.size() - start))));
}

constexpr std::uint8_t png_signature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};

}  // namespace

TextSize text_size(std::string_view utf8, int scale) {
  const auto n = static_cast<int>(decode_utf8(utf8).size());
  if (n == 0) return {0, 0};
  return {(n * glyph_advance - 1) * scale, glyph_rows * scale};
}

Image::Image(int width, int height, int channels, Rgba background)
    : width_(width), height_(height), channels_(channels) {
  FGN_EXPECTS(width > 0 && height > 0 && static_cast<double>(width) * height <= (1u << 30),
              "Image: invalid size ", width, "x", height);
  FGN_EXPECTS(channels == 3 || channels == 4, "Image: channels must be 3 (RGB) or 4 (RGBA), not ", channels);
  data_.resize(static_cast<std::size_t>(width) * height * channels);
  reset_clip();
  fill(background);
}

Rgba Image::pixel(int x, int y) const {
  FGN_EXPECTS(x >= 0 && y >= 0 && x < width_ && y < height_, "Image::pixel: (", x, ", ", y,
              ") is outside the ", width_, "x", height_, " image");
  const std::uint8_t* p = &data_[(static_cast<std::size_t>(y) * width_ + x) * channels_];
  return {p[0], p[1], p[2], channels_ == 4 ? p[3] : std::uint8_t{255}};
}

void Image::set_clip(int x0, int y0, int x1, int y1) {
  clip_x0_ = std::max(0, x0);
  clip_y0_ = std::max(0, y0);
  clip_x1_ = std::min(width_, x1);
  clip_y1_ = std::min(height_, y1);
}

void Image::reset_clip() { set_clip(0, 0, width_, height_); }

Image::PixelBox Image::pixels_under(double xmin, double ymin, double xmax, double ymax) const {
  return {clamp_to_int(std::floor(xmin), clip_x0_, clip_x1_), clamp_to_int(std::floor(ymin), clip_y0_, clip_y1_),
          clamp_to_int(std::ceil(xmax), clip_x0_, clip_x1_), clamp_to_int(std::ceil(ymax), clip_y0_, clip_y1_)};
}

void Image::fill(Rgba c) {
  const std::uint8_t px[4] = {c.r, c.g, c.b, c.a};
  for (std::size_t i = 0; i < data_.size(); ++i) data_[i] = px[i % channels_];
}

void Image::set_pixel(int x, int y, Rgba c) {
  if (x < clip_x0_ || y < clip_y0_ || x >= clip_x1_ || y >= clip_y1_) return;
  std::uint8_t* p = &data_[(static_cast<std::size_t>(y) * width_ + x) * channels_];
  p[0] = c.r, p[1] = c.g, p[2] = c.b;
  if (channels_ == 4) p[3] = c.a;
}

void Image::blend_pixel(int x, int y, Rgba c, double coverage) {
  if (x < clip_x0_ || y < clip_y0_ || x >= clip_x1_ || y >= clip_y1_) return;
  const double a = clamp01(coverage) * c.a / 255.0;
  if (a <= 0) return;
  std::uint8_t* p = &data_[(static_cast<std::size_t>(y) * width_ + x) * channels_];
  const double src[3] = {double(c.r), double(c.g), double(c.b)};
  // An RGB image is opaque, so "over" reduces to a linear mix; RGBA composites with the
  // destination alpha (straight alpha, so colours are un-premultiplied afterwards).
  const double dst_a = channels_ == 4 ? p[3] / 255.0 : 1.0;
  const double out_a = a + dst_a * (1 - a);
  for (int k = 0; k < 3; ++k)
    p[k] = static_cast<std::uint8_t>(std::lround((src[k] * a + p[k] * dst_a * (1 - a)) / out_a));
  if (channels_ == 4) p[3] = static_cast<std::uint8_t>(std::lround(out_a * 255));
}

void Image::fill_rect(double x0, double y0, double x1, double y1, Rgba c) {
  if (x0 > x1) std::swap(x0, x1);
  if (y0 > y1) std::swap(y0, y1);
  const PixelBox b = pixels_under(x0, y0, x1, y1);
  for (int y = b.y0; y < b.y1; ++y) {
    const double cy = std::min(y + 1.0, y1) - std::max(double(y), y0);
    for (int x = b.x0; x < b.x1; ++x) blend_pixel(x, y, c, cy * (std::min(x + 1.0, x1) - std::max(double(x), x0)));
  }
}

void Image::draw_line(double x0, double y0, double x1, double y1, Rgba c, double line_width) {
  if (!std::isfinite(x0) || !std::isfinite(y0) || !std::isfinite(x1) || !std::isfinite(y1)) return;
  const double hw = std::max(line_width, 0.0) / 2;
  // A pixel centre farther than hw + 0.5 from the segment gets no coverage; this reach also
  // bounds, for each position along the major axis, the band of pixels worth testing.
  const double reach = hw + 0.5;
  const bool steep = std::abs(y1 - y0) > std::abs(x1 - x0);
  // (u, v): major and minor axis coordinates.
  const double u0 = steep ? y0 : x0, v0 = steep ? x0 : y0, u1 = steep ? y1 : x1, v1 = steep ? x1 : y1;
  const double umin = std::min(u0, u1), umax = std::max(u0, u1);
  auto v_at = [&](double u) {
    u = std::min(umax, std::max(umin, u));
    return u1 == u0 ? v0 : v0 + (u - u0) * (v1 - v0) / (u1 - u0);
  };
  const int lo_u = steep ? clip_y0_ : clip_x0_, hi_u = steep ? clip_y1_ : clip_x1_;
  const int lo_v = steep ? clip_x0_ : clip_y0_, hi_v = steep ? clip_x1_ : clip_y1_;
  const int iu0 = clamp_to_int(std::floor(umin - reach), lo_u, hi_u);
  const int iu1 = clamp_to_int(std::floor(umax + reach) + 1, lo_u, hi_u);
  for (int iu = iu0; iu < iu1; ++iu) {
    const double cu = iu + 0.5, va = v_at(cu - reach), vb = v_at(cu + reach);
    const int iv0 = clamp_to_int(std::floor(std::min(va, vb) - reach), lo_v, hi_v);
    const int iv1 = clamp_to_int(std::floor(std::max(va, vb) + reach) + 1, lo_v, hi_v);
    for (int iv = iv0; iv < iv1; ++iv) {
      const double d = distance_to_segment(cu, iv + 0.5, u0, v0, u1, v1);
      const double cov = clamp01(reach - d);
      if (cov > 0) steep ? blend_pixel(iv, iu, c, cov) : blend_pixel(iu, iv, c, cov);
    }
  }
}

void Image::fill_circle(double cx, double cy, double radius, Rgba c) {
  const double reach = radius + 0.5;
  const PixelBox b = pixels_under(cx - reach, cy - reach, cx + reach, cy + reach);
  for (int y = b.y0; y < b.y1; ++y)
    for (int x = b.x0; x < b.x1; ++x) blend_pixel(x, y, c, reach - std::hypot(x + 0.5 - cx, y + 0.5 - cy));
}

void Image::draw_circle(double cx, double cy, double radius, Rgba c, double line_width) {
  const double hw = std::max(line_width, 0.0) / 2, reach = radius + hw + 0.5;
  const PixelBox b = pixels_under(cx - reach, cy - reach, cx + reach, cy + reach);
  for (int y = b.y0; y < b.y1; ++y)
    for (int x = b.x0; x < b.x1; ++x)
      blend_pixel(x, y, c, hw + 0.5 - std::abs(std::hypot(x + 0.5 - cx, y + 0.5 - cy) - radius));
}

void Image::fill_convex_polygon(const std::vector<Point2>& points, Rgba c) {
  const std::size_t n = points.size();
  if (n < 3) return;
  double area2 = 0, xmin = points[0].x, xmax = xmin, ymin = points[0].y, ymax = ymin;
  for (std::size_t i = 0; i < n; ++i) {
    const Point2 &p = points[i], &q = points[(i + 1) % n];
    area2 += p.x * q.y - q.x * p.y;
    xmin = std::min(xmin, p.x), xmax = std::max(xmax, p.x), ymin = std::min(ymin, p.y), ymax = std::max(ymax, p.y);
  }
  if (area2 == 0 || !std::isfinite(area2)) return;
  const double orient = area2 > 0 ? 1.0 : -1.0;
  const PixelBox b = pixels_under(xmin - 1, ymin - 1, xmax + 1, ymax + 1);
  for (int y = b.y0; y < b.y1; ++y)
    for (int x = b.x0; x < b.x1; ++x) {
      // Coverage from the signed distance to the nearest edge (positive inside): exact along
      // edges, slightly soft at sharp corners, which is invisible at marker sizes.
      double inside = 1e300;
      for (std::size_t i = 0; i < n; ++i) {
        const Point2 &p = points[i], &q = points[(i + 1) % n];
        const double ex = q.x - p.x, ey = q.y - p.y, len = std::hypot(ex, ey);
        if (len == 0) continue;
        inside = std::min(inside, orient * (ex * (y + 0.5 - p.y) - ey * (x + 0.5 - p.x)) / len);
      }
      blend_pixel(x, y, c, inside + 0.5);
    }
}

void Image::draw_text(int x, int y, std::string_view utf8, Rgba c, int scale) {
  draw_glyphs(x, y, utf8, c, scale, false);
}

void Image::draw_text_up(int x, int y, std::string_view utf8, Rgba c, int scale) {
  draw_glyphs(x, y, utf8, c, scale, true);
}

void Image::draw_glyphs(int x, int y, std::string_view utf8, Rgba c, int scale, bool up) {
  FGN_EXPECTS(scale >= 1, "Image::draw_text: scale must be at least 1, not ", scale);
  const std::vector<char32_t> codes = decode_utf8(utf8);
  const int text_w = static_cast<int>(codes.size()) * glyph_advance * scale - scale;
  for (std::size_t k = 0; k < codes.size(); ++k) {
    const Glyph& g = glyph_for(codes[k]);
    for (int row = 0; row < glyph_rows; ++row)
      for (int col = 0; col < glyph_cols; ++col) {
        if (!(g[row] & (0x10 >> col))) continue;
        // (tx, ty): the top-left corner of this font pixel in unrotated text coordinates.
        const int tx = (static_cast<int>(k) * glyph_advance + col) * scale, ty = row * scale;
        for (int sy = 0; sy < scale; ++sy)
          for (int sx = 0; sx < scale; ++sx) {
            // Turning counter-clockwise sends text-right to image-up and text-down to image-right.
            if (up)
              blend_pixel(x + ty + sy, y + text_w - 1 - (tx + sx), c);
            else
              blend_pixel(x + tx + sx, y + ty + sy, c);
          }
      }
  }
}

std::vector<std::uint8_t> encode_png(const Image& image) {
  const int w = image.width(), h = image.height(), ch = image.channels();
  const std::size_t row_bytes = static_cast<std::size_t>(w) * ch;
  // Filter type 0 (none) on every row: plots are mostly flat colour, which deflate handles well
  // without prediction, and the stored bytes stay identical to the image's.
  std::vector<std::uint8_t> raw;
  raw.reserve(h * (row_bytes + 1));
  for (int y = 0; y < h; ++y) {
    raw.push_back(0);
    const auto row = image.data().begin() + static_cast<std::ptrdiff_t>(y * row_bytes);
    raw.insert(raw.end(), row, row + static_cast<std::ptrdiff_t>(row_bytes));
  }
  uLongf z_len = compressBound(static_cast<uLong>(raw.size()));
  std::vector<std::uint8_t> z(z_len);
  const int rc = compress2(z.data(), &z_len, raw.data(), static_cast<uLong>(raw.size()), Z_DEFAULT_COMPRESSION);
  FGN_EXPECTS(rc == Z_OK, "encode_png: zlib compress2 failed (", rc, ")");
  z.resize(z_len);

  std::vector<std::uint8_t> ihdr;
  put_u32(ihdr, static_cast<std::uint32_t>(w));
  put_u32(ihdr, static_cast<std::uint32_t>(h));
  // Bit depth 8, colour type 2 (RGB) or 6 (RGBA), deflate compression, standard filters, no interlace.
  ihdr.insert(ihdr.end(), {8, static_cast<std::uint8_t>(ch == 4 ? 6 : 2), 0, 0, 0});

  std::vector<std::uint8_t> png(std::begin(png_signature), std::end(png_signature));
  put_chunk(png, "IHDR", ihdr);
  put_chunk(png, "IDAT", z);
  put_chunk(png, "IEND", {});
  return png;
}

void write_png(const std::string& path, const Image& image) {
  const std::vector<std::uint8_t> png = encode_png(image);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw Error(detail::concat("cannot open '", path, "' for writing: ", std::strerror(errno)));
  out.write(reinterpret_cast<const char*>(png.data()), static_cast<std::streamsize>(png.size()));
  out.close();
  if (!out) throw Error(detail::concat("cannot write PNG file '", path, "' (disk full?)"));
}

}  // namespace fgn
