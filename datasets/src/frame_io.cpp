#include "trocar/datasets/frame_io.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <sstream>
#include <vector>

#include "trocar/common/status.hpp"
#include "trocar/datasets/image_io.hpp"

namespace trocar::datasets {

cv::Mat ReadColourImage(const std::filesystem::path& path) {
  if (!std::filesystem::is_regular_file(path)) throw ConfigError(path.string() + ": image not found");
  cv::Mat raw;
  try {
    raw = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw ConfigError(path.string() + ": unreadable image: " + e.err);
  }
  if (raw.empty()) throw ConfigError(path.string() + ": unreadable or truncated image");
  if (raw.depth() != CV_8U) {
    if (raw.depth() != CV_16U) throw ConfigError(path.string() + ": expected an 8- or 16-bit image");
    raw.convertTo(raw, CV_8U, 1.0 / 257.0);
  }
  cv::Mat bgr;
  switch (raw.channels()) {
    case 1: cv::cvtColor(raw, bgr, cv::COLOR_GRAY2BGR); break;
    case 3: bgr = raw; break;
    case 4: cv::cvtColor(raw, bgr, cv::COLOR_BGRA2BGR); break;
    default: throw ConfigError(path.string() + ": unsupported channel count " + std::to_string(raw.channels()));
  }
  return bgr;
}

void WritePly(const std::filesystem::path& path, const cv::Mat& points, const cv::Mat& colour,
              const cv::Mat& labels) {
  if (points.type() != CV_32FC3 || colour.type() != CV_8UC3 || points.size() != colour.size() ||
      (!labels.empty() && (labels.type() != CV_16UC1 || labels.size() != points.size())))
    throw Error(path.string() + ": WritePly: points, colour and labels must be CV_32FC3, CV_8UC3, CV_16UC1 of one size");
  const bool with_labels = !labels.empty();
  std::vector<char> body;
  std::size_t n = 0;
  const std::size_t stride = 3 * sizeof(float) + 3 + (with_labels ? sizeof(std::uint16_t) : 0);
  body.reserve(static_cast<std::size_t>(points.total()) * stride);
  for (int r = 0; r < points.rows; ++r) {
    const auto* p = points.ptr<cv::Vec3f>(r);
    const auto* c = colour.ptr<cv::Vec3b>(r);
    for (int col = 0; col < points.cols; ++col) {
      if (!std::isfinite(p[col][0]) || !std::isfinite(p[col][1]) || !std::isfinite(p[col][2])) continue;
      char rec[3 * sizeof(float) + 3 + sizeof(std::uint16_t)];
      std::memcpy(rec, &p[col][0], 3 * sizeof(float));
      rec[12] = static_cast<char>(c[col][2]);  // BGR -> red, green, blue
      rec[13] = static_cast<char>(c[col][1]);
      rec[14] = static_cast<char>(c[col][0]);
      if (with_labels) {
        const std::uint16_t l = labels.at<std::uint16_t>(r, col);
        std::memcpy(rec + 15, &l, sizeof(l));
      }
      body.insert(body.end(), rec, rec + stride);
      ++n;
    }
  }
  std::ostringstream header;
  header << "ply\nformat binary_little_endian 1.0\ncomment trocar organised cloud, frame C, metres\n"
         << "obj_info width " << points.cols << " height " << points.rows << "\n"
         << "element vertex " << n << "\nproperty float x\nproperty float y\nproperty float z\n"
         << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
         << (with_labels ? "property ushort label\n" : "") << "end_header\n";
  std::string bytes = header.str();
  bytes.append(body.data(), body.size());
  WriteAllOrNothing({{path, TextFile(std::move(bytes))}});
}

void WriteImage(const std::filesystem::path& path, const cv::Mat& image) {
  WriteAllOrNothing({{path, [&](const std::filesystem::path& tmp) {
    bool ok = false;
    try {
      ok = cv::imwrite(tmp.string(), image);
    } catch (const cv::Exception& e) {
      throw Error(path.string() + ": cannot write: " + e.err);
    }
    if (!ok) throw Error(path.string() + ": cannot write");
  }}});
}

}  // namespace trocar::datasets
