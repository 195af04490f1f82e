// ccr's own SVG plots: 2-D axes with "nice" ticks (linear, or logarithmic
// in y), scatter and line series, a legend, several plots to a figure. Just
// enough for the paper's figures (workspaces, dexterity, convergence), with
// no dependency; the output is a standalone SVG 1.1 document.
//
//   ccr::svg::Plot plot("Mid-plane section", "x (mm)", "z (mm)");
//   plot.equalAspect().points("single catheter", xy, {"#1f77b4"});
//   std::string document = plot.render(640, 480);
#pragma once

#include <ostream>
#include <string>
#include <utility>
#include <vector>

namespace ccr::svg {

using Points2 = std::vector<std::pair<double, double>>;

struct Style {
  std::string colour = "#1f77b4";
  double line_width = 1.5;     ///< px, lines
  double marker_radius = 1.6;  ///< px, points
  bool dashed = false;
  double opacity = 1.0;
};

class Plot {
 public:
  Plot(std::string title, std::string x_label, std::string y_label);

  /// Logarithmic y axis (values <= 0 are clamped to the smallest positive one).
  Plot& logY(bool on = true);
  /// One data unit is as long in x as in y (spatial plots in mm).
  Plot& equalAspect(bool on = true);
  /// A scatter series; an empty legend keeps it out of the legend.
  Plot& points(const std::string& legend, Points2 xy, Style style = {});
  /// A polyline series.
  Plot& line(const std::string& legend, Points2 xy, Style style = {});
  /// A density series: squares of side `cell` (data units) with lower-left
  /// corners xy, filled with the style's colour at opacity
  /// style.opacity * weights[i] (weights in [0, 1]).
  Plot& cells(const std::string& legend, Points2 xy, std::vector<double> weights, double cell,
              Style style = {});

  /// The plot as a standalone SVG document.
  std::string render(double width_px = 640, double height_px = 480) const;
  /// Draws the plot into the box (x, y, w, h) of an enclosing SVG.
  void renderInto(std::ostream& out, double x, double y, double w, double h) const;

 private:
  struct Series {
    bool is_line = false;
    std::string legend;
    Points2 xy;
    Style style;
    std::vector<double> weights;  ///< cells only
    double cell = 0.0;            ///< > 0: a density series
  };
  std::string title_, x_label_, y_label_;
  bool log_y_ = false, equal_aspect_ = false;
  std::vector<Series> series_;
};

/// Plots side by side, `columns` per row, each cell_w x cell_h px, under a title.
std::string figure(const std::vector<Plot>& plots, int columns, double cell_w, double cell_h,
                   const std::string& title = "");

/// Text with &, <, >, " and ' escaped for XML.
std::string escape(const std::string& text);

/// Ticks at 1, 2 or 5 times a power of ten covering [lo, hi], about `target` of them.
std::vector<double> niceTicks(double lo, double hi, int target = 6);

/// Distinct colours for series i = 0, 1, ... (a qualitative palette).
std::string paletteColour(int i);

}  // namespace ccr::svg
