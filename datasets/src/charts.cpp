#include "trocar/datasets/charts.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

namespace trocar::datasets {

// Chart.js 3.9.1 (Debian's libjs-chart.js, /usr/share/javascript/chart.js/chart.min.js), embedded
// by CMake (datasets/CMakeLists.txt, chartjs_library.cpp.in).
extern const char* const kChartJsLibrary;

namespace {

// The renderer: Chart.js scatter charts with lines, FSM phases shaded behind the series, horizontal
// reference lines, drag-to-zoom on x, equal axis scale for geometry; marks the page for the
// browser test (charts.hpp).
constexpr const char* kRenderer = R"js(
(function () {
  'use strict';
  const root = document.documentElement;
  window.addEventListener('error', function (e) {
    root.setAttribute('data-js-error', String(e.message || e.type));
  }, true);
  function fmt(v) { return Math.abs(v) >= 1e4 || (v !== 0 && Math.abs(v) < 1e-3) ? v.toExponential(3) : String(+v.toPrecision(4)); }
  const phases = {
    id: 'trocarPhases',
    beforeDatasetsDraw(chart, args, opts) {
      const a = chart.chartArea, x = chart.scales.x, ctx = chart.ctx;
      ctx.save();
      for (const b of (opts.bands || [])) {
        const x0 = Math.max(a.left, x.getPixelForValue(b.x0)), x1 = Math.min(a.right, x.getPixelForValue(b.x1));
        if (!(x1 > x0)) continue;
        ctx.fillStyle = b.colour;
        ctx.fillRect(x0, a.top, x1 - x0, a.bottom - a.top);
        if (x1 - x0 > 34) {
          ctx.fillStyle = '#444';
          ctx.font = '10px sans-serif';
          ctx.fillText(b.label, x0 + 3, a.top + 11);
        }
      }
      ctx.restore();
    }
  };
  const hlines = {
    id: 'trocarLines',
    afterDatasetsDraw(chart, args, opts) {
      const a = chart.chartArea, y = chart.scales.y, ctx = chart.ctx;
      ctx.save();
      for (const l of (opts.lines || [])) {
        const py = y.getPixelForValue(l.y);
        if (!(py >= a.top && py <= a.bottom)) continue;
        ctx.strokeStyle = l.colour;
        ctx.setLineDash([5, 4]);
        ctx.lineWidth = 1.5;
        ctx.beginPath();
        ctx.moveTo(a.left, py);
        ctx.lineTo(a.right, py);
        ctx.stroke();
        ctx.fillStyle = l.colour;
        ctx.font = '10px sans-serif';
        ctx.textAlign = 'right';
        ctx.fillText(l.label, a.right - 4, py - 3);
      }
      ctx.restore();
    }
  };
  const background = {
    id: 'trocarImage',
    beforeDatasetsDraw(chart, args, opts) {
      if (!opts.img || !opts.img.complete || !opts.img.naturalWidth) return;
      const x = chart.scales.x, y = chart.scales.y, im = opts.image;
      const left = x.getPixelForValue(im.x0), right = x.getPixelForValue(im.x1);
      const top = y.getPixelForValue(im.y_top), bottom = y.getPixelForValue(im.y_bottom);
      chart.ctx.save();
      chart.ctx.imageSmoothingEnabled = false;
      chart.ctx.drawImage(opts.img, left, top, right - left, bottom - top);
      chart.ctx.restore();
    }
  };
  function equalise(chart) {  // one data unit as long on both axes: widen the narrower range
    const a = chart.chartArea, xs = chart.scales.x, ys = chart.scales.y;
    const w = a.right - a.left, h = a.bottom - a.top;
    let x0 = xs.min, x1 = xs.max, y0 = ys.min, y1 = ys.max;
    const per = Math.max((x1 - x0) / w, (y1 - y0) / h);
    const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
    chart.options.scales.x.min = cx - per * w / 2;
    chart.options.scales.x.max = cx + per * w / 2;
    chart.options.scales.y.min = cy - per * h / 2;
    chart.options.scales.y.max = cy + per * h / 2;
    chart.update('none');
  }
  function zoomable(chart, canvas) {
    let from = null;
    canvas.addEventListener('mousedown', function (e) { from = e.offsetX; });
    canvas.addEventListener('mouseup', function (e) {
      if (from === null) return;
      const a = Math.min(from, e.offsetX), b = Math.max(from, e.offsetX);
      from = null;
      if (b - a < 5) return;
      chart.options.scales.x.min = chart.scales.x.getValueForPixel(a);
      chart.options.scales.x.max = chart.scales.x.getValueForPixel(b);
      chart.update('none');
    });
    canvas.addEventListener('dblclick', function () {
      delete chart.options.scales.x.min;
      delete chart.options.scales.x.max;
      chart.update('none');
      if (chart.$trocarEqual) equalise(chart);
    });
  }
  function draw() {
    const data = window.TROCAR_REPORT;
    if (!data || !Array.isArray(data.charts)) {
      throw new Error('no chart data: the data file beside this page (report_data.js) is missing or broken');
    }
    if (typeof Chart !== 'function') throw new Error('Chart.js did not load');
    const empty = [];
    let drawn = 0;
    for (const c of data.charts) {
      const canvas = document.getElementById('chart-' + c.id);
      if (!canvas) continue;
      if (c.series.every(function (s) { return s.xy.length === 0; })) empty.push(c.id);
      const datasets = c.series.map(function (s) {
        return {
          label: s.label, data: s.xy.map(function (p) { return {x: p[0], y: p[1]}; }), showLine: s.line,
          pointRadius: s.points ? 4 : 0, pointHitRadius: 6, borderColor: s.colour, backgroundColor: s.colour,
          borderWidth: s.width, borderDash: s.dashed ? [6, 4] : [], fill: false, tension: 0
        };
      });
      const im = c.image && c.image[0];
      let img = null;
      if (im) {
        img = new Image();
        img.src = im.src;
      }
      const chart = new Chart(canvas, {
        type: 'scatter', data: {datasets: datasets}, plugins: [background, phases, hlines],
        options: {
          animation: false, responsive: true, maintainAspectRatio: false, parsing: false,
          interaction: {mode: 'nearest', intersect: false},
          plugins: {
            title: {display: true, text: c.title}, legend: {display: true},
            trocarPhases: {bands: c.bands}, trocarLines: {lines: c.lines}, trocarImage: {img: img, image: im},
            tooltip: {callbacks: {label: function (ctx) {
              return ctx.dataset.label + ': ' + fmt(ctx.parsed.x) + ', ' + fmt(ctx.parsed.y);
            }}}
          },
          scales: {
            x: {type: 'linear', title: {display: true, text: c.x_label}},
            // The reference lines (goals, the safety margin) inside the y range.
            y: {type: 'linear', title: {display: true, text: c.y_label},
                suggestedMin: c.lines.length ? Math.min.apply(null, c.lines.map(function (l) { return l.y; })) : undefined,
                suggestedMax: c.lines.length ? Math.max.apply(null, c.lines.map(function (l) { return l.y; })) : undefined}
          }
        }
      });
      if (im) {  // the axes span the image; its first row at the top
        const sx = chart.options.scales.x, sy = chart.options.scales.y;
        sx.min = Math.min(im.x0, im.x1); sx.max = Math.max(im.x0, im.x1);
        sy.min = Math.min(im.y_top, im.y_bottom); sy.max = Math.max(im.y_top, im.y_bottom);
        sy.reverse = im.y_top < im.y_bottom;
        chart.update('none');
        img.onload = function () { chart.update('none'); };
      }
      if (c.equal_scale) {
        chart.$trocarEqual = true;
        equalise(chart);
      }
      zoomable(chart, canvas);
      ++drawn;
    }
    root.setAttribute('data-charts-drawn', String(drawn));
    root.setAttribute('data-charts-empty', empty.join(' '));
    // ?from=ID shows the page from that element on (scripts/report-screenshots: a headless
    // browser's screenshot starts at the top of the page).
    const from = new URLSearchParams(location.search).get('from');
    const target = from && document.getElementById(from);
    if (target) {
      for (let e = document.body.firstElementChild; e && e !== target; e = e.nextElementSibling) e.style.display = 'none';
    }
  }
  document.addEventListener('DOMContentLoaded', draw);
})();
)js";

// A finite point of a series, every k-th beyond the chart's budget (the last point kept).
nlohmann::json Points(const ChartSeries& s, std::size_t max_points) {
  nlohmann::json xy = nlohmann::json::array();
  const std::size_t n = s.xy.size();
  const std::size_t step = max_points == 0 || n <= max_points ? 1 : (n + max_points - 1) / max_points;
  for (std::size_t i = 0; i < n; i += step) {
    const auto& [x, y] = s.xy[i];
    if (std::isfinite(x) && std::isfinite(y)) xy.push_back({x, y});
  }
  if (n > 0 && (n - 1) % step != 0 && std::isfinite(s.xy.back().first) && std::isfinite(s.xy.back().second)) {
    xy.push_back({s.xy.back().first, s.xy.back().second});
  }
  return xy;
}

}  // namespace

std::string HtmlEscape(const std::string& text) {
  std::string o;
  for (char c : text) {
    if (c == '<') o += "&lt;";
    else if (c == '>') o += "&gt;";
    else if (c == '&') o += "&amp;";
    else if (c == '"') o += "&quot;";
    else o += c;
  }
  return o;
}

std::string ChartScripts(const std::string& data_file) {
  return "<script src=\"" + HtmlEscape(data_file) + "\"></script>\n<script>\n" + kChartJsLibrary + "\n</script>\n<script>" +
         kRenderer + "</script>\n";
}

std::string ChartPageHead(const std::string& title, const std::string& style, const std::string& data_file) {
  return "<!doctype html><html><head><meta charset=\"utf-8\"><title>" + HtmlEscape(title) + "</title>\n" + style +
         ChartScripts(data_file) + "</head><body>\n";
}

std::string ChartElement(const Chart& chart) {
  const char* height = chart.equal_scale ? "520px" : (chart.image.empty() ? "300px" : "380px");
  std::string html = "<div class=\"chart\" style=\"position:relative;height:" + std::string(height) + "\"><canvas id=\"chart-" +
                     HtmlEscape(chart.id) + "\"></canvas></div>\n";
  for (const ChartColourScale& cs : chart.colour_scale) {  // a bar with its ends and middle labelled
    std::string gradient;
    for (const std::string& stop : cs.stops) gradient += (gradient.empty() ? "" : ",") + stop;
    char mid[32], lo[32], hi[32];
    std::snprintf(lo, sizeof lo, "%g", cs.min);
    std::snprintf(mid, sizeof mid, "%g", 0.5 * (cs.min + cs.max));
    std::snprintf(hi, sizeof hi, "%g", cs.max);
    html += "<div class=\"colour-scale\" style=\"margin:2px 60px 12px 60px;font-size:12px\"><div style=\"height:14px;"
            "background:linear-gradient(to right," + gradient + ")\"></div><div style=\"display:flex;"
            "justify-content:space-between\"><span>" + lo + "</span><span>" + HtmlEscape(cs.label) + ": " + mid +
            "</span><span>" + hi + "</span></div></div>\n";
  }
  return html;
}

std::string ChartDataScript(const std::vector<Chart>& charts) {
  using nlohmann::json;
  json all = json::array();
  for (const Chart& c : charts) {
    json series = json::array(), bands = json::array(), lines = json::array();
    for (const ChartSeries& s : c.series) {
      series.push_back({{"label", s.label}, {"xy", Points(s, c.max_points)}, {"colour", s.colour}, {"line", s.line},
                        {"points", s.points}, {"dashed", s.dashed}, {"width", s.width_px}});
    }
    for (const ChartBand& b : c.bands) {
      if (std::isfinite(b.x0) && std::isfinite(b.x1)) bands.push_back({{"x0", b.x0}, {"x1", b.x1}, {"label", b.label}, {"colour", b.colour}});
    }
    for (const ChartLine& l : c.lines) {
      if (std::isfinite(l.y)) lines.push_back({{"y", l.y}, {"label", l.label}, {"colour", l.colour}});
    }
    json image = json::array();
    for (const ChartImage& im : c.image) {
      image.push_back({{"src", im.src}, {"x0", im.x0}, {"x1", im.x1}, {"y_top", im.y_top}, {"y_bottom", im.y_bottom}});
    }
    all.push_back({{"id", c.id}, {"title", c.title}, {"x_label", c.x_label}, {"y_label", c.y_label}, {"series", series},
                   {"bands", bands}, {"lines", lines}, {"equal_scale", c.equal_scale}, {"image", image}});
  }
  std::string text = json{{"charts", all}}.dump(-1, ' ', false, json::error_handler_t::replace);
  // "</" could end the script element early were the data ever inlined.
  for (std::size_t at = text.find("</"); at != std::string::npos; at = text.find("</", at + 3)) text.replace(at, 2, "<\\/");
  return "window.TROCAR_REPORT = " + text + ";\n";
}

std::string PhaseColour(const std::string& state) {
  // Light fills so the series stay readable; safety states in warm colours.
  static const std::array<std::pair<const char*, const char*>, 9> kColours = {{
      {"Idle", "rgba(200,200,200,0.25)"}, {"Appro", "rgba(120,170,255,0.18)"}, {"Push", "rgba(255,170,80,0.22)"},
      {"Hold", "rgba(255,220,90,0.25)"},  {"Release", "rgba(170,230,140,0.25)"}, {"Depart", "rgba(150,120,230,0.18)"},
      {"Z-emergency", "rgba(255,80,80,0.25)"}, {"No-solution", "rgba(255,120,160,0.25)"}, {"Done", "rgba(200,200,200,0.25)"},
  }};
  for (const auto& [name, colour] : kColours) {
    if (state == name) return colour;
  }
  return "rgba(180,180,180,0.2)";
}

std::string FormatQuantity(double v, Quantity q) {
  if (!std::isfinite(v)) return "–";
  if (q == Quantity::kCount) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.0f", v);
    return buf;
  }
  struct Unit {
    const char* name;
    double scale;
  };
  std::vector<Unit> ladder;  // smallest first
  switch (q) {
    case Quantity::kLength: ladder = {{"µm", 1e-6}, {"mm", 1e-3}, {"m", 1.0}}; break;
    case Quantity::kDuration: ladder = {{"µs", 1e-6}, {"ms", 1e-3}, {"s", 1.0}}; break;
    case Quantity::kSpeed: ladder = {{"mm/s", 1e-3}, {"m/s", 1.0}}; break;
    case Quantity::kAcceleration: ladder = {{"mm/s²", 1e-3}, {"m/s²", 1.0}}; break;
    case Quantity::kJerk: ladder = {{"mm/s³", 1e-3}, {"m/s³", 1.0}}; break;
    case Quantity::kRate: ladder = {{"/s", 1.0}}; break;
    case Quantity::kRatio:
    case Quantity::kCount: ladder = {{"", 1.0}}; break;
  }
  const auto with_unit = [](const std::string& number, const std::string& unit) {
    return unit.empty() ? number : unit[0] == '/' ? number + unit : number + " " + unit;
  };
  if (v == 0.0) return with_unit("0", ladder.back().name);
  // Rounded to three significant digits first, then the largest unit in which that is at least 1
  // (the smallest for tiny values): 0.9997 m is "1.00 m", not "1000 mm".
  const double p = std::pow(10.0, std::floor(std::log10(std::abs(v))) - 2.0);
  const double rounded = std::round(v / p) * p;
  std::size_t u = 0;
  while (u + 1 < ladder.size() && std::abs(rounded) >= ladder[u + 1].scale * (1.0 - 1e-12)) ++u;
  const double x = rounded / ladder[u].scale;
  const int decimals = std::max(0, 2 - static_cast<int>(std::floor(std::log10(std::abs(x)) + 1e-9)));
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, x);
  return with_unit(buf, ladder[u].name);
}

}  // namespace trocar::datasets
