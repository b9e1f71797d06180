#pragma once

#include <array>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

namespace trocar::datasets {

/// One polyline (or point set) of a 2-D plot, in data units.
struct PlotSeries {
  std::vector<std::pair<double, double>> xy;
  std::array<unsigned char, 3> rgb = {0, 0, 0};
  int thickness_px = 2;
  bool markers = false;  ///< Circles at the points (control points).
  bool line = true;
};

/// A PNG line plot: equal scale on both axes (geometry is not distorted) unless `equal_scale` is
/// false (time series: each axis fills the plot), a light grid, axis labels and a title. Throws
/// trocar::Error naming the path when it cannot be written.
void WritePlotPng(const std::filesystem::path& path, const std::vector<PlotSeries>& series,
                  const std::string& title, const std::string& x_label, const std::string& y_label,
                  int width_px = 900, int height_px = 700, bool equal_scale = true);

}  // namespace trocar::datasets
