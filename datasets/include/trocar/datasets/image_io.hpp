#pragma once

#include <filesystem>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include "trocar/datasets/all_or_nothing.hpp"  // WriteAllOrNothing, declared here before

namespace trocar::datasets {

/// A single-channel float image, row-major.
struct FloatImage {
  int rows = 0;
  int cols = 0;
  std::vector<float> data;
};

/// Writes a 32-bit float single-channel TIFF. Throws trocar::Error naming the path on failure.
void WriteFloatTiff(const std::filesystem::path& path, int rows, int cols, std::span<const float> data);

/// Reads a single-channel 32-bit float TIFF. Throws trocar::Error naming the path when it is
/// missing, unreadable or not a single-channel float image.
FloatImage ReadFloatTiff(const std::filesystem::path& path);

/// A colour preview (PNG, turbo colour map) of a float image: `near_value` maps to red, `far_value`
/// to blue; non-finite cells are black.
void WriteColourPng(const std::filesystem::path& path, int rows, int cols, std::span<const float> data,
                    float near_value, float far_value);

/// The colours WriteColourPng gives values from `near_value` to `far_value`, at `n` ≥ 2 evenly
/// spaced values, as CSS "rgb(r,g,b)" (a report's colour scale for that image).
std::vector<std::string> ColourScaleStops(int n);

}  // namespace trocar::datasets
