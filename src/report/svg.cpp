#include "ccr/svg.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <set>
#include <sstream>

namespace ccr::svg {
namespace {

std::string num(double v) {
  char text[32];
  std::snprintf(text, sizeof text, "%.2f", v);
  return text;
}

std::string tickLabel(double v, bool log_axis) {
  char text[32];
  if (log_axis) {
    std::snprintf(text, sizeof text, "1e%d", static_cast<int>(std::lround(v)));
  } else {
    if (std::abs(v) < 1e-12) v = 0.0;
    std::snprintf(text, sizeof text, "%g", v);
  }
  return text;
}

constexpr double kLeft = 72, kRight = 18, kTop = 34, kBottom = 50;

}  // namespace

std::string escape(const std::string& text) {
  std::string out;
  for (char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&apos;";
        break;
      default:
        // Control characters are not allowed in XML 1.0 text.
        if (static_cast<unsigned char>(c) >= 0x20 || c == '\n' || c == '\t') out += c;
    }
  }
  return out;
}

std::vector<double> niceTicks(double lo, double hi, int target) {
  std::vector<double> ticks;
  if (!std::isfinite(lo) || !std::isfinite(hi)) return ticks;
  if (hi < lo) std::swap(lo, hi);
  if (hi - lo <= 0.0) return {lo};
  const double raw = (hi - lo) / std::max(1, target);
  const double power = std::pow(10.0, std::floor(std::log10(raw)));
  double step = power;
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (m * power >= raw) {
      step = m * power;
      break;
    }
  for (double t = std::ceil(lo / step - 1e-9) * step; t <= hi + 1e-9 * step; t += step) ticks.push_back(t);
  return ticks;
}

std::string paletteColour(int i) {
  static const char* const kColours[] = {"#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd",
                                         "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"};
  return kColours[((i % 10) + 10) % 10];
}

Plot::Plot(std::string title, std::string x_label, std::string y_label)
    : title_(std::move(title)), x_label_(std::move(x_label)), y_label_(std::move(y_label)) {}

Plot& Plot::logY(bool on) {
  log_y_ = on;
  return *this;
}

Plot& Plot::equalAspect(bool on) {
  equal_aspect_ = on;
  return *this;
}

Plot& Plot::points(const std::string& legend, Points2 xy, Style style) {
  series_.push_back({false, legend, std::move(xy), std::move(style), {}, 0.0});
  return *this;
}

Plot& Plot::line(const std::string& legend, Points2 xy, Style style) {
  series_.push_back({true, legend, std::move(xy), std::move(style), {}, 0.0});
  return *this;
}

Plot& Plot::cells(const std::string& legend, Points2 xy, std::vector<double> weights, double cell,
                  Style style) {
  Series s{false, legend, std::move(xy), std::move(style), std::move(weights), 0.0};
  s.weights.resize(s.xy.size(), 1.0);
  s.cell = cell > 0.0 ? cell : 1.0;
  series_.push_back(std::move(s));
  return *this;
}

std::string Plot::render(double width_px, double height_px) const {
  std::ostringstream out;
  out << "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
      << "<svg xmlns=\"http://www.w3.org/2000/svg\" version=\"1.1\" width=\"" << num(width_px)
      << "\" height=\"" << num(height_px) << "\" viewBox=\"0 0 " << num(width_px) << " " << num(height_px)
      << "\">\n"
      << "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  renderInto(out, 0, 0, width_px, height_px);
  out << "</svg>\n";
  return out.str();
}

namespace {

/// A series as the drawing below reads it: Plot::Series is private to the
/// class (the public header declares it), these helpers are not members.
struct SeriesView {
  bool is_line;
  const std::string& legend;
  const Points2& xy;
  const Style& style;
  const std::vector<double>& weights;
  double cell;
};

/// The data range a plot shows and its mapping to the pixels of the axes'
/// box (ax, ay, aw, ah): y in log10 on a log axis.
struct Axes {
  bool log_y = false;
  double smallest_positive = 1e-16;  // what values <= 0 are clamped to on a log axis
  double xlo = INFINITY, xhi = -INFINITY, ylo = INFINITY, yhi = -INFINITY;
  double ax = 0, ay = 0, aw = 0, ah = 0;

  double yValue(double y) const { return log_y ? std::log10(std::max(y, smallest_positive)) : y; }
  double px(double x) const { return ax + (x - xlo) / (xhi - xlo) * aw; }
  double py(double y) const { return ay + ah - (y - ylo) / (yhi - ylo) * ah; }
};

/// A range with room around it: a flat one is opened, a linear one padded
/// by 5% (a log axis is rounded to decades by the caller instead).
void widen(double& lo, double& hi, bool log_axis) {
  if (hi - lo <= 1e-12 * (1.0 + std::abs(lo))) {
    const double pad = log_axis ? 1.0 : 0.5 * (1.0 + std::abs(lo));
    lo -= pad, hi += pad;
  } else if (!log_axis) {
    const double pad = 0.05 * (hi - lo);
    lo -= pad, hi += pad;
  }
}

/// The range over every finite point of every series (a density cell's far
/// corner included), widened, and its mapping to the box (x0, y0, w, h)
/// less the margins for the title, ticks and labels.
Axes fitAxes(const std::vector<SeriesView>& series, bool log_y, bool equal_aspect, double x0, double y0,
             double w, double h) {
  Axes a;
  a.log_y = log_y;
  double smallest_positive = std::numeric_limits<double>::infinity();
  if (log_y)
    for (const SeriesView& s : series)
      for (const auto& p : s.xy)
        if (p.second > 0.0 && std::isfinite(p.second))
          smallest_positive = std::min(smallest_positive, p.second);
  if (std::isfinite(smallest_positive)) a.smallest_positive = smallest_positive;
  for (const SeriesView& s : series)
    for (const auto& p : s.xy) {
      const double y = a.yValue(p.second);
      if (!std::isfinite(p.first) || !std::isfinite(y)) continue;
      a.xlo = std::min(a.xlo, p.first), a.xhi = std::max(a.xhi, p.first + s.cell);
      a.ylo = std::min(a.ylo, y), a.yhi = std::max(a.yhi, s.cell > 0.0 ? a.yValue(p.second + s.cell) : y);
    }
  if (!(a.xlo <= a.xhi)) a.xlo = 0, a.xhi = 1;
  if (!(a.ylo <= a.yhi)) a.ylo = 0, a.yhi = 1;
  widen(a.xlo, a.xhi, false);
  widen(a.ylo, a.yhi, log_y);
  if (log_y) a.ylo = std::floor(a.ylo), a.yhi = std::ceil(a.yhi);

  a.ax = x0 + kLeft, a.ay = y0 + kTop;
  a.aw = std::max(10.0, w - kLeft - kRight), a.ah = std::max(10.0, h - kTop - kBottom);
  if (equal_aspect) {
    // Same mm per pixel on both axes: widen the range that is relatively short.
    const double scale = std::max((a.xhi - a.xlo) / a.aw, (a.yhi - a.ylo) / a.ah);
    const double xc = 0.5 * (a.xlo + a.xhi), yc = 0.5 * (a.ylo + a.yhi);
    a.xlo = xc - 0.5 * scale * a.aw, a.xhi = xc + 0.5 * scale * a.aw;
    a.ylo = yc - 0.5 * scale * a.ah, a.yhi = yc + 0.5 * scale * a.ah;
  }
  return a;
}

/// The title, the grid, the box, the ticks with their labels and the axis
/// labels; opens the plot's group and defines its clip path.
void writeFrame(std::ostream& out, const Axes& a, const std::string& clip, double x0, double y0,
                const std::string& title, const std::string& x_label, const std::string& y_label) {
  const double ax = a.ax, ay = a.ay, aw = a.aw, ah = a.ah;
  out << "<g font-family=\"sans-serif\" font-size=\"12\">\n"
      << "<defs><clipPath id=\"" << clip << "\"><rect x=\"" << num(ax) << "\" y=\"" << num(ay)
      << "\" width=\"" << num(aw) << "\" height=\"" << num(ah) << "\"/></clipPath></defs>\n";
  out << "<text x=\"" << num(ax + 0.5 * aw) << "\" y=\"" << num(y0 + 20)
      << "\" text-anchor=\"middle\" font-size=\"14\">" << escape(title) << "</text>\n";

  // Grid, ticks and labels: a log axis ticks whole decades, at most about 8.
  std::vector<double> xticks = niceTicks(a.xlo, a.xhi, 7);
  std::vector<double> yticks;
  if (a.log_y) {
    const int step = std::max(1, static_cast<int>(std::ceil((a.yhi - a.ylo) / 8.0)));
    for (double t = a.ylo; t <= a.yhi + 1e-9; t += step) yticks.push_back(t);
  } else {
    yticks = niceTicks(a.ylo, a.yhi, 6);
  }
  out << "<g stroke=\"#e0e0e0\" stroke-width=\"1\">\n";
  for (double t : xticks)
    out << "<line x1=\"" << num(a.px(t)) << "\" y1=\"" << num(ay) << "\" x2=\"" << num(a.px(t)) << "\" y2=\""
        << num(ay + ah) << "\"/>\n";
  for (double t : yticks)
    out << "<line x1=\"" << num(ax) << "\" y1=\"" << num(a.py(t)) << "\" x2=\"" << num(ax + aw) << "\" y2=\""
        << num(a.py(t)) << "\"/>\n";
  out << "</g>\n";
  out << "<rect x=\"" << num(ax) << "\" y=\"" << num(ay) << "\" width=\"" << num(aw) << "\" height=\""
      << num(ah) << "\" fill=\"none\" stroke=\"black\" stroke-width=\"1\"/>\n";
  for (double t : xticks)
    out << "<line x1=\"" << num(a.px(t)) << "\" y1=\"" << num(ay + ah) << "\" x2=\"" << num(a.px(t))
        << "\" y2=\"" << num(ay + ah + 5) << "\" stroke=\"black\"/><text x=\"" << num(a.px(t)) << "\" y=\""
        << num(ay + ah + 18) << "\" text-anchor=\"middle\">" << escape(tickLabel(t, false)) << "</text>\n";
  for (double t : yticks)
    out << "<line x1=\"" << num(ax - 5) << "\" y1=\"" << num(a.py(t)) << "\" x2=\"" << num(ax) << "\" y2=\""
        << num(a.py(t)) << "\" stroke=\"black\"/><text x=\"" << num(ax - 8) << "\" y=\"" << num(a.py(t) + 4)
        << "\" text-anchor=\"end\">" << escape(tickLabel(t, a.log_y)) << "</text>\n";
  out << "<text x=\"" << num(ax + 0.5 * aw) << "\" y=\"" << num(ay + ah + 38) << "\" text-anchor=\"middle\">"
      << escape(x_label) << "</text>\n";
  out << "<text transform=\"translate(" << num(x0 + 16) << "," << num(ay + 0.5 * ah)
      << ") rotate(-90)\" text-anchor=\"middle\">" << escape(y_label) << "</text>\n";
}

/// A density series: one square per cell, its opacity the cell's weight.
void writeCells(std::ostream& out, const Axes& a, const SeriesView& s) {
  out << "<g fill=\"" << escape(s.style.colour) << "\">\n";
  for (size_t i = 0; i < s.xy.size(); ++i) {
    const auto& p = s.xy[i];
    const double opacity = s.style.opacity * std::clamp(s.weights[i], 0.0, 1.0);
    if (!std::isfinite(p.first) || !std::isfinite(p.second) || !(opacity > 0.0)) continue;
    const double X0 = a.px(p.first), X1 = a.px(p.first + s.cell);
    const double Y0 = a.py(a.yValue(p.second + s.cell)), Y1 = a.py(a.yValue(p.second));
    out << "<rect x=\"" << num(X0) << "\" y=\"" << num(Y0) << "\" width=\"" << num(X1 - X0) << "\" height=\""
        << num(Y1 - Y0) << "\" fill-opacity=\"" << num(opacity) << "\"/>\n";
  }
  out << "</g>\n";
}

/// A line series: one polyline through its finite points.
void writePolyline(std::ostream& out, const Axes& a, const SeriesView& s) {
  const std::string dash = s.style.dashed ? " stroke-dasharray=\"6,4\"" : "";
  out << "<polyline fill=\"none\" stroke=\"" << escape(s.style.colour) << "\" stroke-width=\""
      << num(s.style.line_width) << "\" stroke-opacity=\"" << num(s.style.opacity) << "\"" << dash
      << " points=\"";
  for (const auto& p : s.xy) {
    const double y = a.yValue(p.second);
    if (std::isfinite(p.first) && std::isfinite(y)) out << num(a.px(p.first)) << "," << num(a.py(y)) << " ";
  }
  out << "\"/>\n";
}

/// A scatter series: one marker per half pixel, so dense clouds stay small files.
void writeMarkers(std::ostream& out, const Axes& a, const SeriesView& s) {
  std::set<std::pair<long, long>> drawn;
  out << "<g fill=\"" << escape(s.style.colour) << "\" fill-opacity=\"" << num(s.style.opacity) << "\">\n";
  for (const auto& p : s.xy) {
    const double y = a.yValue(p.second);
    if (!std::isfinite(p.first) || !std::isfinite(y)) continue;
    const double X = a.px(p.first), Y = a.py(y);
    if (!drawn.insert({std::lround(2 * X), std::lround(2 * Y)}).second) continue;
    out << "<circle cx=\"" << num(X) << "\" cy=\"" << num(Y) << "\" r=\"" << num(s.style.marker_radius)
        << "\"/>\n";
  }
  out << "</g>\n";
}

/// The legend's box: in the corner of the axes (top right, bottom right,
/// top left, bottom left) that hides the fewest data points, the first such.
std::pair<double, double> legendCorner(const Axes& a, const std::vector<SeriesView>& series, double lw,
                                       double lh) {
  double lx = a.ax + a.aw - lw - 8, ly = a.ay + 8;
  long fewest = -1;
  for (int corner = 0; corner < 4; ++corner) {
    const double cx = corner < 2 ? a.ax + a.aw - lw - 8 : a.ax + 8;
    const double cy = corner % 2 == 0 ? a.ay + 8 : a.ay + a.ah - lh - 8;
    long hidden = 0;
    for (const SeriesView& s : series)
      for (const auto& p : s.xy) {
        const double X = a.px(p.first), Y = a.py(a.yValue(p.second));
        hidden += X >= cx && X <= cx + lw && Y >= cy && Y <= cy + lh;
      }
    if (fewest < 0 || hidden < fewest) fewest = hidden, lx = cx, ly = cy;
  }
  return {lx, ly};
}

/// The legend inside the axes: one entry per distinct non-empty legend, in
/// the order the series came, with a sample of the first series' style.
void writeLegend(std::ostream& out, const Axes& a, const std::vector<SeriesView>& series) {
  std::vector<const SeriesView*> entries;
  for (const SeriesView& s : series) {
    if (s.legend.empty()) continue;
    bool seen = false;
    for (const SeriesView* e : entries) seen = seen || e->legend == s.legend;
    if (!seen) entries.push_back(&s);
  }
  if (entries.empty()) return;
  size_t longest = 0;
  for (const SeriesView* e : entries) longest = std::max(longest, e->legend.size());
  const double lw = 40 + 7.0 * longest, lh = 8 + 18.0 * entries.size();
  const auto [lx, ly] = legendCorner(a, series, lw, lh);
  out << "<g class=\"legend\"><rect x=\"" << num(lx) << "\" y=\"" << num(ly) << "\" width=\"" << num(lw)
      << "\" height=\"" << num(lh) << "\" fill=\"white\" fill-opacity=\"0.85\" stroke=\"#999\"/>\n";
  for (size_t i = 0; i < entries.size(); ++i) {
    const SeriesView& s = *entries[i];
    const double ey = ly + 16 + 18.0 * i;
    if (s.is_line)
      out << "<line x1=\"" << num(lx + 6) << "\" y1=\"" << num(ey - 4) << "\" x2=\"" << num(lx + 30)
          << "\" y2=\"" << num(ey - 4) << "\" stroke=\"" << escape(s.style.colour) << "\" stroke-width=\""
          << num(s.style.line_width) << "\"" << (s.style.dashed ? " stroke-dasharray=\"6,4\"" : "") << "/>\n";
    else if (s.cell > 0.0)
      out << "<rect x=\"" << num(lx + 12) << "\" y=\"" << num(ey - 10)
          << "\" width=\"12\" height=\"12\" fill=\"" << escape(s.style.colour) << "\" fill-opacity=\""
          << num(0.6 * s.style.opacity) << "\"/>\n";
    else
      out << "<circle cx=\"" << num(lx + 18) << "\" cy=\"" << num(ey - 4) << "\" r=\"4\" fill=\""
          << escape(s.style.colour) << "\"/>\n";
    out << "<text x=\"" << num(lx + 36) << "\" y=\"" << num(ey) << "\">" << escape(s.legend) << "</text>\n";
  }
  out << "</g>\n";
}

}  // namespace

void Plot::renderInto(std::ostream& out, double x0, double y0, double w, double h) const {
  std::vector<SeriesView> series;
  series.reserve(series_.size());
  for (const Series& s : series_) series.push_back({s.is_line, s.legend, s.xy, s.style, s.weights, s.cell});
  const Axes axes = fitAxes(series, log_y_, equal_aspect_, x0, y0, w, h);
  // One clip path per plot of a figure: its id names the plot's box.
  const std::string clip =
      "clip-" + std::to_string(static_cast<long>(x0)) + "-" + std::to_string(static_cast<long>(y0));
  writeFrame(out, axes, clip, x0, y0, title_, x_label_, y_label_);
  // Series, clipped to the axes.
  out << "<g clip-path=\"url(#" << clip << ")\">\n";
  for (const SeriesView& s : series) {
    if (s.cell > 0.0)
      writeCells(out, axes, s);
    else if (s.is_line)
      writePolyline(out, axes, s);
    else
      writeMarkers(out, axes, s);
  }
  out << "</g>\n";
  writeLegend(out, axes, series);
  out << "</g>\n";
}

std::string figure(const std::vector<Plot>& plots, int columns, double cell_w, double cell_h,
                   const std::string& title) {
  columns = std::max(1, columns);
  const int rows = std::max(1, static_cast<int>((plots.size() + columns - 1) / columns));
  const double top = title.empty() ? 0.0 : 30.0;
  const double width = columns * cell_w, height = top + rows * cell_h;
  std::ostringstream out;
  out << "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
      << "<svg xmlns=\"http://www.w3.org/2000/svg\" version=\"1.1\" width=\"" << num(width) << "\" height=\""
      << num(height) << "\" viewBox=\"0 0 " << num(width) << " " << num(height) << "\">\n"
      << "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  if (!title.empty())
    out << "<text x=\"" << num(0.5 * width)
        << "\" y=\"21\" text-anchor=\"middle\" font-family=\"sans-serif\" "
        << "font-size=\"16\" font-weight=\"bold\">" << escape(title) << "</text>\n";
  for (size_t i = 0; i < plots.size(); ++i)
    plots[i].renderInto(out, (i % columns) * cell_w, top + (i / columns) * cell_h, cell_w, cell_h);
  out << "</svg>\n";
  return out.str();
}

}  // namespace ccr::svg
