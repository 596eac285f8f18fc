// 2D line and scatter plots rendered to an Image (fgn/image.hpp): metric curves over time, validation
// against experimental points, Pareto and scaling plots on log axes.
//
//   fgn::Plot p("Dam break: front position");
//   p.set_x_label("t [s]").set_y_label("front x [m]");
//   p.add_line("simulated", t, x_sim);
//   p.add_points("experiment", t_exp, x_exp, fgn::Marker::square);
//   p.save("front.png", 800, 600);
//
// Non-finite points (NaN, inf), and non-positive ones on a log axis, are skipped and break the line.
// Axis ranges are the data's extent plus a small margin unless fixed with set_x_range/set_y_range.
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "fgn/image.hpp"

namespace fgn {

enum class AxisScale { linear, log10 };
enum class Marker { none, circle, square, triangle, cross };
// automatic: the frame corner whose legend box would hide the fewest data (top right on ties).
enum class LegendPosition { automatic, none, top_left, top_right, bottom_left, bottom_right };

struct SeriesStyle {
  bool line = true;
  Marker marker = Marker::none;
  std::optional<Rgba> colour;  // unset: the next colour of the default palette
  double line_width = 1.5;     // pixels at text scale 1 (sizes grow with the plot's text scale)
  double marker_radius = 3.5;  // pixels at text scale 1
};

// The default series colours (the 10 "Tableau" colours: distinct, and readable on white).
Rgba palette_colour(std::size_t index);

// Linear ticks: the multiples of one step 1, 2 or 5 x 10^k inside [lo, hi], the smallest step
// that gives at most max_ticks ticks (but at least two).
std::vector<double> nice_ticks(double lo, double hi, int max_ticks = 8);
// Log10 ticks inside [lo, hi] (0 < lo < hi): decades (every n-th one when more than max_ticks);
// 1, 2, 5 x 10^k when fewer than three decades fall inside; linear nice ticks if even those are
// fewer than two.
std::vector<double> log_ticks(double lo, double hi, int max_ticks = 10);
// Labels for one axis's ticks, formatted alike: fixed decimals to the tick step on linear axes,
// exponents ("2.5e-5") for very large or small values. Log axes: plain numbers ("0.01", "100")
// while all fit in [0.001, 10000), else exponents on all ("1e3", "1e4", "2e5").
std::vector<std::string> tick_labels(const std::vector<double>& ticks, AxisScale scale);

// A resolved axis: its range, ticks and mapping to pixel coordinates.
struct PlotAxis {
  AxisScale scale = AxisScale::linear;
  double lo = 0, hi = 1;        // data range shown
  double px_lo = 0, px_hi = 1;  // pixel coordinate where lo and hi fall (continuous, see Image)
  std::vector<double> ticks, minor_ticks;
  std::vector<std::string> labels;
  double to_pixel(double v) const;
};

// Where render() puts everything for a given image size.
struct PlotLayout {
  int width = 0, height = 0, text_scale = 1, title_scale = 2;
  int left = 0, top = 0, right = 0, bottom = 0;  // data frame: pixels [left, right) x [top, bottom)
  PlotAxis x, y;
  Point2 to_pixel(double xv, double yv) const { return {x.to_pixel(xv), y.to_pixel(yv)}; }
};

class Plot {
 public:
  explicit Plot(std::string title = {}) : title_(std::move(title)) {}

  Plot& set_title(std::string title);
  Plot& set_x_label(std::string label);
  Plot& set_y_label(std::string label);
  Plot& set_x_scale(AxisScale scale);
  Plot& set_y_scale(AxisScale scale);
  // Fixed ranges (lo < hi, both finite; positive on log axes); points outside are clipped.
  Plot& set_x_range(double lo, double hi);
  Plot& set_y_range(double lo, double hi);
  Plot& set_grid(bool on);
  Plot& set_legend(LegendPosition where);
  // Integer scale of all text and line sizes; 0 (the default) picks one from the image size.
  Plot& set_text_scale(int scale);

  // x and y must have equal lengths; an empty series is allowed (it only shows in the legend), as is
  // an empty label (the series is left out of the legend).
  Plot& add_series(std::string label, std::vector<double> x, std::vector<double> y, SeriesStyle style = {});
  Plot& add_line(std::string label, std::vector<double> x, std::vector<double> y);
  Plot& add_points(std::string label, std::vector<double> x, std::vector<double> y, Marker marker = Marker::circle);
  std::size_t num_series() const { return series_.size(); }

  PlotLayout layout(int width, int height) const;
  Image render(int width, int height) const;
  void save(const std::string& path, int width = 800, int height = 600) const;  // PNG

 private:
  struct Series {
    std::string label;
    std::vector<double> x, y;
    SeriesStyle style;
    Rgba colour;
  };
  struct AxisSpec {
    std::string label;
    AxisScale scale = AxisScale::linear;
    std::optional<std::pair<double, double>> range;
  };
  std::pair<double, double> resolve_range(const AxisSpec& spec, bool is_x) const;

  std::string title_;
  AxisSpec x_, y_;
  bool grid_ = true;
  LegendPosition legend_ = LegendPosition::automatic;
  int text_scale_ = 0;
  std::vector<Series> series_;
};

}  // namespace fgn
