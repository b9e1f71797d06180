#include "trocar/datasets/image_io.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>

#include "trocar/common/assert.hpp"

namespace trocar::datasets {

void WriteFloatTiff(const std::filesystem::path& path, int rows, int cols,
                    std::span<const float> data) {
  TROCAR_THROW_UNLESS(rows > 0 && cols > 0 &&
                          data.size() == static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols),
                      "image of ", rows, "x", cols, " with ", data.size(), " values for ", path);
  const cv::Mat m(rows, cols, CV_32FC1, const_cast<float*>(data.data()));
  bool ok = false;
  try {
    ok = cv::imwrite(path.string(), m, {cv::IMWRITE_TIFF_COMPRESSION, 1});  // uncompressed
  } catch (const cv::Exception& e) {
    throw Error(path.string() + ": cannot write TIFF: " + e.what());
  }
  if (!ok) throw Error(path.string() + ": cannot write TIFF");
}

FloatImage ReadFloatTiff(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path)) throw Error(path.string() + ": no such file");
  cv::Mat m;
  try {
    m = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw Error(path.string() + ": cannot read image: " + e.what());
  }
  if (m.empty()) throw Error(path.string() + ": not a readable image");
  if (m.type() != CV_32FC1) {
    throw Error(path.string() + ": expected a single-channel 32-bit float image, got type " +
                std::to_string(m.type()));
  }
  FloatImage img{m.rows, m.cols, {}};
  img.data.assign(m.ptr<float>(0), m.ptr<float>(0) + m.total());
  return img;
}

void WriteColourPng(const std::filesystem::path& path, int rows, int cols,
                    std::span<const float> data, float near_value, float far_value) {
  TROCAR_THROW_UNLESS(data.size() == static_cast<std::size_t>(rows) * static_cast<std::size_t>(cols),
                      "image size mismatch for ", path);
  cv::Mat grey(rows, cols, CV_8UC1), mask(rows, cols, CV_8UC1);
  const float span = far_value - near_value;
  for (int i = 0; i < rows; ++i) {
    for (int j = 0; j < cols; ++j) {
      const float v = data[static_cast<std::size_t>(i * cols + j)];
      mask.at<std::uint8_t>(i, j) = std::isfinite(v) ? 255 : 0;
      const float x = span != 0.0f ? (v - near_value) / span : 0.0f;
      grey.at<std::uint8_t>(i, j) =
          static_cast<std::uint8_t>(255.0f * (1.0f - std::clamp(std::isfinite(x) ? x : 1.0f, 0.0f, 1.0f)));
    }
  }
  cv::Mat colour;
  cv::applyColorMap(grey, colour, cv::COLORMAP_TURBO);
  colour.setTo(cv::Scalar(0, 0, 0), mask == 0);
  if (!cv::imwrite(path.string(), colour)) throw Error(path.string() + ": cannot write PNG");
}

std::vector<std::string> ColourScaleStops(int n) {
  TROCAR_THROW_UNLESS(n >= 2, "a colour scale needs 2 stops or more, not ", n);
  cv::Mat grey(1, n, CV_8UC1), colour;
  for (int k = 0; k < n; ++k) {  // as WriteColourPng: near is grey 255, far grey 0
    grey.at<std::uint8_t>(0, k) = static_cast<std::uint8_t>(std::lround(255.0 * (1.0 - static_cast<double>(k) / (n - 1))));
  }
  cv::applyColorMap(grey, colour, cv::COLORMAP_TURBO);
  std::vector<std::string> stops;
  for (int k = 0; k < n; ++k) {
    const cv::Vec3b bgr = colour.at<cv::Vec3b>(0, k);
    stops.push_back("rgb(" + std::to_string(bgr[2]) + "," + std::to_string(bgr[1]) + "," + std::to_string(bgr[0]) + ")");
  }
  return stops;
}

}  // namespace trocar::datasets
