#include "fgn/plot.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "fgn/error.hpp"

namespace fgn {

namespace {

constexpr double inf = std::numeric_limits<double>::infinity();

const char* axis_name(bool is_x) { return is_x ? "x" : "y"; }

bool plottable(double v, AxisScale scale) { return std::isfinite(v) && (scale == AxisScale::linear || v > 0); }

double to_axis_space(double v, AxisScale scale) { return scale == AxisScale::log10 ? std::log10(v) : v; }

// "%.{sig}g" with the exponent shortened ("1e-05" -> "1e-5", "2.5e+06" -> "2.5e6") to save width.
std::string format_g(double v, int significant) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*g", significant, v);
  std::string s = buf;
  const std::size_t e = s.find('e');
  if (e == std::string::npos) return s;
  std::string exp = s.substr(e + 1);
  const bool negative = exp[0] == '-';
  exp.erase(0, exp.find_first_not_of("+-0"));
  return s.substr(0, e + 1) + (negative ? "-" : "") + (exp.empty() ? "0" : exp);
}

PlotAxis make_axis(AxisScale scale, double lo, double hi, int max_ticks) {
  PlotAxis a;
  a.scale = scale;
  a.lo = lo;
  a.hi = hi;
  a.ticks = scale == AxisScale::log10 ? log_ticks(lo, hi, max_ticks) : nice_ticks(lo, hi, max_ticks);
  a.labels = tick_labels(a.ticks, scale);
  // Unlabelled ticks at 2..9 x 10^k show a log axis is logarithmic; only when ticks are a decade
  // or less apart, as farther apart the minor ticks would crowd.
  const bool decades_or_denser = a.ticks.size() < 2 || a.ticks[1] / a.ticks[0] < 10.5;
  if (scale == AxisScale::log10 && decades_or_denser && std::log10(hi / lo) <= 12) {
    for (int e = static_cast<int>(std::floor(std::log10(lo))); e <= static_cast<int>(std::ceil(std::log10(hi))); ++e)
      for (int m = 1; m <= 9; ++m) {
        const double v = m * std::pow(10.0, e);
        const bool major =
            std::any_of(a.ticks.begin(), a.ticks.end(), [&](double t) { return std::abs(t - v) <= 1e-9 * v; });
        if (v >= lo && v <= hi && !major) a.minor_ticks.push_back(v);
      }
  }
  return a;
}

int widest_label(const PlotAxis& a, int scale) {
  int w = 0;
  for (const std::string& s : a.labels) w = std::max(w, text_size(s, scale).width);
  return w;
}

// Cuts the segment to the rectangle (Liang-Barsky), so that points far outside a fixed range do
// not reach the rasteriser as huge coordinates. Returns false when nothing is left.
bool clip_segment(Point2& p, Point2& q, double x0, double y0, double x1, double y1) {
  double t0 = 0, t1 = 1;
  const double dx = q.x - p.x, dy = q.y - p.y;
  const double num[4] = {p.x - x0, x1 - p.x, p.y - y0, y1 - p.y}, den[4] = {-dx, dx, -dy, dy};
  for (int k = 0; k < 4; ++k) {
    if (den[k] == 0) {
      if (num[k] < 0) return false;
      continue;
    }
    const double t = num[k] / den[k];
    if (den[k] < 0) t0 = std::max(t0, t);  // entering
    else t1 = std::min(t1, t);             // leaving
    if (t0 > t1) return false;
  }
  const Point2 a = p;
  p = {a.x + t0 * dx, a.y + t0 * dy};
  q = {a.x + t1 * dx, a.y + t1 * dy};
  return true;
}

// Calls point(p) for each plottable point of a series and segment(a, b) for each line piece between
// consecutive ones, in pixel coordinates; an unplottable point breaks the line.
template <class Series, class PointFn, class SegmentFn>
void trace(const Series& sr, const PlotLayout& L, PointFn point, SegmentFn segment) {
  bool have_prev = false;
  Point2 prev;
  for (std::size_t i = 0; i < sr.x.size(); ++i) {
    const bool ok = plottable(sr.x[i], L.x.scale) && plottable(sr.y[i], L.y.scale);
    const Point2 p = ok ? L.to_pixel(sr.x[i], sr.y[i]) : Point2{};
    if (ok) point(p);
    if (ok && have_prev && sr.style.line) segment(prev, p);
    have_prev = ok;
    prev = p;
  }
}

void outline_rect(Image& img, int x0, int y0, int x1, int y1, Rgba c) {
  img.fill_rect(x0, y0, x1, y0 + 1, c);
  img.fill_rect(x0, y1 - 1, x1, y1, c);
  img.fill_rect(x0, y0 + 1, x0 + 1, y1 - 1, c);
  img.fill_rect(x1 - 1, y0 + 1, x1, y1 - 1, c);
}

void draw_marker(Image& img, Marker m, Point2 p, double r, Rgba c, double line_width) {
  switch (m) {
    case Marker::none: break;
    case Marker::circle: img.fill_circle(p.x, p.y, r, c); break;
    case Marker::square: img.fill_rect(p.x - 0.85 * r, p.y - 0.85 * r, p.x + 0.85 * r, p.y + 0.85 * r, c); break;
    // Sizes chosen so each marker looks about as heavy as the circle of the same radius.
    case Marker::triangle:
      img.fill_convex_polygon(
          {{p.x, p.y - 1.25 * r}, {p.x + 1.08 * r, p.y + 0.625 * r}, {p.x - 1.08 * r, p.y + 0.625 * r}}, c);
      break;
    case Marker::cross:
      img.draw_line(p.x - 0.9 * r, p.y - 0.9 * r, p.x + 0.9 * r, p.y + 0.9 * r, c, line_width);
      img.draw_line(p.x - 0.9 * r, p.y + 0.9 * r, p.x + 0.9 * r, p.y - 0.9 * r, c, line_width);
      break;
  }
}

}  // namespace

Rgba palette_colour(std::size_t index) {
  constexpr Rgba tableau[10] = {{31, 119, 180, 255}, {255, 127, 14, 255}, {44, 160, 44, 255},  {214, 39, 40, 255},
                                {148, 103, 189, 255}, {140, 86, 75, 255},  {227, 119, 194, 255}, {127, 127, 127, 255},
                                {188, 189, 34, 255},  {23, 190, 207, 255}};
  return tableau[index % 10];
}

std::vector<double> nice_ticks(double lo, double hi, int max_ticks) {
  FGN_EXPECTS(std::isfinite(lo) && std::isfinite(hi) && lo < hi, "nice_ticks: invalid range [", lo, ", ", hi, "]");
  // Far narrower than the values' magnitude, k * step could no longer tell the ticks apart.
  FGN_EXPECTS(hi - lo > 1e-12 * std::max(std::abs(lo), std::abs(hi)), "nice_ticks: range [", lo, ", ", hi,
              "] is too narrow for its magnitude");
  max_ticks = std::max(max_ticks, 2);
  // Walk up the steps 1, 2, 5 x 10^k from one certainly too small, to the first that fits; the
  // tolerances keep ticks at the range ends that rounding would push just outside.
  const int e = static_cast<int>(std::floor(std::log10((hi - lo) / (max_ticks + 1))));
  const double mantissas[3] = {1, 2, 5};
  std::vector<double> finer;
  for (int i = 0;; ++i) {
    const double step = mantissas[i % 3] * std::pow(10.0, e + i / 3);
    const double k0 = std::ceil(lo / step - 1e-9), k1 = std::floor(hi / step + 1e-9);
    std::vector<double> ticks;
    for (double k = k0; k <= k1; ++k) ticks.push_back(k == 0 ? 0.0 : k * step);
    // With max_ticks 2 or 3 the first step that fits may leave a single tick; one too many beats that.
    if (static_cast<int>(ticks.size()) <= max_ticks) return ticks.size() >= 2 || finer.empty() ? ticks : finer;
    finer = std::move(ticks);
  }
}

std::vector<double> log_ticks(double lo, double hi, int max_ticks) {
  FGN_EXPECTS(std::isfinite(lo) && std::isfinite(hi) && lo > 0 && lo < hi, "log_ticks: invalid range [", lo, ", ",
              hi, "] (a log axis needs 0 < lo < hi)");
  max_ticks = std::max(max_ticks, 2);
  const int e0 = static_cast<int>(std::ceil(std::log10(lo) - 1e-9));
  const int e1 = static_cast<int>(std::floor(std::log10(hi) + 1e-9));
  std::vector<double> ticks;
  if (e1 - e0 + 1 >= 3) {
    const int stride = (e1 - e0 + max_ticks) / max_ticks;  // ceil(count / max_ticks)
    // Multiples of the stride, so that a 2-decade stride labels 1e-2, 1, 1e2 rather than 1e-1, 10.
    const int first = static_cast<int>(std::ceil(static_cast<double>(e0) / stride)) * stride;
    for (int e = first; e <= e1; e += stride) ticks.push_back(std::pow(10.0, e));
    if (ticks.size() >= 2) return ticks;
    ticks.clear();
  }
  for (int e = e0 - 1; e <= e1; ++e)
    for (double m : {1.0, 2.0, 5.0}) {
      const double v = m * std::pow(10.0, e);
      if (v >= lo * (1 - 1e-9) && v <= hi * (1 + 1e-9)) ticks.push_back(v);
    }
  if (ticks.size() >= 2 && static_cast<int>(ticks.size()) <= max_ticks) return ticks;
  return nice_ticks(lo, hi, std::min(max_ticks, 6));
}

std::vector<std::string> tick_labels(const std::vector<double>& ticks, AxisScale scale) {
  std::vector<std::string> labels;
  if (scale == AxisScale::log10) {
    const bool plain = std::all_of(ticks.begin(), ticks.end(), [](double t) { return t >= 1e-3 && t < 1e4; });
    for (double t : ticks) {
      // "%g" alone would mix "1000" and "1e+04" on one axis.
      const int e = static_cast<int>(std::floor(std::log10(t) + 1e-9));
      labels.push_back(plain ? format_g(t, 4) : format_g(t / std::pow(10.0, e), 3) + "e" + std::to_string(e));
    }
    return labels;
  }
  const double step = ticks.size() >= 2 ? ticks[1] - ticks[0] : 0.0;
  double mag = 0;
  for (double t : ticks) mag = std::max(mag, std::abs(t));
  // Fixed notation with as many decimals as the step needs, unless that gets long ("0.00002",
  // "3000000"); all labels of an axis use one notation so they read as one scale.
  const bool exponent = mag >= 1e6 || (step > 0 && step < 1e-4);
  const int step_digit = step > 0 ? static_cast<int>(std::floor(std::log10(step) + 1e-9)) : 0;
  for (double t : ticks) {
    if (step > 0 && std::abs(t) < 1e-6 * step) t = 0;  // no "-0.0"
    if (step <= 0) {
      labels.push_back(format_g(t, 6));
    } else if (exponent) {
      const int digits = t == 0 ? 1 : static_cast<int>(std::floor(std::log10(std::abs(t)))) - step_digit + 1;
      labels.push_back(format_g(t, std::clamp(digits, 1, 15)));
    } else {
      char buf[64];
      std::snprintf(buf, sizeof buf, "%.*f", std::max(0, -step_digit), t);
      labels.push_back(buf);
    }
  }
  return labels;
}

double PlotAxis::to_pixel(double v) const {
  const double t = to_axis_space(v, scale), t0 = to_axis_space(lo, scale), t1 = to_axis_space(hi, scale);
  return px_lo + (t - t0) / (t1 - t0) * (px_hi - px_lo);
}

Plot& Plot::set_title(std::string title) { title_ = std::move(title); return *this; }
Plot& Plot::set_x_label(std::string label) { x_.label = std::move(label); return *this; }
Plot& Plot::set_y_label(std::string label) { y_.label = std::move(label); return *this; }
Plot& Plot::set_x_scale(AxisScale scale) { x_.scale = scale; return *this; }
Plot& Plot::set_y_scale(AxisScale scale) { y_.scale = scale; return *this; }
Plot& Plot::set_grid(bool on) { grid_ = on; return *this; }
Plot& Plot::set_legend(LegendPosition where) { legend_ = where; return *this; }

Plot& Plot::set_x_range(double lo, double hi) {
  FGN_EXPECTS(std::isfinite(lo) && std::isfinite(hi) && lo < hi, "Plot: invalid x range [", lo, ", ", hi, "]");
  x_.range = std::make_pair(lo, hi);
  return *this;
}

Plot& Plot::set_y_range(double lo, double hi) {
  FGN_EXPECTS(std::isfinite(lo) && std::isfinite(hi) && lo < hi, "Plot: invalid y range [", lo, ", ", hi, "]");
  y_.range = std::make_pair(lo, hi);
  return *this;
}

Plot& Plot::set_text_scale(int scale) {
  FGN_EXPECTS(scale >= 0 && scale <= 16, "Plot: text scale ", scale, " is not in 0..16");
  text_scale_ = scale;
  return *this;
}

Plot& Plot::add_series(std::string label, std::vector<double> x, std::vector<double> y, SeriesStyle style) {
  FGN_EXPECTS(x.size() == y.size(), "Plot: series '", label, "' has ", x.size(), " x but ", y.size(), " y values");
  FGN_EXPECTS(style.line || style.marker != Marker::none, "Plot: series '", label, "' has neither a line nor markers");
  const Rgba c = style.colour.value_or(palette_colour(series_.size()));
  series_.push_back({std::move(label), std::move(x), std::move(y), style, c});
  return *this;
}

Plot& Plot::add_line(std::string label, std::vector<double> x, std::vector<double> y) {
  return add_series(std::move(label), std::move(x), std::move(y));
}

Plot& Plot::add_points(std::string label, std::vector<double> x, std::vector<double> y, Marker marker) {
  SeriesStyle style;
  style.line = false;
  style.marker = marker == Marker::none ? Marker::circle : marker;
  return add_series(std::move(label), std::move(x), std::move(y), style);
}

std::pair<double, double> Plot::resolve_range(const AxisSpec& spec, bool is_x) const {
  const bool log = spec.scale == AxisScale::log10;
  if (spec.range) {
    FGN_EXPECTS(!log || spec.range->first > 0, "Plot: the ", axis_name(is_x), " axis is logarithmic but its range [",
                spec.range->first, ", ", spec.range->second, "] is not positive");
    return *spec.range;
  }
  // Only points drawn count: both coordinates must be plottable on their axes.
  double tmin = inf, tmax = -inf;
  for (const Series& s : series_)
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      if (!plottable(s.x[i], x_.scale) || !plottable(s.y[i], y_.scale)) continue;
      const double t = to_axis_space(is_x ? s.x[i] : s.y[i], spec.scale);
      tmin = std::min(tmin, t);
      tmax = std::max(tmax, t);
    }
  if (tmin > tmax) return log ? std::make_pair(1.0, 10.0) : std::make_pair(0.0, 1.0);  // no data
  if (tmax - tmin <= 1e-9 * std::max(std::abs(tmin), std::abs(tmax))) {
    // Constant data: widen around the value so that it lies mid-axis.
    const double half = log ? 0.5 : tmin == 0 ? 1.0 : 0.1 * std::abs(tmin);
    tmin -= half;
    tmax += half;
  } else {
    // A small margin, so markers at the extremes are not cut in half by the frame.
    const double margin = 0.04 * (tmax - tmin);
    tmin -= margin;
    tmax += margin;
  }
  return log ? std::make_pair(std::pow(10.0, tmin), std::pow(10.0, tmax)) : std::make_pair(tmin, tmax);
}

PlotLayout Plot::layout(int width, int height) const {
  FGN_EXPECTS(width >= 100 && height >= 80, "Plot: image size ", width, "x", height, " is too small (at least 100x80)");
  PlotLayout L;
  L.width = width;
  L.height = height;
  // Automatic text scale: 1 up to 599 px (the smaller side), 2 up to 899, ...: about matplotlib's
  // proportions at common report sizes.
  const int s = text_scale_ > 0 ? text_scale_ : std::max(1, std::min(width, height) / 300);
  L.text_scale = s;
  const int text_h = text_size("0", s).height, pad = 6 * s, gap = 4 * s;
  // The title one size up, unless that makes it wider than the image.
  L.title_scale = text_size(title_, s + 1).width <= width - 2 * pad ? s + 1 : s;
  L.top = pad + (title_.empty() ? text_h / 2 : text_size(title_, L.title_scale).height + pad);
  L.bottom = height - (gap + text_h + (x_.label.empty() ? 0 : pad + text_h) + pad);

  // The y axis first: its tick labels' width sets the left margin, and with it the x axis length.
  const auto [ylo, yhi] = resolve_range(y_, false);
  L.y = make_axis(y_.scale, ylo, yhi, std::clamp((L.bottom - L.top) / (3 * text_h), 2, 10));
  L.y.px_lo = L.bottom;
  L.y.px_hi = L.top;
  L.left = pad + (y_.label.empty() ? 0 : text_h + pad) + widest_label(L.y, s) + gap;
  L.right = width - 3 * pad;

  const auto [xlo, xhi] = resolve_range(x_, true);
  for (int pass = 0; pass < 2; ++pass) {
    FGN_EXPECTS(L.right - L.left >= 20 && L.bottom - L.top >= 20, "Plot: image size ", width, "x", height,
                " leaves no room for the data next to the labels");
    // The most ticks whose labels do not collide (at least two character widths apart).
    for (int n = std::clamp((L.right - L.left) / (4 * 6 * s), 2, 12);; --n) {
      L.x = make_axis(x_.scale, xlo, xhi, n);
      L.x.px_lo = L.left;
      L.x.px_hi = L.right;
      double min_gap = inf;
      for (std::size_t i = 1; i < L.x.ticks.size(); ++i)
        min_gap = std::min(min_gap, std::abs(L.x.to_pixel(L.x.ticks[i]) - L.x.to_pixel(L.x.ticks[i - 1])));
      if (n == 2 || min_gap >= widest_label(L.x, s) + 12 * s) break;
    }
    // Move the frame's right edge in if the last tick label would stick out of the image.
    if (L.x.ticks.empty()) break;
    const double overhang = L.x.to_pixel(L.x.ticks.back()) + text_size(L.x.labels.back(), s).width / 2.0 + 2 - width;
    if (overhang <= 0) break;
    L.right -= static_cast<int>(std::ceil(overhang));
  }
  return L;
}

Image Plot::render(int width, int height) const {
  const PlotLayout L = layout(width, height);
  const int s = L.text_scale, text_h = text_size("0", s).height, pad = 6 * s, gap = 4 * s, tick_len = 4 * s;
  const double mid_digit = 3.5 * s;  // from the top of a text box to the middle of digits and capitals
  const Rgba ink{30, 30, 30, 255}, grid_major{222, 222, 222, 255}, grid_minor{240, 240, 240, 255};
  Image img(width, height, 3, colour::white);

  // Grid and ticks sit on whole pixels (1 px wide, crisp); a tick at the range's upper end would
  // land on the frame, so columns and rows are kept inside it.
  auto col = [&](double v) { return std::clamp(static_cast<int>(std::floor(L.x.to_pixel(v))), L.left, L.right - 1); };
  auto row = [&](double v) { return std::clamp(static_cast<int>(std::floor(L.y.to_pixel(v))), L.top, L.bottom - 1); };
  if (grid_) {
    for (double v : L.x.minor_ticks) img.fill_rect(col(v), L.top, col(v) + 1, L.bottom, grid_minor);
    for (double v : L.y.minor_ticks) img.fill_rect(L.left, row(v), L.right, row(v) + 1, grid_minor);
    for (double v : L.x.ticks) img.fill_rect(col(v), L.top, col(v) + 1, L.bottom, grid_major);
    for (double v : L.y.ticks) img.fill_rect(L.left, row(v), L.right, row(v) + 1, grid_major);
  }

  img.set_clip(L.left, L.top, L.right, L.bottom);
  for (const Series& sr : series_) {
    const double lw = sr.style.line_width * s, r = sr.style.marker_radius * s;
    trace(
        sr, L,
        [&](Point2 p) {
          if (p.x > L.left - 2 * r && p.x < L.right + 2 * r && p.y > L.top - 2 * r && p.y < L.bottom + 2 * r)
            draw_marker(img, sr.style.marker, p, r, sr.colour, std::max(1.0, lw));
        },
        [&](Point2 a, Point2 b) {
          if (clip_segment(a, b, L.left - lw - 2, L.top - lw - 2, L.right + lw + 2, L.bottom + lw + 2))
            img.draw_line(a.x, a.y, b.x, b.y, sr.colour, lw);
        });
  }
  img.reset_clip();

  // Frame just outside the data area, then inward ticks and their labels.
  outline_rect(img, L.left - 1, L.top - 1, L.right + 1, L.bottom + 1, ink);
  for (double v : L.x.minor_ticks) img.fill_rect(col(v), L.bottom - tick_len / 2, col(v) + 1, L.bottom, ink);
  for (double v : L.y.minor_ticks) img.fill_rect(L.left, row(v), L.left + tick_len / 2, row(v) + 1, ink);
  for (std::size_t i = 0; i < L.x.ticks.size(); ++i) {
    const int c = col(L.x.ticks[i]);
    img.fill_rect(c, L.bottom - tick_len, c + 1, L.bottom, ink);
    img.draw_text(c - text_size(L.x.labels[i], s).width / 2, L.bottom + gap, L.x.labels[i], ink, s);
  }
  for (std::size_t i = 0; i < L.y.ticks.size(); ++i) {
    const int r = row(L.y.ticks[i]);
    img.fill_rect(L.left, r, L.left + tick_len, r + 1, ink);
    img.draw_text(L.left - gap - text_size(L.y.labels[i], s).width, static_cast<int>(std::lround(r + 0.5 - mid_digit)),
                  L.y.labels[i], ink, s);
  }

  const int frame_cx = (L.left + L.right) / 2, frame_cy = (L.top + L.bottom) / 2;
  if (!title_.empty()) {
    // Centred over the frame, but shifted to stay inside the image where it is long.
    const int w = text_size(title_, L.title_scale).width;
    img.draw_text(std::max(pad, std::min(frame_cx - w / 2, width - pad - w)), pad, title_, ink, L.title_scale);
  }
  if (!x_.label.empty())
    img.draw_text(frame_cx - text_size(x_.label, s).width / 2, L.bottom + gap + text_h + pad, x_.label, ink, s);
  if (!y_.label.empty()) img.draw_text_up(pad, frame_cy - text_size(y_.label, s).width / 2, y_.label, ink, s);

  // Legend: one row per labelled series, a line and/or marker sample and the label.
  std::vector<const Series*> entries;
  for (const Series& sr : series_)
    if (!sr.label.empty()) entries.push_back(&sr);
  if (legend_ == LegendPosition::none || entries.empty()) return img;
  int label_w = 0;
  double max_r = 0;
  for (const Series* sr : entries) {
    label_w = std::max(label_w, text_size(sr->label, s).width);
    if (sr->style.marker != Marker::none) max_r = std::max(max_r, sr->style.marker_radius * s);
  }
  const int sample_w = 22 * s, row_h = std::max(text_h + 4 * s, static_cast<int>(std::ceil(2.5 * max_r)));
  const int box_w = 3 * pad + sample_w + label_w, box_h = pad + static_cast<int>(entries.size()) * row_h;
  auto box_x = [&](LegendPosition w) {
    return w == LegendPosition::top_right || w == LegendPosition::bottom_right ? L.right - pad - box_w : L.left + pad;
  };
  auto box_y = [&](LegendPosition w) {
    return w == LegendPosition::top_left || w == LegendPosition::top_right ? L.top + pad : L.bottom - pad - box_h;
  };
  LegendPosition where = legend_;
  if (where == LegendPosition::automatic) {
    // Count the data the box would hide in each corner: the points, and samples every few pixels
    // along the lines between them.
    std::size_t best = std::numeric_limits<std::size_t>::max();
    for (LegendPosition c : {LegendPosition::top_right, LegendPosition::top_left, LegendPosition::bottom_right,
                             LegendPosition::bottom_left}) {
      const double x0 = box_x(c) - pad, y0 = box_y(c) - pad, x1 = x0 + box_w + 2 * pad, y1 = y0 + box_h + 2 * pad;
      auto hidden = [&](Point2 q) { return q.x >= x0 && q.x <= x1 && q.y >= y0 && q.y <= y1; };
      std::size_t n = 0;
      for (const Series& sr : series_)
        trace(
            sr, L, [&](Point2 p) { n += hidden(p); },
            [&](Point2 a, Point2 b) {
              const int samples = std::min(64, static_cast<int>(std::hypot(b.x - a.x, b.y - a.y) / (4.0 * s)));
              for (int k = 1; k < samples; ++k)
                n += hidden({a.x + (b.x - a.x) * k / samples, a.y + (b.y - a.y) * k / samples});
            });
      if (n < best) best = n, where = c;
    }
  }
  const int bx = box_x(where), by = box_y(where);
  img.fill_rect(bx, by, bx + box_w, by + box_h, {255, 255, 255, 230});  // lets the grid show faintly
  outline_rect(img, bx, by, bx + box_w, by + box_h, {170, 170, 170, 255});
  for (std::size_t k = 0; k < entries.size(); ++k) {
    const Series& sr = *entries[k];
    const double cy = by + pad / 2 + static_cast<int>(k) * row_h + row_h / 2 + 0.5;
    const double x0 = bx + pad, x1 = x0 + sample_w, lw = sr.style.line_width * s;
    if (sr.style.line) img.draw_line(x0, cy, x1, cy, sr.colour, lw);
    draw_marker(img, sr.style.marker, {(x0 + x1) / 2, cy}, sr.style.marker_radius * s, sr.colour, std::max(1.0, lw));
    img.draw_text(static_cast<int>(x1) + pad, static_cast<int>(std::lround(cy - mid_digit)), sr.label, ink, s);
  }
  return img;
}

void Plot::save(const std::string& path, int width, int height) const { write_png(path, render(width, height)); }

}  // namespace fgn
