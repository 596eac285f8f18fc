// 8-bit RGB / RGBA raster images: anti-aliased drawing primitives, a built-in bitmap font and PNG
// files. Used by the plots (fgn/plot.hpp) and particle renders; depends on zlib only.
//
// Drawing coordinates are continuous: pixel (i, j) covers [i, i+1) x [j, j+1), so its centre is
// (i + 0.5, j + 0.5) and a 1-pixel line along y = j + 0.5 covers exactly row j. The y axis points down.
// Drawing outside the image (or the clip rectangle) is silently cut off.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace fgn {

struct Rgba {
  std::uint8_t r = 0, g = 0, b = 0, a = 255;  // a: straight (not premultiplied) alpha
};
inline bool operator==(Rgba p, Rgba q) { return p.r == q.r && p.g == q.g && p.b == q.b && p.a == q.a; }
inline bool operator!=(Rgba p, Rgba q) { return !(p == q); }

namespace colour {
inline constexpr Rgba black{0, 0, 0, 255};
inline constexpr Rgba white{255, 255, 255, 255};
inline constexpr Rgba transparent{0, 0, 0, 0};
}  // namespace colour

struct Point2 {
  double x = 0, y = 0;
};

// Size in pixels of a line of text at an integer scale: glyphs are 5x8 cells (the last row for
// descenders) with one column of spacing, so each character advances 6 * scale pixels.
struct TextSize {
  int width = 0, height = 0;
};
TextSize text_size(std::string_view utf8, int scale = 1);

class Image {
 public:
  // channels: 3 (RGB) or 4 (RGBA).
  Image(int width, int height, int channels = 3, Rgba background = colour::white);

  int width() const { return width_; }
  int height() const { return height_; }
  int channels() const { return channels_; }
  // Row-major, top row first, `channels` bytes per pixel (the layout PNG stores).
  const std::vector<std::uint8_t>& data() const { return data_; }
  Rgba pixel(int x, int y) const;  // throws fgn::Error outside the image

  // Later drawing touches only pixels in [x0, x1) x [y0, y1) (intersected with the image).
  void set_clip(int x0, int y0, int x1, int y1);
  void reset_clip();

  void fill(Rgba c);                                           // ignores the clip rectangle
  void set_pixel(int x, int y, Rgba c);                        // replaces, no blending
  void blend_pixel(int x, int y, Rgba c, double coverage = 1);  // "over" with alpha c.a * coverage

  // Axis-aligned rectangle between corners (x0, y0) and (x1, y1); partly covered edge pixels blend.
  void fill_rect(double x0, double y0, double x1, double y1, Rgba c);
  // Segment with round caps, `line_width` pixels wide; coverage falls off over one pixel at the edge.
  void draw_line(double x0, double y0, double x1, double y1, Rgba c, double line_width = 1);
  void fill_circle(double cx, double cy, double radius, Rgba c);
  void draw_circle(double cx, double cy, double radius, Rgba c, double line_width = 1);
  // Convex polygon (either winding); used for triangle and diamond markers.
  void fill_convex_polygon(const std::vector<Point2>& points, Rgba c);

  // Text in the built-in font with the top-left corner of its box (see text_size) at pixel (x, y).
  // Covers printable ASCII and a few symbols (° ± ² ³ µ · × Δ ρ −); others draw as a box.
  void draw_text(int x, int y, std::string_view utf8, Rgba c, int scale = 1);
  // The same text turned 90° counter-clockwise (reading upwards, as a y axis label), with the
  // top-left corner of its box (text_size with width and height swapped) at pixel (x, y).
  void draw_text_up(int x, int y, std::string_view utf8, Rgba c, int scale = 1);

 private:
  // The pixels [x0, x1) x [y0, y1) that the continuous box touches, cut to the clip rectangle.
  struct PixelBox {
    int x0, y0, x1, y1;
  };
  PixelBox pixels_under(double xmin, double ymin, double xmax, double ymax) const;
  void draw_glyphs(int x, int y, std::string_view utf8, Rgba c, int scale, bool up);

  int width_, height_, channels_;
  int clip_x0_, clip_y0_, clip_x1_, clip_y1_;
  std::vector<std::uint8_t> data_;
};

// PNG encoding: 8-bit RGB (colour type 2) or RGBA (6), non-interlaced, filter type 0 on every row.
std::vector<std::uint8_t> encode_png(const Image& image);
void write_png(const std::string& path, const Image& image);  // throws fgn::Error naming the path

}  // namespace fgn
