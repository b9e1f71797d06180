#include "trocar/datasets/calibration_io.hpp"

#include <nlohmann/json.hpp>

#include <opencv2/core.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <iterator>
#include <string>
#include <sstream>
#include <utility>
#include <vector>

#include "trocar/common/assert.hpp"
#include "trocar/common/status.hpp"
#include "trocar/datasets/image_io.hpp"
#include "trocar/datasets/key_reader.hpp"

namespace trocar::datasets {
namespace {

std::string Shape(const cv::Mat& m) {
  return std::to_string(m.rows) + "x" + std::to_string(m.cols);
}

[[noreturn]] void Fail(const std::filesystem::path& path, const std::string& key, const std::string& what) {
  throw ConfigError(path.string() + ": " + key + ": " + what);
}

/// The matrix under the first present key of `keys`, as CV_64F; names the key when it is absent
/// or not a matrix.
cv::Mat ReadMatrix(const cv::FileStorage& fs, const std::filesystem::path& path,
                   std::initializer_list<const char*> keys, std::string* used_key) {
  for (const char* key : keys) {
    cv::FileNode node = fs[key];
    if (node.empty()) continue;
    *used_key = key;
    // The declared shape first: OpenCV allocates rows x cols before it reads the data, and a file
    // of a few bytes can declare gigabytes. Every calibration matrix has at most 14 entries a row.
    if (node.isMap()) {
      const cv::FileNode rows = node["rows"], cols = node["cols"];
      const auto small = [](const cv::FileNode& n) { return n.isInt() && static_cast<int>(n) >= 0 && static_cast<int>(n) <= 16; };
      if (!rows.empty() && !small(rows)) Fail(path, key, "rows: expected an integer in [0, 16]");
      if (!cols.empty() && !small(cols)) Fail(path, key, "cols: expected an integer in [0, 16]");
    }
    cv::Mat m;
    try {
      node >> m;
    } catch (const cv::Exception&) {
      Fail(path, key, "expected an opencv-matrix");
    }
    if (m.empty()) Fail(path, key, "expected an opencv-matrix, got an empty or non-matrix value");
    if (m.channels() != 1) Fail(path, key, "expected a single-channel matrix");
    cv::Mat d;
    m.convertTo(d, CV_64F);
    for (int r = 0; r < d.rows; ++r)
      for (int c = 0; c < d.cols; ++c)
        if (!std::isfinite(d.at<double>(r, c))) Fail(path, key, "non-finite entry");
    return d;
  }
  std::string names;
  for (const char* key : keys) names += (names.empty() ? "" : " or ") + std::string(key);
  Fail(path, names, "missing");
}

Mat3 ToMat3(const cv::Mat& m) {
  Mat3 out;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out(r, c) = m.at<double>(r, c);
  return out;
}

CameraIntrinsics ReadCamera(const cv::FileStorage& fs, const std::filesystem::path& path,
                            const char* k_key, const char* m_key, const char* d_key) {
  std::string key;
  const cv::Mat K = ReadMatrix(fs, path, {k_key, m_key}, &key);
  if (K.rows != 3 || K.cols != 3) Fail(path, key, "expected a 3x3 camera matrix, got " + Shape(K));
  CameraIntrinsics cam;
  cam.K = ToMat3(K);
  const bool upper = cam.K(1, 0) == 0.0 && cam.K(2, 0) == 0.0 && cam.K(2, 1) == 0.0 && cam.K(2, 2) == 1.0;
  if (!upper || !(cam.K(0, 0) > 0.0) || !(cam.K(1, 1) > 0.0) || !cam.K.allFinite())
    Fail(path, key, "not a camera matrix (expected [fx s cx; 0 fy cy; 0 0 1] with fx, fy > 0)");
  if (cam.K(0, 0) > 1e5 || cam.K(1, 1) > 1e5)
    Fail(path, key, "focal length " + std::to_string(std::max(cam.K(0, 0), cam.K(1, 1))) + " px beyond 10^5 px");
  const cv::Mat D = ReadMatrix(fs, path, {d_key}, &key);
  const int n = D.rows * D.cols;
  if (std::min(D.rows, D.cols) != 1 || (n != 4 && n != 5 && n != 8 && n != 12 && n != 14))
    Fail(path, key, "expected a 1xN or Nx1 distortion vector with N in {4, 5, 8, 12, 14}, got " + Shape(D));
  cam.distortion.assign(D.begin<double>(), D.end<double>());
  // OpenCV's models stay within a few units for real lenses (the rational model's k4–k6 reach
  // tens); 10^3 bounds them far above that, below where remapping diverges.
  for (std::size_t i = 0; i < cam.distortion.size(); ++i) {
    if (!(std::abs(cam.distortion[i]) <= 1e3))
      Fail(path, d_key, "coefficient " + std::to_string(i) + " = " + std::to_string(cam.distortion[i]) + " is outside [-1000, 1000]");
  }
  return cam;
}

StereoCalibration ParseCalibration(const cv::FileStorage& fs, const std::filesystem::path& path) {
  StereoCalibration calib;
  calib.left = ReadCamera(fs, path, "K1", "M1", "D1");
  calib.right = ReadCamera(fs, path, "K2", "M2", "D2");

  std::string key;
  const cv::Mat R = ReadMatrix(fs, path, {"R"}, &key);
  if (R.rows != 3 || R.cols != 3) Fail(path, "R", "expected a 3x3 rotation, got " + Shape(R));
  calib.R_right_left = ToMat3(R);
  const double orth = (calib.R_right_left.transpose() * calib.R_right_left - Mat3::Identity()).norm();
  if (orth > 1e-3 || calib.R_right_left.determinant() < 0.0)
    Fail(path, "R", "not a rotation matrix (|R^T R - I| = " + std::to_string(orth) + ")");
  const cv::Mat T = ReadMatrix(fs, path, {"T"}, &key);
  if (T.rows * T.cols != 3 || std::min(T.rows, T.cols) != 1)
    Fail(path, "T", "expected a 3x1 or 1x3 translation, got " + Shape(T));

  double to_m = 1e-3;
  if (cv::FileNode unit = fs["length_unit"]; !unit.empty()) {
    if (!unit.isString()) Fail(path, "length_unit", "expected the string \"mm\" or \"m\"");
    const std::string u = unit.string();
    if (u == "m") to_m = 1.0;
    else if (u != "mm") Fail(path, "length_unit", "expected \"mm\" or \"m\", got \"" + u + "\"");
  }
  calib.t_right_left_m = Vec3(T.at<double>(0), T.at<double>(1), T.at<double>(2)) * to_m;
  const double b = calib.baseline_m();
  if (!(b >= 1e-4 && b <= 1.0))
    Fail(path, "T", "baseline " + std::to_string(b) + " m is outside [0.1 mm, 1 m] (wrong length_unit?)");

  if (cv::FileNode w = fs["image_width"], h = fs["image_height"]; !w.empty() || !h.empty()) {
    if (!w.isInt() || !h.isInt()) Fail(path, "image_width/image_height", "expected two integers");
    calib.width = static_cast<int>(w);
    calib.height = static_cast<int>(h);
  } else if (!fs["image_size"].empty()) {
    std::string used;
    const cv::Mat s = ReadMatrix(fs, path, {"image_size"}, &used);
    if (s.rows * s.cols != 2) Fail(path, "image_size", "expected [rows, cols], got " + Shape(s));
    calib.height = static_cast<int>(std::lround(s.at<double>(0)));
    calib.width = static_cast<int>(std::lround(s.at<double>(1)));
  }
  if (calib.width < 0 || calib.height < 0 || (calib.width == 0) != (calib.height == 0))
    Fail(path, "image size", "invalid image size " + std::to_string(calib.width) + "x" + std::to_string(calib.height));
  if (calib.width > 65536 || calib.height > 65536)
    Fail(path, "image size", "image size " + std::to_string(calib.width) + "x" + std::to_string(calib.height) + " beyond 65536 px");
  // The principal point lies in the image (a real lens's within a few per cent of its centre).
  for (const auto& [cam, name] : {std::pair{&calib.left, "K1"}, std::pair{&calib.right, "K2"}}) {
    if (calib.width > 0 && !(cam->K(0, 2) >= 0.0 && cam->K(0, 2) <= calib.width && cam->K(1, 2) >= 0.0 &&
                             cam->K(1, 2) <= calib.height)) {
      Fail(path, name, "principal point (" + std::to_string(cam->K(0, 2)) + ", " + std::to_string(cam->K(1, 2)) +
                           ") outside the " + std::to_string(calib.width) + "x" + std::to_string(calib.height) + " image");
    }
  }
  return calib;
}

// JSON and YAML calibrations reach OpenCV only as canonical JSON: OpenCV's own YAML parser loops
// for ever on some malformed documents (found by fuzzing: "%YAML:1.0\n---\n!x\n s: 5\nab\n-"
// never returns), so the text is parsed by trocar's strict reader (key_reader.hpp: yaml-cpp or
// nlohmann, nesting bounded, repeated keys refused), checked to be a map of keys as every
// FileStorage is, its numbers finite, and written back out as JSON, which OpenCV then reads from
// memory. A map of exactly rows, cols, dt and data is a matrix (YAML's !!opencv-matrix tag; JSON's
// "type_id": "opencv-matrix").
void Canonical(nlohmann::json* j, const std::string& file, const std::string& key) {
  if (j->is_number_float() && !std::isfinite(j->get<double>())) {
    throw ConfigError(file + ": " + key + ": " + ::trocar::internal::ValueText(j->get<double>()) + ": a calibration value must be finite");
  }
  if (j->is_array()) {
    for (std::size_t i = 0; i < j->size(); ++i) Canonical(&(*j)[i], file, key + "[" + std::to_string(i) + "]");
  }
  if (!j->is_object()) return;
  for (auto& [k, v] : j->items()) Canonical(&v, file, key.empty() ? k : key + "." + k);
  const bool matrix = j->size() == 4 && j->contains("rows") && j->contains("cols") && j->contains("dt") && j->contains("data");
  if (matrix) (*j)["type_id"] = "opencv-matrix";
}

std::string AsCanonicalJson(const std::string& text, std::size_t first, const std::filesystem::path& path) {
  std::string body = text;
  const bool json = first != std::string::npos && text[first] == '{';
  // OpenCV writes its YAML directive as "%YAML:1.0", which YAML 1.2 parsers do not take: it
  // becomes a comment (the line numbers of errors stay right).
  if (!json && body.rfind("%YAML", 0) == 0) body[0] = '#';
  InputDocument doc = json ? ParseJsonInput(body, path.string()) : ParseYamlInput(body, path.string());
  if (!doc.root.is_object()) {
    throw ConfigError(path.string() + ": not a map of calibration keys (" + (json ? "JSON" : "YAML") + ")");
  }
  Canonical(&doc.root, path.string(), "");
  return doc.root.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);  // invalid UTF-8 in a key: U+FFFD
}

}  // namespace

StereoCalibration ReadStereoCalibration(const std::filesystem::path& path) {
  if (!std::filesystem::is_regular_file(path)) throw ConfigError(path.string() + ": calibration file not found");
  // A calibration is a small text file (YAML, XML or JSON: a few kB). Checked before OpenCV parses
  // it: its XML parser reads past the end of a header with NUL bytes in it (a SEGV found by the
  // fuzz harness), and any size is read whole.
  constexpr std::uintmax_t kMaxBytes = std::uintmax_t{1} << 20;
  if (const std::uintmax_t n = std::filesystem::file_size(path); n > kMaxBytes) {
    throw ConfigError(path.string() + ": " + std::to_string(n) + " bytes; a calibration file has at most 1 MiB");
  }
  std::string storage;  // what OpenCV parses: the XML as it is, JSON and YAML as canonical JSON
  int format = cv::FileStorage::FORMAT_XML;
  {
    std::ifstream in(path, std::ios::binary);
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    for (std::size_t i = 0; i < text.size(); ++i) {
      const auto c = static_cast<unsigned char>(text[i]);
      if (c < 0x20 && c != '\t' && c != '\n' && c != '\r') {
        throw ConfigError(path.string() + ": byte " + std::to_string(i) + " is control character " + std::to_string(c) +
                          ": not a text calibration (YAML, XML or JSON)");
      }
    }
    // OpenCV's XML parser also reads past the end of a truncated `<?xml ...` header (a SEGV the
    // fuzz harness found): XML is given to it only with its header closed and the storage element
    // that every OpenCV XML file has, opened and closed.
    const std::size_t first = text.find_first_not_of(" \t\r\n");
    if (first != std::string::npos && text[first] == '<') {
      const bool header_ok = text.compare(first, 5, "<?xml") != 0 || text.find("?>", first) != std::string::npos;
      const std::size_t open = text.find("<opencv_storage>");
      if (!header_ok || open == std::string::npos || text.find("</opencv_storage>", open) == std::string::npos) {
        throw ConfigError(path.string() + ": not an OpenCV XML file (an <?xml ...?> header if any, then "
                          "<opencv_storage> ... </opencv_storage>)");
      }
      storage = text;
    } else {
      storage = AsCanonicalJson(text, first, path);
      format = cv::FileStorage::FORMAT_JSON;
    }
  }
  // OpenCV's FileStorage parses untrusted text: its own failures (cv::Exception, and the standard
  // exceptions of a malformed length or count inside it) are this file's fault, named as such.
  try {
    cv::FileStorage fs;
    if (!fs.open(storage, cv::FileStorage::READ | cv::FileStorage::MEMORY | format)) {
      throw ConfigError(path.string() + ": cannot open the calibration");
    }
    return ParseCalibration(fs, path);
  } catch (const ConfigError&) {
    throw;
  } catch (const cv::Exception& e) {
    throw ConfigError(path.string() + ": not a readable OpenCV FileStorage (YAML, XML or JSON): " + e.err);
  } catch (const std::exception& e) {
    throw ConfigError(path.string() + ": not a readable OpenCV FileStorage (YAML, XML or JSON): " + e.what());
  }
}

void WriteStereoCalibration(const std::filesystem::path& path, const StereoCalibration& calib,
                            double rms_reprojection_px) {
  auto to_cv = [](const Mat3& m) {
    cv::Mat out(3, 3, CV_64F);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) out.at<double>(r, c) = m(r, c);
    return out;
  };
  auto dist = [](const CameraIntrinsics& cam) {
    // No coefficients is the distortion-free model: written as its five zeros (OpenCV has no
    // empty matrix to write).
    const std::vector<double> d = cam.distortion.empty() ? std::vector<double>(5, 0.0) : cam.distortion;
    return cv::Mat(d, true).reshape(1, 1);
  };
  // Formatted in memory (the format from the extension), then written checked: FileStorage itself
  // does not report a failed write, and a full disk left a 0-byte calibration.
  WriteAllOrNothing({{path, [&](const std::filesystem::path& tmp) {
    cv::FileStorage fs(path.extension().string(), cv::FileStorage::WRITE | cv::FileStorage::MEMORY);
    if (!fs.isOpened()) throw Error(path.string() + ": cannot format a calibration as " + path.extension().string());
    fs << "image_width" << calib.width << "image_height" << calib.height;
    fs << "K1" << to_cv(calib.left.K) << "D1" << dist(calib.left);
    fs << "K2" << to_cv(calib.right.K) << "D2" << dist(calib.right);
    fs << "R" << to_cv(calib.R_right_left);
    const cv::Mat T = (cv::Mat_<double>(3, 1) << calib.t_right_left_m.x() * 1e3,
                       calib.t_right_left_m.y() * 1e3, calib.t_right_left_m.z() * 1e3);
    fs << "T" << T << "length_unit" << "mm";
    if (rms_reprojection_px >= 0.0) fs << "rms_reprojection_px" << rms_reprojection_px;
    WriteFileChecked(tmp, fs.releaseAndGetString());
  }}});
}

}  // namespace trocar::datasets
