// PNG output, drawing primitives, tick selection and plot rendering (fgn/image.hpp, fgn/plot.hpp).
#include <gtest/gtest.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "fgn/error.hpp"
#include "fgn/image.hpp"
#include "fgn/plot.hpp"

namespace fgn {
namespace {

namespace fs = std::filesystem;

// A per-process file name in the temporary directory (tests may run in parallel processes).
std::string temp_path(const std::string& name) {
  return (fs::temp_directory_path() / ("fgn_image_test_" + std::to_string(getpid()) + "_" + name)).string();
}

std::uint32_t be32(const std::uint8_t* p) {
  return (std::uint32_t{p[0]} << 24) | (std::uint32_t{p[1]} << 16) | (std::uint32_t{p[2]} << 8) | p[3];
}

// Checks the file is a PNG holding exactly `img`: signature, every chunk's CRC, IHDR first with the
// image's fields, IEND last, and IDAT inflating to a filter byte (0) plus the pixel bytes per row.
void expect_png_holds(const std::string& path, const Image& img) {
  std::ifstream in(path, std::ios::binary);
  const std::vector<std::uint8_t> f{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
  const std::vector<std::uint8_t> sig = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  ASSERT_TRUE(f.size() >= 8 && std::equal(sig.begin(), sig.end(), f.begin())) << "PNG signature";
  std::vector<std::string> types;
  std::vector<std::uint8_t> ihdr, z;
  for (std::size_t pos = 8; pos + 12 <= f.size();) {
    const std::uint32_t len = be32(&f[pos]);
    ASSERT_LE(pos + 12 + len, f.size()) << "truncated chunk at " << pos;
    const std::uint8_t *type = &f[pos + 4], *body = type + 4;
    types.emplace_back(type, type + 4);
    EXPECT_EQ(crc32(crc32(0L, type, 4), body, len), be32(body + len)) << "CRC of chunk " << types.back();
    if (types.back() == "IHDR") ihdr.assign(body, body + len);
    if (types.back() == "IDAT") z.insert(z.end(), body, body + len);
    pos += 12 + len;
  }
  ASSERT_GE(types.size(), 3u);
  EXPECT_EQ(types.front(), "IHDR");
  EXPECT_EQ(types.back(), "IEND");
  ASSERT_EQ(ihdr.size(), 13u);
  EXPECT_EQ(be32(&ihdr[0]), static_cast<std::uint32_t>(img.width()));
  EXPECT_EQ(be32(&ihdr[4]), static_cast<std::uint32_t>(img.height()));
  // Bit depth 8, colour type RGB (2) or RGBA (6), deflate, standard filters, no interlace.
  const std::vector<std::uint8_t> fields = {8, static_cast<std::uint8_t>(img.channels() == 4 ? 6 : 2), 0, 0, 0};
  EXPECT_EQ(std::vector<std::uint8_t>(ihdr.begin() + 8, ihdr.end()), fields);

  const std::size_t row = static_cast<std::size_t>(img.width()) * img.channels();
  const std::size_t expected = img.height() * (1 + row);
  std::vector<std::uint8_t> raw(expected + 16);  // room to notice extra bytes
  uLongf raw_len = static_cast<uLongf>(raw.size());
  ASSERT_EQ(uncompress(raw.data(), &raw_len, z.data(), static_cast<uLong>(z.size())), Z_OK);
  ASSERT_EQ(raw_len, expected);
  for (int y = 0; y < img.height(); ++y) {
    EXPECT_EQ(raw[y * (1 + row)], 0) << "filter byte of row " << y;
    EXPECT_EQ(std::memcmp(&raw[y * (1 + row) + 1], &img.data()[y * row], row), 0) << "pixels of row " << y;
  }
}

TEST(ImagePng, ImagePngIsValidRgbAndRgba) {
  for (int channels : {3, 4}) {
    Image img(13, 7, channels, {10, 20, 30, 255});
    img.set_pixel(0, 0, {255, 0, 0, 255});
    img.set_pixel(12, 6, {0, 255, 0, 128});
    img.draw_line(0, 3.5, 13, 3.5, {0, 0, 255, 200});
    const std::string p = temp_path("img" + std::to_string(channels) + ".png");
    write_png(p, img);
    expect_png_holds(p, img);
    fs::remove(p);
  }
}

TEST(ImageDraw, ImageBlendMixesByAlphaAndCoverage) {
  Image img(4, 1);
  img.blend_pixel(0, 0, {0, 0, 0, 255}, 0.5);
  img.blend_pixel(1, 0, {0, 0, 0, 128});
  img.blend_pixel(2, 0, {0, 0, 0, 255}, 1.0);
  EXPECT_NEAR(img.pixel(0, 0).r, 127.5, 1);
  EXPECT_NEAR(img.pixel(1, 0).r, 127, 1);
  EXPECT_EQ(img.pixel(2, 0), colour::black);
  EXPECT_EQ(img.pixel(3, 0), colour::white);
  EXPECT_THROW(img.pixel(4, 0), Error);
  EXPECT_THROW(Image(0, 5), Error);
  EXPECT_THROW(Image(5, 5, 2), Error);
}

TEST(ImageDraw, ImageHorizontalLineCoversItsRowOnly) {
  Image img(64, 40);
  const Rgba red{200, 0, 0, 255};
  img.draw_line(10, 20.5, 50, 20.5, red, 1.0);
  for (int x = 10; x < 50; ++x) EXPECT_EQ(img.pixel(x, 20), red) << x;
  for (int y = 0; y < 40; ++y)
    for (int x = 0; x < 64; ++x) {
      const bool on_line = y == 20 && x >= 9 && x <= 50;  // includes the half-covered round caps
      if (!on_line) {
        EXPECT_EQ(img.pixel(x, y), colour::white) << x << "," << y;
      }
    }

  // A 3-pixel line covers three rows fully.
  Image wide(64, 40);
  wide.draw_line(10, 20.5, 50, 20.5, red, 3.0);
  for (int y = 19; y <= 21; ++y) EXPECT_EQ(wide.pixel(30, y), red) << y;
  EXPECT_EQ(wide.pixel(30, 17), colour::white);
  EXPECT_EQ(wide.pixel(30, 23), colour::white);
}

TEST(ImageDraw, ImageDiagonalLineIsSymmetricAndAntiAliased) {
  Image img(40, 40);
  img.draw_line(5, 5, 35, 35, colour::black, 1.5);
  int partial = 0;
  for (int y = 0; y < 40; ++y)
    for (int x = 0; x < 40; ++x) {
      EXPECT_EQ(img.pixel(x, y), img.pixel(y, x)) << x << "," << y;  // mirror image across the diagonal
      const std::uint8_t v = img.pixel(x, y).r;
      partial += v > 0 && v < 255;
    }
  EXPECT_EQ(img.pixel(20, 20), colour::black);
  EXPECT_GT(partial, 30);  // edges are blended, not jagged
}

TEST(ImageDraw, ImageFilledCircleAreaIsPiRSquared) {
  const double r = 15.3, cx = 40.2, cy = 37.7;
  Image img(80, 80);
  img.fill_circle(cx, cy, r, colour::black);
  double covered = 0;
  for (int y = 0; y < 80; ++y)
    for (int x = 0; x < 80; ++x) {
      const double coverage = (255 - img.pixel(x, y).r) / 255.0;
      covered += coverage;
      const double d = std::hypot(x + 0.5 - cx, y + 0.5 - cy);
      if (d < r - 1) {
        EXPECT_EQ(img.pixel(x, y), colour::black);
      } else if (d > r + 1) {
        EXPECT_EQ(img.pixel(x, y), colour::white);
      }
    }
  EXPECT_NEAR(covered, M_PI * r * r, 0.01 * M_PI * r * r);

  Image ring(80, 80);
  ring.draw_circle(cx, cy, r, colour::black, 2.0);
  EXPECT_EQ(ring.pixel(static_cast<int>(cx), static_cast<int>(cy)), colour::white);  // hollow
  EXPECT_EQ(ring.pixel(static_cast<int>(cx + r), static_cast<int>(cy)), colour::black);

  Image shapes(40, 20);
  shapes.fill_rect(2, 3, 7, 9, colour::black);                               // 5 x 6, exact
  shapes.fill_convex_polygon({{22, 2}, {38, 2}, {22, 18}}, colour::black);  // area 128
  double rect = 0, tri = 0;
  for (int y = 0; y < 20; ++y)
    for (int x = 0; x < 40; ++x) (x < 20 ? rect : tri) += (255 - shapes.pixel(x, y).r) / 255.0;
  EXPECT_EQ(rect, 30);
  EXPECT_NEAR(tri, 128, 2.0);
}

TEST(ImageDraw, ImageClipAndOutOfImageDrawingAreSafe) {
  Image img(30, 30);
  img.set_clip(10, 10, 20, 20);
  img.draw_line(-1e12, 15.5, 1e12, 15.5, colour::black, 3);
  img.fill_circle(15, 15, 100, {0, 0, 0, 100});
  img.draw_text(-50, -50, "outside", colour::black, 3);
  img.draw_line(NAN, 0, 5, 5, colour::black);
  for (int y = 0; y < 30; ++y)
    for (int x = 0; x < 30; ++x) {
      const bool inside = x >= 10 && x < 20 && y >= 10 && y < 20;
      EXPECT_EQ(img.pixel(x, y) != colour::white, inside) << x << "," << y;
    }
}

TEST(ImageDraw, ImageTextStaysInsideItsBox) {
  const std::string text = "Hello, World! t=0.5e-3 [gjpqy] 20\xC2\xB0" "C \xCE\x94t";  // ° and Δ in UTF-8
  for (int scale : {1, 3}) {
    const TextSize ts = text_size(text, scale);
    EXPECT_EQ(ts.height, 8 * scale);
    EXPECT_EQ(ts.width, (38 * 6 - 1) * scale);  // 38 code points
    for (bool up : {false, true}) {
      Image img(ts.width + 40, ts.width + 40);
      const int x0 = 17, y0 = 11;
      up ? img.draw_text_up(x0, y0, text, colour::black, scale) : img.draw_text(x0, y0, text, colour::black, scale);
      const int w = up ? ts.height : ts.width, h = up ? ts.width : ts.height;
      int inside = 0, outside = 0;
      for (int y = 0; y < img.height(); ++y)
        for (int x = 0; x < img.width(); ++x) {
          const bool ink = img.pixel(x, y) != colour::white;
          const bool in_box = x >= x0 && x < x0 + w && y >= y0 && y < y0 + h;
          (in_box ? inside : outside) += ink;
        }
      EXPECT_GT(inside, 150 * scale * scale) << "scale " << scale << " up " << up;
      EXPECT_EQ(outside, 0) << "scale " << scale << " up " << up;
    }
  }
  // Every printable character except the space draws something, and distinct glyphs differ.
  std::vector<std::vector<std::uint8_t>> seen;
  for (char c = 33; c <= 126; ++c) {
    Image img(5, 8);
    img.draw_text(0, 0, std::string(1, c), colour::black);
    EXPECT_NE(img.data(), Image(5, 8).data()) << "glyph '" << c << "'";
    for (const auto& s : seen) EXPECT_NE(img.data(), s) << "glyph '" << c << "' repeats another";
    seen.push_back(img.data());
  }
}

TEST(PlotTicks, PlotNiceTicksUseOneTwoFiveSteps) {
  const std::vector<double> t = nice_ticks(0, 3.3);
  ASSERT_EQ(t.size(), 7u);  // 0, 0.5, ..., 3.0
  for (std::size_t i = 0; i < t.size(); ++i) EXPECT_NEAR(t[i], 0.5 * i, 1e-12);
  const std::vector<double> coarse = nice_ticks(0, 3.3, 4);
  EXPECT_EQ(coarse, (std::vector<double>{0, 1, 2, 3}));
  EXPECT_EQ(nice_ticks(-7, 13), (std::vector<double>{-5, 0, 5, 10}));

  for (double lo : {-1234.5, -0.013, 0.0, 7e-7, 42.0})
    for (double span : {1e-6, 0.37, 5.0, 999.0, 2.5e7}) {
      const std::vector<double> ticks = nice_ticks(lo, lo + span, 8);
      ASSERT_GE(ticks.size(), 2u) << lo << " " << span;
      ASSERT_LE(ticks.size(), 8u) << lo << " " << span;
      const double step = ticks[1] - ticks[0];
      const double m = step / std::pow(10.0, std::floor(std::log10(step) + 1e-9));
      EXPECT_TRUE(std::abs(m - 1) < 1e-4 || std::abs(m - 2) < 1e-4 || std::abs(m - 5) < 1e-4) << step;
      for (double v : ticks) {
        const double tol = 1e-9 * span + 1e-12 * std::abs(lo);  // k * step rounds
        EXPECT_GE(v, lo - tol);
        EXPECT_LE(v, lo + span + tol);
      }
    }
  EXPECT_THROW(nice_ticks(1, 1), Error);
  EXPECT_THROW(nice_ticks(0, NAN), Error);
}

TEST(PlotTicks, PlotLogTicksAreDecades) {
  const std::vector<double> t = log_ticks(3e-3, 2e2);
  const std::vector<double> want = {1e-2, 1e-1, 1, 1e1, 1e2};
  ASSERT_EQ(t.size(), want.size());
  for (std::size_t i = 0; i < t.size(); ++i) EXPECT_NEAR(t[i], want[i], 1e-12 * want[i]);
  EXPECT_EQ(tick_labels(t, AxisScale::log10), (std::vector<std::string>{"0.01", "0.1", "1", "10", "100"}));

  // Many decades: every other one, at even exponents.
  const std::vector<double> wide = log_ticks(1e-9, 1e9, 10);
  ASSERT_EQ(wide.size(), 9u);
  EXPECT_NEAR(wide[0], 1e-8, 1e-20);
  EXPECT_EQ(tick_labels({1e-8, 1e6}, AxisScale::log10), (std::vector<std::string>{"1e-8", "1e6"}));
  EXPECT_EQ(tick_labels({1e2, 1e3, 1e4}, AxisScale::log10), (std::vector<std::string>{"1e2", "1e3", "1e4"}));
  // Under three decades: 1-2-5 steps.
  const std::vector<double> narrow = log_ticks(0.3, 30);
  EXPECT_EQ(tick_labels(narrow, AxisScale::log10), (std::vector<std::string>{"0.5", "1", "2", "5", "10", "20"}));
  EXPECT_THROW(log_ticks(0, 10), Error);
  EXPECT_THROW(log_ticks(-1, 10), Error);
}

TEST(PlotTicks, PlotTickLabelsMatchTheStep) {
  EXPECT_EQ(tick_labels(nice_ticks(0, 3.3), AxisScale::linear),
            (std::vector<std::string>{"0.0", "0.5", "1.0", "1.5", "2.0", "2.5", "3.0"}));
  EXPECT_EQ(tick_labels({-10, 0, 10}, AxisScale::linear), (std::vector<std::string>{"-10", "0", "10"}));
  EXPECT_EQ(tick_labels({1e-5, 1.5e-5, 2e-5}, AxisScale::linear), (std::vector<std::string>{"1e-5", "1.5e-5", "2e-5"}));
  EXPECT_EQ(tick_labels({0, 2e6, 4e6}, AxisScale::linear), (std::vector<std::string>{"0", "2e6", "4e6"}));
}

// Draws a plot whose series are markers only and checks each point's pixel has the series colour
// exactly where PlotLayout maps it.
TEST(PlotRender, PlotTwoSeriesRenderWherePlotLayoutMapsThem) {
  Plot p("Two series");
  p.set_x_label("time [s]").set_y_label("error").set_y_scale(AxisScale::log10);
  const std::vector<double> x = {0, 0.5, 1.0, 1.5, 2.0}, y1 = {1e-3, 3e-3, 1e-2, 5e-2, 0.2}, y2 = {2, 1, 0.5, 0.3, 0.2};
  p.add_points("first", x, y1, Marker::circle);
  p.add_points("second", x, y2, Marker::square);
  // The automatic legend goes to the corner where it hides no point (top right here).
  const int w = 640, h = 480;
  const PlotLayout L = p.layout(w, h);
  EXPECT_LT(L.left, L.right);
  EXPECT_LT(L.top, L.bottom);
  EXPECT_LE(L.y.lo, 1e-3);
  EXPECT_GE(L.y.hi, 2.0);
  const Image img = p.render(w, h);
  for (std::size_t i = 0; i < x.size(); ++i) {
    for (const auto& [yv, c] : {std::make_pair(y1[i], palette_colour(0)), std::make_pair(y2[i], palette_colour(1))}) {
      const Point2 px = L.to_pixel(x[i], yv);
      if (yv == 0.2 && x[i] == 2.0) continue;  // both series share this point
      EXPECT_EQ(img.pixel(static_cast<int>(px.x), static_cast<int>(px.y)), c) << x[i] << ", " << yv;
    }
  }
  // The mapping itself: the range ends fall on the frame edges, decades evenly spaced.
  EXPECT_DOUBLE_EQ(L.x.to_pixel(L.x.lo), L.left);
  EXPECT_DOUBLE_EQ(L.x.to_pixel(L.x.hi), L.right);
  EXPECT_NEAR(L.y.to_pixel(1e-2) - L.y.to_pixel(1e-1), L.y.to_pixel(1e-1) - L.y.to_pixel(1), 1e-6);

  // With a line and the legend, saved to a file.
  SeriesStyle thick;
  thick.line_width = 4;  // so the pixel nearest the line is fully covered
  p.add_series("a line", {0, 2}, {1e-3, 2}, thick).set_legend(LegendPosition::top_left);
  const Image with_line = p.render(w, h);
  const Point2 mid = L.to_pixel(1.0, std::sqrt(1e-3 * 2));  // the line is straight on a log axis
  EXPECT_EQ(with_line.pixel(static_cast<int>(mid.x), static_cast<int>(mid.y)), palette_colour(2));
  const std::string file = temp_path("plot.png");
  p.save(file, w, h);
  expect_png_holds(file, with_line);
  fs::remove(file);
}

TEST(PlotRender, PlotSkipsNaNAndNonPositiveOnLogAxes) {
  Plot p;
  p.add_series("with gaps", {0, 1, NAN, 3, 4, 5}, {1, 2, 3, NAN, -1, INFINITY},
               [] { SeriesStyle s; s.marker = Marker::triangle; return s; }());
  const PlotLayout L = p.layout(400, 300);
  EXPECT_LT(L.x.lo, 0);
  EXPECT_GT(L.x.hi, 4);  // x = 4 has y = -1, a valid point on a linear axis
  EXPECT_LT(L.y.lo, -1);
  EXPECT_GT(L.y.hi, 2);
  EXPECT_LT(L.y.hi, 3);  // the NaN-x point's y = 3 does not count
  EXPECT_NO_THROW(p.render(400, 300));

  p.set_y_scale(AxisScale::log10);  // now y = -1 drops out too
  const PlotLayout Llog = p.layout(400, 300);
  EXPECT_GT(Llog.x.hi, 1);
  EXPECT_LT(Llog.x.hi, 3);
  EXPECT_NO_THROW(p.render(400, 300));
}

TEST(PlotRender, PlotEmptyAndConstantSeriesGetUsableRanges) {
  Plot empty("nothing yet");
  empty.add_line("no samples", {}, {});
  const PlotLayout L = empty.layout(300, 200);
  EXPECT_EQ(L.x.lo, 0);
  EXPECT_EQ(L.x.hi, 1);
  EXPECT_NO_THROW(empty.render(300, 200));
  EXPECT_NO_THROW(Plot().render(300, 200));

  Plot flat;
  flat.add_line("constant", {1, 2, 3}, {5, 5, 5});
  const PlotLayout F = flat.layout(300, 200);
  EXPECT_LT(F.y.lo, 5);
  EXPECT_GT(F.y.hi, 5);
  EXPECT_GE(F.y.ticks.size(), 2u);
  flat.set_x_range(2, 2.5);  // points outside the fixed range are clipped away
  EXPECT_NO_THROW(flat.render(300, 200));

  Plot single;
  single.set_x_scale(AxisScale::log10).add_points("one point", {7}, {0});
  EXPECT_NO_THROW(single.render(300, 200));
}

TEST(PlotRender, PlotBadInputThrows) {
  Plot p;
  EXPECT_THROW(p.set_x_range(1, 1), Error);
  EXPECT_THROW(p.set_y_range(2, 1), Error);
  EXPECT_THROW(p.set_y_range(0, NAN), Error);
  EXPECT_THROW(p.add_line("mismatch", {1, 2, 3}, {1, 2}), Error);
  EXPECT_THROW(p.render(10, 10), Error);
  p.set_y_scale(AxisScale::log10).set_y_range(0, 10);
  EXPECT_THROW(p.render(400, 300), Error);
}

TEST(PlotRender, PlotUnwritablePathNamesThePath) {
  Plot p("x");
  p.add_line("a", {0, 1}, {0, 1});
  const std::string bad = "/nonexistent-fgn-dir/sub/plot.png";
  try {
    p.save(bad, 200, 150);
    FAIL() << "expected fgn::Error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(bad), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace fgn
