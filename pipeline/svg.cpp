#include "pipeline/svg.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>

namespace cohort::svg {

namespace {

// "nice" tick positions covering [lo, hi] (steps of 1, 2 or 5 × 10^k, about `target` ticks)
std::vector<double> ticks(double lo, double hi, int target) {
  std::vector<double> t;
  const double span = hi - lo;
  if (!(span > 0) || !std::isfinite(span)) return {lo};
  const double raw = span / target;
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (m * mag >= raw) {
      step = m * mag;
      break;
    }
  for (double v = std::ceil(lo / step - 1e-9) * step; v <= hi + 1e-9 * step; v += step) t.push_back(std::fabs(v) < 1e-12 * step ? 0 : v);
  return t;
}

// a tick's label with as many decimals as the tick step needs
std::string tick_text(double v, const std::vector<double>& all) {
  const double step = all.size() > 1 ? all[1] - all[0] : 0;
  if (!(step > 0) || std::fabs(v) >= 1e6 || step < 1e-9) return fmt::format("{:.4g}", v);
  const int decimals = std::clamp(static_cast<int>(-std::floor(std::log10(step) + 1e-9)), 0, 9);
  return fmt::format("{:.{}f}", v, decimals);
}

std::string hex_mix(const std::string& a, const std::string& b, double f) {
  auto comp = [](const std::string& h, int i) { return std::stoi(h.substr(1 + 2 * i, 2), nullptr, 16); };
  f = std::clamp(f, 0.0, 1.0);
  std::string out = "#";
  for (int i = 0; i < 3; ++i) out += fmt::format("{:02x}", static_cast<int>(std::lround(comp(a, i) * (1 - f) + comp(b, i) * f)));
  return out;
}

}  // namespace

const std::vector<std::string>& palette() {
  // Okabe–Ito: blue, vermillion, bluish green, orange, reddish purple, sky blue, black, yellow
  static const std::vector<std::string> p{"#0072B2", "#D55E00", "#009E73", "#E69F00",
                                          "#CC79A7", "#56B4E9", "#000000", "#F0E442"};
  return p;
}

std::string escape(const std::string& s) {
  std::string o;
  o.reserve(s.size());
  for (char c : s) {
    switch (c) {
      case '&': o += "&amp;"; break;
      case '<': o += "&lt;"; break;
      case '>': o += "&gt;"; break;
      case '"': o += "&quot;"; break;
      case '\'': o += "&#39;"; break;
      default: o += c;
    }
  }
  return o;
}

std::string line_plot(const LinePlot& p) {
  const double W = p.width, H = p.height;
  const double ml = 56, mr = 10, mt = p.subtitle.empty() ? 26 : 40, mb = 40;
  const double pw = W - ml - mr, ph = H - mt - mb;
  // data range
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const auto& l : p.lines)
    for (std::size_t i = 0; i < l.x.size() && i < l.y.size(); ++i) {
      if (!std::isfinite(l.x[i]) || !std::isfinite(l.y[i])) continue;
      x0 = std::min(x0, l.x[i]);
      x1 = std::max(x1, l.x[i]);
      double lo = l.y[i], hi = l.y[i];
      if (i < l.band_lo.size() && std::isfinite(l.band_lo[i])) lo = std::min(lo, l.band_lo[i]);
      if (i < l.band_hi.size() && std::isfinite(l.band_hi[i])) hi = std::max(hi, l.band_hi[i]);
      y0 = std::min(y0, lo);
      y1 = std::max(y1, hi);
    }
  for (const auto& r : p.references)
    if (std::isfinite(y0)) {
      y0 = std::min(y0, r.first);
      y1 = std::max(y1, r.first);
    }
  if (!std::isfinite(x0)) x0 = 0, x1 = 1, y0 = 0, y1 = 1;
  if (x1 <= x0) x1 = x0 + 1;
  // a (nearly) constant line: a range of ±10 % around it (±1 when it is 0)
  if (y1 - y0 <= 1e-9 * std::max(1.0, std::max(std::fabs(y0), std::fabs(y1)))) {
    const double c = 0.5 * (y0 + y1), d = std::fabs(c) > 0 ? 0.1 * std::fabs(c) : 1.0;
    y0 = c - d;
    y1 = c + d;
  }
  const double pad = 0.04 * (y1 - y0);
  y0 -= pad;
  y1 += pad;
  const auto X = [&](double x) { return ml + (x - x0) / (x1 - x0) * pw; };
  const auto Y = [&](double y) { return mt + ph - (y - y0) / (y1 - y0) * ph; };

  std::string s = fmt::format(
      "<svg class=\"plot\" xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {0} {1}\" width=\"{0}\" height=\"{1}\" "
      "role=\"img\" aria-label=\"{2}\"><title>{2}</title>",
      p.width, p.height, escape(p.title));
  s += fmt::format("<text x=\"{}\" y=\"16\" class=\"t\">{}</text>", ml, escape(p.title));
  if (!p.subtitle.empty()) s += fmt::format("<text x=\"{}\" y=\"31\" class=\"st\">{}</text>", ml, escape(p.subtitle));
  // axes and grid
  s += fmt::format("<rect x=\"{:.1f}\" y=\"{:.1f}\" width=\"{:.1f}\" height=\"{:.1f}\" class=\"frame\"/>", ml, mt, pw, ph);
  const std::vector<double> yt = ticks(y0, y1, 5), xt = ticks(x0, x1, 5);
  for (double t : yt) {
    const double y = Y(t);
    s += fmt::format("<line x1=\"{:.1f}\" x2=\"{:.1f}\" y1=\"{:.1f}\" y2=\"{:.1f}\" class=\"gl\"/>", ml, ml + pw, y, y);
    s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"yt\">{}</text>", ml - 4, y + 4, tick_text(t, yt));
  }
  for (double t : xt) {
    const double x = X(t);
    s += fmt::format("<line x1=\"{:.1f}\" x2=\"{:.1f}\" y1=\"{:.1f}\" y2=\"{:.1f}\" class=\"gl\"/>", x, x, mt, mt + ph);
    s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"xt\">{}</text>", x, mt + ph + 14, tick_text(t, xt));
  }
  s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"xl\">{}</text>", ml + pw / 2, H - 4, escape(p.x_label));
  s += fmt::format("<text transform=\"translate(12 {:.1f}) rotate(-90)\" class=\"yl\">{}</text>", mt + ph / 2,
                   escape(p.y_label));
  for (const auto& r : p.references) {
    const double y = Y(r.first);
    s += fmt::format("<line x1=\"{:.1f}\" x2=\"{:.1f}\" y1=\"{:.1f}\" y2=\"{:.1f}\" class=\"ref\"/>", ml, ml + pw, y, y);
    s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"rt\">{}</text>", ml + pw - 2, y - 3, escape(r.second));
  }
  // lines (bands first, underneath)
  const auto& pal = palette();
  const auto stride = [&](const Line& l) {
    return std::max<std::size_t>(1, (l.x.size() + p.max_points - 1) / std::max(1, p.max_points));
  };
  for (const auto& l : p.lines) {
    if (l.band_lo.size() != l.x.size() || l.band_hi.size() != l.x.size() || l.x.empty()) continue;
    const std::size_t st = stride(l);
    std::string pts;
    for (std::size_t i = 0; i < l.x.size(); i += st)
      if (std::isfinite(l.band_hi[i])) pts += fmt::format("{:.1f},{:.1f} ", X(l.x[i]), Y(l.band_hi[i]));
    for (std::size_t k = 0, i = (l.x.size() - 1) / st * st; k <= (l.x.size() - 1) / st; ++k, i -= st)
      if (std::isfinite(l.band_lo[i])) pts += fmt::format("{:.1f},{:.1f} ", X(l.x[i]), Y(l.band_lo[i]));
    s += fmt::format("<polygon class=\"band\" fill=\"{}\" points=\"{}\"/>", pal[l.colour % pal.size()], pts);
  }
  int li = 0;
  for (const auto& l : p.lines) {
    const std::size_t st = stride(l);
    std::string pts;
    const std::size_t n = std::min(l.x.size(), l.y.size());
    for (std::size_t i = 0; i < n; i = (i + 1 < n && i + st >= n) ? n - 1 : i + st) {
      if (std::isfinite(l.y[i]) && std::isfinite(l.x[i])) pts += fmt::format("{:.1f},{:.1f} ", X(l.x[i]), Y(l.y[i]));
      if (i == n - 1) break;
    }
    if (!pts.empty()) pts.pop_back();
    const bool dash = l.dashed || li >= static_cast<int>(pal.size());
    s += fmt::format("<polyline class=\"data\" fill=\"none\" stroke=\"{}\" stroke-width=\"1.6\"{} points=\"{}\"><title>{}</title></polyline>",
                     pal[l.colour % pal.size()], dash ? " stroke-dasharray=\"5 3\"" : "", pts, escape(l.label));
    ++li;
  }
  // legend (top right inside the frame) when there is more than one line
  if (p.lines.size() > 1) {
    double y = mt + 12;
    for (const auto& l : p.lines) {
      const double x = ml + pw - 110;
      s += fmt::format("<line x1=\"{:.1f}\" x2=\"{:.1f}\" y1=\"{:.1f}\" y2=\"{:.1f}\" stroke=\"{}\" stroke-width=\"2\"{}/>", x,
                       x + 16, y - 4, y - 4, pal[l.colour % pal.size()], l.dashed ? " stroke-dasharray=\"5 3\"" : "");
      s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"lg\">{}</text>", x + 20, y, escape(l.label.substr(0, 16)));
      y += 13;
    }
  }
  s += "</svg>";
  return s;
}

std::string bar_chart(const BarChart& c) {
  const double label_w = 230, mr = 60, mt = 26, bar_h = 18, gap = 5;
  const double legend_h = c.segments.size() > 1 ? 18 : 0;
  const double H = mt + legend_h + c.bars.size() * (bar_h + gap) + 34;
  const double pw = c.width - label_w - mr;
  double vmax = 0;
  for (const auto& b : c.bars) {
    double t = 0;
    for (double v : b.values) t += std::max(0.0, v);
    vmax = std::max(vmax, t);
  }
  if (!(vmax > 0)) vmax = 1;
  const auto& pal = palette();
  std::string s = fmt::format(
      "<svg class=\"plot\" xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {0} {1:.0f}\" width=\"{0}\" height=\"{1:.0f}\" "
      "role=\"img\" aria-label=\"{2}\"><title>{2}</title><text x=\"4\" y=\"16\" class=\"t\">{2}</text>",
      c.width, H, escape(c.title));
  double lx = label_w;
  for (std::size_t k = 0; k < c.segments.size() && c.segments.size() > 1; ++k) {
    s += fmt::format("<rect x=\"{:.1f}\" y=\"{:.1f}\" width=\"10\" height=\"10\" fill=\"{}\"/>", lx, mt, pal[c.colours[k] % pal.size()]);
    s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"lg\">{}</text>", lx + 14, mt + 9, escape(c.segments[k]));
    lx += 24 + 7.0 * c.segments[k].size();
  }
  double y = mt + legend_h;
  for (const auto& b : c.bars) {
    const std::string lab = escape(b.label.size() > 34 ? b.label.substr(0, 33) + "…" : b.label);
    if (b.link.empty())
      s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"bl\">{}</text>", label_w - 6, y + bar_h - 5, lab);
    else
      s += fmt::format("<a href=\"{}\"><text x=\"{:.1f}\" y=\"{:.1f}\" class=\"bl\">{}</text></a>", escape(b.link),
                       label_w - 6, y + bar_h - 5, lab);
    double x = label_w, total = 0;
    for (std::size_t k = 0; k < b.values.size(); ++k) {
      const double w = std::max(0.0, b.values[k]) / vmax * pw;
      total += b.values[k];
      const std::string seg = k < c.segments.size() ? c.segments[k] : "";
      s += fmt::format("<rect class=\"data\" x=\"{:.1f}\" y=\"{:.1f}\" width=\"{:.1f}\" height=\"{:.1f}\" fill=\"{}\"><title>{}{}{:.4g}</title></rect>",
                       x, y, std::max(w, b.values[k] > 0 ? 1.0 : 0.0), bar_h, pal[(k < c.colours.size() ? c.colours[k] : k) % pal.size()],
                       escape(b.label), seg.empty() ? ": " : " " + escape(seg) + ": ", b.values[k]);
      x += w;
    }
    s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"bv\">{:.4g}</text>", x + 4, y + bar_h - 5, total);
    y += bar_h + gap;
  }
  s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"xl\">{}</text>", label_w + pw / 2, H - 8, escape(c.x_label));
  s += "</svg>";
  return s;
}

std::string heat_map(const HeatMap& h) {
  const double label_w = 170, top = 78, cw = std::max(46.0, std::min(90.0, 640.0 / std::max<std::size_t>(1, h.cols.size())));
  const double ch = 16;
  const double W = label_w + cw * h.cols.size() + 120, H = top + ch * h.rows.size() + 20;
  const auto& pal = palette();
  const std::string lo_c = h.diverging ? pal[0] : "#ffffff", hi_c = h.diverging ? pal[1] : pal[0];
  const auto colour = [&](double v) {
    const double f = (v - h.lo) / (h.hi - h.lo);
    if (!h.diverging) return hex_mix("#ffffff", pal[0], f);
    return f < 0.5 ? hex_mix(lo_c, "#ffffff", f * 2) : hex_mix("#ffffff", hi_c, (f - 0.5) * 2);
  };
  std::string s = fmt::format(
      "<svg class=\"plot\" xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {0:.0f} {1:.0f}\" width=\"{0:.0f}\" height=\"{1:.0f}\" "
      "role=\"img\" aria-label=\"{2}\"><title>{2}</title><text x=\"4\" y=\"16\" class=\"t\">{2}</text>",
      W, H, escape(h.title));
  for (std::size_t j = 0; j < h.cols.size(); ++j)
    s += fmt::format("<text transform=\"translate({:.1f} {:.1f}) rotate(-35)\" class=\"ct\">{}</text>",
                     label_w + (j + 0.5) * cw, top - 6, escape(h.cols[j].substr(0, 22)));
  for (std::size_t i = 0; i < h.rows.size(); ++i) {
    const double y = top + i * ch;
    s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"bl\">{}</text>", label_w - 6, y + ch - 4, escape(h.rows[i]));
    for (std::size_t j = 0; j < h.cols.size(); ++j) {
      const double v = i * h.cols.size() + j < h.values.size() ? h.values[i * h.cols.size() + j] : NAN;
      const double x = label_w + j * cw;
      if (!std::isfinite(v)) {
        s += fmt::format("<rect x=\"{:.1f}\" y=\"{:.1f}\" width=\"{:.1f}\" height=\"{:.1f}\" fill=\"#dddddd\"><title>{} / {}: no data</title></rect>",
                         x, y, cw - 1, ch - 1, escape(h.rows[i]), escape(h.cols[j]));
        continue;
      }
      const double f = (v - h.lo) / (h.hi - h.lo);
      const bool dark = h.diverging ? std::fabs(f - 0.5) > 0.35 : f > 0.6;
      s += fmt::format("<rect class=\"data\" x=\"{:.1f}\" y=\"{:.1f}\" width=\"{:.1f}\" height=\"{:.1f}\" fill=\"{}\"><title>{} / {}: {:.3g} {}</title></rect>",
                       x, y, cw - 1, ch - 1, colour(v), escape(h.rows[i]), escape(h.cols[j]), v, escape(h.unit));
      s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"cv\" fill=\"{}\">{:.2f}</text>", x + cw / 2, y + ch - 4,
                       dark ? "#ffffff" : "#000000", v);
    }
  }
  // colour scale
  const double sx = label_w + cw * h.cols.size() + 24;
  for (int k = 0; k < 10; ++k) {
    const double v = h.hi - (h.hi - h.lo) * (k + 0.5) / 10;
    s += fmt::format("<rect x=\"{:.1f}\" y=\"{:.1f}\" width=\"14\" height=\"{:.1f}\" fill=\"{}\"/>", sx, top + k * 12.0, 12.0, colour(v));
  }
  s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"lg\">{:.3g}</text>", sx + 18, top + 9, h.hi);
  s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"lg\">{:.3g}</text>", sx + 18, top + 120, h.lo);
  s += fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" class=\"lg\">{}</text>", sx, top - 8, escape(h.unit));
  s += "</svg>";
  return s;
}

}  // namespace cohort::svg
