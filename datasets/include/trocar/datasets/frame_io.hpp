#pragma once

#include <opencv2/core.hpp>

#include <filesystem>

/// Image and cloud files of stereo frames. Every read error is a trocar::ConfigError naming the
/// file; every write is atomic (temporary file, then rename).
namespace trocar::datasets {

/// Reads an 8-bit image as 3-channel BGR (grey and RGBA files are converted). Throws ConfigError
/// naming the file when it is missing, truncated or not an image.
cv::Mat ReadColourImage(const std::filesystem::path& path);

/// Writes the finite points of an organised cloud as a binary little-endian PLY: `points` is
/// CV_32FC3 (metres, NaN where unknown), `colour` CV_8UC3 BGR of the same size, and `labels`
/// (optional, CV_16UC1) adds a `label` property per vertex.
void WritePly(const std::filesystem::path& path, const cv::Mat& points, const cv::Mat& colour,
              const cv::Mat& labels = cv::Mat());

/// Writes an 8-bit (or 16-bit) image (PNG, TIFF, ...) atomically; throws trocar::Error on failure.
void WriteImage(const std::filesystem::path& path, const cv::Mat& image);

}  // namespace trocar::datasets
