#pragma once
// Small inline-SVG plots for the HTML report (`cohort report`): line plots (with optional
// bands, e.g. mean ± sd), stacked horizontal bar charts and heat maps. No script, no external
// resource: each function returns one <svg> element to paste into a page.
//
// Colours are the Okabe–Ito palette (Okabe & Ito 2008, "Color Universal Design"), which stays
// distinguishable for the common colour-vision deficiencies; lines also differ by dash when a
// plot has more lines than colours. Heat maps use a blue–white–vermillion diverging scale
// (values around a midpoint, e.g. EMG r) or a white–blue sequential scale (activations), both
// from the same palette; each cell's value is also written in its <title> (hover) and, when the
// cell is large enough, as text.
//
// Every element that carries data has class "data" (polylines with a `points` attribute, bars
// and cells as <rect>), so a test can check that a plot has its data.
#include <string>
#include <vector>

namespace cohort::svg {

/// The Okabe–Ito colours, in the order lines take them (black last but one, yellow last: it is
/// the weakest on white).
const std::vector<std::string>& palette();

/// Escapes &, <, >, " and ' for HTML/SVG/XML text and attributes.
std::string escape(const std::string& s);

struct Line {
  std::string label;
  std::vector<double> x, y;  ///< NaN points are left out
  /// Optional band (same length as x): drawn as a translucent polygon (e.g. mean − sd, mean + sd).
  std::vector<double> band_lo, band_hi;
  int colour = 0;  ///< index into palette()
  bool dashed = false;
};

struct LinePlot {
  std::string title, x_label, y_label;
  std::string subtitle;  ///< a second, smaller line under the title (e.g. "r = 0.71, lag 0.02 s")
  std::vector<Line> lines;
  /// Horizontal reference lines (e.g. a threshold), drawn dashed grey with their label.
  std::vector<std::pair<double, std::string>> references;
  int width = 380, height = 240;
  /// At most this many points per line (evenly strided, first and last kept).
  int max_points = 160;
};
std::string line_plot(const LinePlot& p);

struct Bar {
  std::string label;
  std::vector<double> values;  ///< one per segment, stacked left to right
  std::string link;            ///< optional href of the label
};
struct BarChart {
  std::string title, x_label;
  std::vector<std::string> segments;  ///< segment names (legend)
  std::vector<int> colours;           ///< palette index per segment
  std::vector<Bar> bars;
  int width = 520;
};
std::string bar_chart(const BarChart& c);

struct HeatMap {
  std::string title, unit;
  std::vector<std::string> rows, cols;
  std::vector<double> values;  ///< rows × cols, row-major; NaN cells are empty (hatched grey)
  double lo = 0, hi = 1;
  bool diverging = false;  ///< centre (lo + hi)/2 white
};
std::string heat_map(const HeatMap& h);

}  // namespace cohort::svg
