// Validation of the solver against experiment: the 2D dam break of Martin & Moyce (1952) and
// Koshizuka & Oka (1996) (validation/data). A column of width a and height n²a (n² = 2) collapses
// against the back wall; the surge front position x and the residual column height η at the back
// wall are compared in the experiments' dimensionless forms
//   Z = x/a against T = t √(2g/a)   (surge front)      H = η/(n²a) against τ = t √(g/a)   (column).
#pragma once

#include <limits>
#include <string>
#include <vector>

#include "fgn/trajectory.hpp"

namespace fgn {

struct DamBreakGeometry {
  double a = 0.25;            // column width, m
  double height_ratio = 2.0;  // n² = column height / a
  double back_wall_x = 0.0;   // x of the back wall's inner face, m
  double floor_z = 0.0;       // z of the floor's inner face, m
  double l0 = 0.0;            // particle spacing, m
  double g = 9.8065;          // m/s²
};

// Per-frame front position and column height from a trajectory.
struct DamBreakSeries {
  std::vector<double> t;       // s
  std::vector<double> front;   // x of the surge front (leading particle's outer edge), m
  std::vector<double> height;  // height of the water at the back wall, m
};

// The front is the outer edge (centre + l0/2) of the leading fluid particle within 3 l0 of the
// floor that has at least two fluid neighbours within 2.1 l0 (isolated droplets thrown ahead do not
// count); the column height is the top edge of the highest fluid particle within 2 l0 of the back
// wall, likewise with two neighbours.
DamBreakSeries dam_break_series(const TrajectoryReader& run, const DamBreakGeometry& geo);

// A series in the experiments' variables: Z = x/a and H = η/(n²a) against T = t √(2g/a) and
// τ = t √(g/a), x from the back wall and η from the floor.
struct DamBreakCurves {
  std::vector<double> T, Z, tau, H;
};
DamBreakCurves dimensionless(const DamBreakSeries& s, const DamBreakGeometry& geo);

// One experimental curve and the simulation at its points.
struct ValidationCurve {
  std::string name;            // data file stem
  std::string x_label, y_label;
  std::vector<double> x, y_data, y_sim;  // y_sim NaN where the run does not cover x
  double rms = 0.0;            // RMS of y_sim − y_data over the points with x ≤ x_limit
  double x_limit = 0.0;
  std::size_t points_used = 0;
  bool front = false;          // a surge-front curve (Z against T), else the column height
  // Surge-front curves only (NaN for the column height): the time origin's analysis, not part of the
  // pass/fail metric. The simulated curve delayed by `shift` (in T), Z(T − shift) with Z = 1 before
  // the run starts, with the shift in [−0.3, 0.3] (steps of 0.001) that minimises the RMS over the
  // same points, and that RMS. A positive shift means the simulated front leads.
  double shift = std::numeric_limits<double>::quiet_NaN();
  double rms_shifted = std::numeric_limits<double>::quiet_NaN();
};

// Least-squares slope of y over x, over the points with x_from ≤ x ≤ x_to and y finite (NaN for
// fewer than two).
double least_squares_slope(const std::vector<double>& x, const std::vector<double>& y, double x_from, double x_to);

// The simulated front speed dZ/dT: the least-squares slope of Z(T) over the run's frames with
// T_from ≤ T ≤ T_to.
double front_speed(const DamBreakCurves& sim, double T_from, double T_to);

// Reads a data CSV (comment lines start with '#', one header line, numeric columns). For files
// with a leading column naming the column size (Martin & Moyce Fig. 3: a_inch,T,Z), only rows with
// that column equal to `select` are taken when select > 0.
struct CsvTable {
  std::vector<std::string> header;
  std::vector<std::vector<double>> rows;
};
CsvTable read_csv_table(const std::string& path);

// Compares the simulated surge front and column height with every data file of the Martin & Moyce
// and Koshizuka & Oka experiments found in data_dir.
std::vector<ValidationCurve> compare_dam_break(const DamBreakSeries& s, const DamBreakGeometry& geo,
                                               const std::string& data_dir, double front_T_limit = 3.3);

}  // namespace fgn
