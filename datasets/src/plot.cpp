#include "trocar/datasets/plot.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "trocar/common/status.hpp"

namespace trocar::datasets {

void WritePlotPng(const std::filesystem::path& path, const std::vector<PlotSeries>& series,
                  const std::string& title, const std::string& x_label, const std::string& y_label,
                  int width, int height, bool equal_scale) {
  double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
  for (const auto& s : series) {
    for (const auto& [x, y] : s.xy) {
      x0 = std::min(x0, x), x1 = std::max(x1, x), y0 = std::min(y0, y), y1 = std::max(y1, y);
    }
  }
  if (!(x1 >= x0)) x0 = 0, x1 = 1, y0 = 0, y1 = 1;
  const int margin = 70;
  double span_x = std::max(x1 - x0, 1e-9) * 1.1, span_y = std::max(y1 - y0, 1e-9) * 1.1;
  if (equal_scale) span_x = span_y = std::max(span_x, span_y);
  const double cx = 0.5 * (x0 + x1), cy = 0.5 * (y0 + y1);
  double scale_x = (width - 2 * margin) / span_x, scale_y = (height - 2 * margin) / span_y;
  if (equal_scale) scale_x = scale_y = std::min(scale_x, scale_y);
  const auto px = [&](double x, double y) {
    return cv::Point(static_cast<int>(std::lround(width / 2.0 + (x - cx) * scale_x)),
                     static_cast<int>(std::lround(height / 2.0 - (y - cy) * scale_y)));
  };
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  // Grid every "nice" step.
  const auto nice_step = [](double span) {
    const double raw = span / 8.0;
    const double mag = std::pow(10.0, std::floor(std::log10(raw)));
    return raw / mag < 2 ? 2 * mag : (raw / mag < 5 ? 5 * mag : 10 * mag);
  };
  const double step_x = nice_step(span_x), step_y = nice_step(span_y);
  for (double g = std::floor((cx - span_x) / step_x) * step_x; g <= cx + span_x; g += step_x) {
    cv::line(img, px(g, cy - span_y), px(g, cy + span_y), cv::Scalar(230, 230, 230), 1);
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.3g", std::abs(g) < 1e-9 * step_x ? 0.0 : g);
    const cv::Point p = px(g, cy);
    if (p.x > margin && p.x < width - margin) {
      cv::putText(img, buf, cv::Point(p.x - 15, height - margin / 2), cv::FONT_HERSHEY_SIMPLEX, 0.4,
                  cv::Scalar(90, 90, 90), 1);
    }
  }
  for (double g = std::floor((cy - span_y) / step_y) * step_y; g <= cy + span_y; g += step_y) {
    cv::line(img, px(cx - span_x, g), px(cx + span_x, g), cv::Scalar(230, 230, 230), 1);
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.3g", std::abs(g) < 1e-9 * step_y ? 0.0 : g);
    const cv::Point p = px(cx, g);
    if (p.y > margin && p.y < height - margin) {
      cv::putText(img, buf, cv::Point(5, p.y + 4), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(90, 90, 90), 1);
    }
  }
  for (const auto& s : series) {
    const cv::Scalar colour(s.rgb[2], s.rgb[1], s.rgb[0]);
    for (std::size_t i = 0; i < s.xy.size(); ++i) {
      const cv::Point p = px(s.xy[i].first, s.xy[i].second);
      if (s.line && i > 0) {
        cv::line(img, px(s.xy[i - 1].first, s.xy[i - 1].second), p, colour, s.thickness_px, cv::LINE_AA);
      }
      if (s.markers) cv::circle(img, p, 4, colour, -1, cv::LINE_AA);
    }
  }
  cv::putText(img, title, cv::Point(margin, 30), cv::FONT_HERSHEY_SIMPLEX, 0.7, cv::Scalar(0, 0, 0), 1,
              cv::LINE_AA);
  cv::putText(img, x_label, cv::Point(width / 2 - 40, height - 10), cv::FONT_HERSHEY_SIMPLEX, 0.5,
              cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::putText(img, y_label, cv::Point(5, margin - 20), cv::FONT_HERSHEY_SIMPLEX, 0.5,
              cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  bool ok = false;
  try {
    ok = cv::imwrite(path.string(), img);
  } catch (const cv::Exception& e) {
    throw Error(path.string() + ": cannot write PNG: " + e.what());
  }
  if (!ok) throw Error(path.string() + ": cannot write PNG");
}

}  // namespace trocar::datasets
