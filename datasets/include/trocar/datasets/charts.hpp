#pragma once

#include <cstddef>
#include <string>
#include <utility>
#include <vector>

/// Interactive charts for the HTML reports (run record, bench, dtr), drawn by Chart.js (Debian's
/// libjs-chart.js 3.9, inlined into the page at build time): hover values, legends that toggle a
/// series, drag across a chart to zoom its x axis (double-click resets). A page holds the library
/// and the renderer; the data is a sibling script (`report_data.js`: `window.TROCAR_REPORT =
/// {"charts": [...]}`), so the CSVs and the charts can be regenerated apart. The renderer marks
/// the page for the browser test: `<body data-charts-drawn="N">`, `data-charts-empty="ids"` for a
/// chart without a point, `data-js-error="..."` for any script error (a missing data file is one).
/// Also numbers for people: `FormatQuantity`.
namespace trocar::datasets {

/// One series of a chart, in data units.
struct ChartSeries {
  std::string label;
  std::vector<std::pair<double, double>> xy;
  std::string colour = "#1f77b4";  ///< CSS colour.
  bool line = true;                ///< Joined in order.
  bool points = false;             ///< Markers at the points (control points, goals).
  bool dashed = false;
  double width_px = 2.0;
};

/// A shaded interval of the x axis (an FSM phase), drawn behind the series.
struct ChartBand {
  double x0 = 0.0, x1 = 0.0;
  std::string label, colour;
};

/// A horizontal reference line across the chart (a safety margin, a goal coordinate).
struct ChartLine {
  double y = 0.0;
  std::string label, colour;
};

/// An image drawn in the chart area, spanning [x0, x1] × [y_top, y_bottom] in data units (its
/// first row at y_top): a depth map with its axes. The axes keep to the image's span.
struct ChartImage {
  std::string src;  ///< URL relative to the page.
  double x0 = 0.0, x1 = 1.0, y_top = 0.0, y_bottom = 1.0;
};

/// A colour scale shown under the chart: `stops` (CSS colours, evenly spaced) from `min` to `max`.
struct ChartColourScale {
  std::string label;
  double min = 0.0, max = 1.0;
  std::vector<std::string> stops;
};

struct Chart {
  std::string id;  ///< Unique in its page; [A-Za-z0-9_-].
  std::string title, x_label, y_label;
  std::vector<ChartSeries> series;
  std::vector<ChartBand> bands;
  std::vector<ChartLine> lines;
  bool equal_scale = false;       ///< Geometry: a unit is as long on both axes.
  std::size_t max_points = 2000;  ///< Per series: every k-th point beyond this (the last kept).
  std::vector<ChartImage> image;  ///< At most one: drawn behind the series.
  std::vector<ChartColourScale> colour_scale;  ///< At most one.
};

/// `<script>` elements for a page's <head>: the data file (`data_file`, relative to the page),
/// Chart.js and the renderer.
std::string ChartScripts(const std::string& data_file = "report_data.js");

/// A report page's opening up to and including <body>: charset, `title` (escaped), `style` (a
/// <style> element or empty) and ChartScripts(data_file).
std::string ChartPageHead(const std::string& title, const std::string& style = "",
                          const std::string& data_file = "report_data.js");

/// The element a chart is drawn in (a canvas in a sized box), for the page's body.
std::string ChartElement(const Chart& chart);

/// The data file's text: `window.TROCAR_REPORT = {"charts": [...]};` (non-finite values dropped).
std::string ChartDataScript(const std::vector<Chart>& charts);

/// The colour of a task state's band (the same in every report).
std::string PhaseColour(const std::string& state);

enum class Quantity { kLength, kDuration, kSpeed, kAcceleration, kJerk, kRatio, kRate, kCount };

/// A value for a table: three significant digits in the unit that suits it (lengths in µm, mm or
/// m; durations in µs, ms or s; speeds in mm/s or m/s, ...): 0.00572155831 m → "5.72 mm",
/// 26550.752e-6 s → "26.6 ms"; a rate (events per second) as "0.340/s", a ratio and a count bare.
/// Non-finite → "–". The machine-readable precision stays in metrics.json and the CSVs.
std::string FormatQuantity(double value_si, Quantity q);

/// `text` with <, >, & and " escaped for HTML.
std::string HtmlEscape(const std::string& text);

}  // namespace trocar::datasets
