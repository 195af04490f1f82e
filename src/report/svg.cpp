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

void Plot::renderInto(std::ostream& out, double x0, double y0, double w, double h) const {
  // Data range over every finite point (y in log10 on a log axis).
  double smallest_positive = std::numeric_limits<double>::infinity();
  if (log_y_)
    for (const Series& s : series_)
      for (const auto& p : s.xy)
        if (p.second > 0.0 && std::isfinite(p.second))
          smallest_positive = std::min(smallest_positive, p.second);
  if (!std::isfinite(smallest_positive)) smallest_positive = 1e-16;
  auto yValue = [&](double y) { return log_y_ ? std::log10(std::max(y, smallest_positive)) : y; };
  double xlo = INFINITY, xhi = -INFINITY, ylo = INFINITY, yhi = -INFINITY;
  for (const Series& s : series_)
    for (const auto& p : s.xy) {
      const double y = yValue(p.second);
      if (!std::isfinite(p.first) || !std::isfinite(y)) continue;
      xlo = std::min(xlo, p.first), xhi = std::max(xhi, p.first + s.cell);
      ylo = std::min(ylo, y), yhi = std::max(yhi, s.cell > 0.0 ? yValue(p.second + s.cell) : y);
    }
  if (!(xlo <= xhi)) xlo = 0, xhi = 1;
  if (!(ylo <= yhi)) ylo = 0, yhi = 1;
  auto widen = [](double& lo, double& hi, bool log_axis) {
    if (hi - lo <= 1e-12 * (1.0 + std::abs(lo))) {
      const double pad = log_axis ? 1.0 : 0.5 * (1.0 + std::abs(lo));
      lo -= pad, hi += pad;
    } else if (!log_axis) {
      const double pad = 0.05 * (hi - lo);
      lo -= pad, hi += pad;
    }
  };
  widen(xlo, xhi, false);
  widen(ylo, yhi, log_y_);
  if (log_y_) ylo = std::floor(ylo), yhi = std::ceil(yhi);

  const double ax = x0 + kLeft, ay = y0 + kTop;
  const double aw = std::max(10.0, w - kLeft - kRight), ah = std::max(10.0, h - kTop - kBottom);
  if (equal_aspect_) {
    // Same mm per pixel on both axes: widen the range that is relatively short.
    const double scale = std::max((xhi - xlo) / aw, (yhi - ylo) / ah);
    const double xc = 0.5 * (xlo + xhi), yc = 0.5 * (ylo + yhi);
    xlo = xc - 0.5 * scale * aw, xhi = xc + 0.5 * scale * aw;
    ylo = yc - 0.5 * scale * ah, yhi = yc + 0.5 * scale * ah;
  }
  auto px = [&](double x) { return ax + (x - xlo) / (xhi - xlo) * aw; };
  auto py = [&](double y) { return ay + ah - (y - ylo) / (yhi - ylo) * ah; };

  const std::string clip =
      "clip-" + std::to_string(static_cast<long>(x0)) + "-" + std::to_string(static_cast<long>(y0));
  out << "<g font-family=\"sans-serif\" font-size=\"12\">\n"
      << "<defs><clipPath id=\"" << clip << "\"><rect x=\"" << num(ax) << "\" y=\"" << num(ay)
      << "\" width=\"" << num(aw) << "\" height=\"" << num(ah) << "\"/></clipPath></defs>\n";
  out << "<text x=\"" << num(ax + 0.5 * aw) << "\" y=\"" << num(y0 + 20)
      << "\" text-anchor=\"middle\" font-size=\"14\">" << escape(title_) << "</text>\n";

  // Grid, ticks and labels.
  std::vector<double> xticks = niceTicks(xlo, xhi, 7);
  std::vector<double> yticks;
  if (log_y_) {
    const int step = std::max(1, static_cast<int>(std::ceil((yhi - ylo) / 8.0)));
    for (double t = ylo; t <= yhi + 1e-9; t += step) yticks.push_back(t);
  } else {
    yticks = niceTicks(ylo, yhi, 6);
  }
  out << "<g stroke=\"#e0e0e0\" stroke-width=\"1\">\n";
  for (double t : xticks)
    out << "<line x1=\"" << num(px(t)) << "\" y1=\"" << num(ay) << "\" x2=\"" << num(px(t)) << "\" y2=\""
        << num(ay + ah) << "\"/>\n";
  for (double t : yticks)
    out << "<line x1=\"" << num(ax) << "\" y1=\"" << num(py(t)) << "\" x2=\"" << num(ax + aw) << "\" y2=\""
        << num(py(t)) << "\"/>\n";
  out << "</g>\n";
  out << "<rect x=\"" << num(ax) << "\" y=\"" << num(ay) << "\" width=\"" << num(aw) << "\" height=\""
      << num(ah) << "\" fill=\"none\" stroke=\"black\" stroke-width=\"1\"/>\n";
  for (double t : xticks)
    out << "<line x1=\"" << num(px(t)) << "\" y1=\"" << num(ay + ah) << "\" x2=\"" << num(px(t)) << "\" y2=\""
        << num(ay + ah + 5) << "\" stroke=\"black\"/><text x=\"" << num(px(t)) << "\" y=\""
        << num(ay + ah + 18) << "\" text-anchor=\"middle\">" << escape(tickLabel(t, false)) << "</text>\n";
  for (double t : yticks)
    out << "<line x1=\"" << num(ax - 5) << "\" y1=\"" << num(py(t)) << "\" x2=\"" << num(ax) << "\" y2=\""
        << num(py(t)) << "\" stroke=\"black\"/><text x=\"" << num(ax - 8) << "\" y=\"" << num(py(t) + 4)
        << "\" text-anchor=\"end\">" << escape(tickLabel(t, log_y_)) << "</text>\n";
  out << "<text x=\"" << num(ax + 0.5 * aw) << "\" y=\"" << num(ay + ah + 38) << "\" text-anchor=\"middle\">"
      << escape(x_label_) << "</text>\n";
  out << "<text transform=\"translate(" << num(x0 + 16) << "," << num(ay + 0.5 * ah)
      << ") rotate(-90)\" text-anchor=\"middle\">" << escape(y_label_) << "</text>\n";

  // Series, clipped to the axes.
  out << "<g clip-path=\"url(#" << clip << ")\">\n";
  for (const Series& s : series_) {
    const std::string dash = s.style.dashed ? " stroke-dasharray=\"6,4\"" : "";
    if (s.cell > 0.0) {
      out << "<g fill=\"" << escape(s.style.colour) << "\">\n";
      for (size_t i = 0; i < s.xy.size(); ++i) {
        const auto& p = s.xy[i];
        const double opacity = s.style.opacity * std::clamp(s.weights[i], 0.0, 1.0);
        if (!std::isfinite(p.first) || !std::isfinite(p.second) || !(opacity > 0.0)) continue;
        const double X0 = px(p.first), X1 = px(p.first + s.cell);
        const double Y0 = py(yValue(p.second + s.cell)), Y1 = py(yValue(p.second));
        out << "<rect x=\"" << num(X0) << "\" y=\"" << num(Y0) << "\" width=\"" << num(X1 - X0)
            << "\" height=\"" << num(Y1 - Y0) << "\" fill-opacity=\"" << num(opacity) << "\"/>\n";
      }
      out << "</g>\n";
    } else if (s.is_line) {
      out << "<polyline fill=\"none\" stroke=\"" << escape(s.style.colour) << "\" stroke-width=\""
          << num(s.style.line_width) << "\" stroke-opacity=\"" << num(s.style.opacity) << "\"" << dash
          << " points=\"";
      for (const auto& p : s.xy) {
        const double y = yValue(p.second);
        if (std::isfinite(p.first) && std::isfinite(y)) out << num(px(p.first)) << "," << num(py(y)) << " ";
      }
      out << "\"/>\n";
    } else {
      // One marker per half pixel: dense clouds stay small files.
      std::set<std::pair<long, long>> drawn;
      out << "<g fill=\"" << escape(s.style.colour) << "\" fill-opacity=\"" << num(s.style.opacity)
          << "\">\n";
      for (const auto& p : s.xy) {
        const double y = yValue(p.second);
        if (!std::isfinite(p.first) || !std::isfinite(y)) continue;
        const double X = px(p.first), Y = py(y);
        if (!drawn.insert({std::lround(2 * X), std::lround(2 * Y)}).second) continue;
        out << "<circle cx=\"" << num(X) << "\" cy=\"" << num(Y) << "\" r=\"" << num(s.style.marker_radius)
            << "\"/>\n";
      }
      out << "</g>\n";
    }
  }
  out << "</g>\n";

  // Legend inside the axes, in the corner that hides the fewest data points.
  std::vector<const Series*> entries;
  for (const Series& s : series_) {
    if (s.legend.empty()) continue;
    bool seen = false;
    for (const Series* e : entries) seen = seen || e->legend == s.legend;
    if (!seen) entries.push_back(&s);
  }
  if (!entries.empty()) {
    size_t longest = 0;
    for (const Series* e : entries) longest = std::max(longest, e->legend.size());
    const double lw = 40 + 7.0 * longest, lh = 8 + 18.0 * entries.size();
    double lx = ax + aw - lw - 8, ly = ay + 8;
    long fewest = -1;
    for (int corner = 0; corner < 4; ++corner) {  // top right, bottom right, top left, bottom left
      const double cx = corner < 2 ? ax + aw - lw - 8 : ax + 8;
      const double cy = corner % 2 == 0 ? ay + 8 : ay + ah - lh - 8;
      long hidden = 0;
      for (const Series& s : series_)
        for (const auto& p : s.xy) {
          const double X = px(p.first), Y = py(yValue(p.second));
          hidden += X >= cx && X <= cx + lw && Y >= cy && Y <= cy + lh;
        }
      if (fewest < 0 || hidden < fewest) fewest = hidden, lx = cx, ly = cy;
    }
    out << "<g class=\"legend\"><rect x=\"" << num(lx) << "\" y=\"" << num(ly) << "\" width=\"" << num(lw)
        << "\" height=\"" << num(lh) << "\" fill=\"white\" fill-opacity=\"0.85\" stroke=\"#999\"/>\n";
    for (size_t i = 0; i < entries.size(); ++i) {
      const Series& s = *entries[i];
      const double ey = ly + 16 + 18.0 * i;
      if (s.is_line)
        out << "<line x1=\"" << num(lx + 6) << "\" y1=\"" << num(ey - 4) << "\" x2=\"" << num(lx + 30)
            << "\" y2=\"" << num(ey - 4) << "\" stroke=\"" << escape(s.style.colour) << "\" stroke-width=\""
            << num(s.style.line_width) << "\"" << (s.style.dashed ? " stroke-dasharray=\"6,4\"" : "")
            << "/>\n";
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
