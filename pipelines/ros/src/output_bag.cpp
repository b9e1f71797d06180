#include "output_bag.hpp"

#include <geometry_msgs/PoseStamped.h>
#include <rosbag/bag.h>
#include <std_msgs/String.h>

#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "bag_io.hpp"
#include "convert.hpp"
#include "trocar/common/status.hpp"
#include "trocar/datasets/all_or_nothing.hpp"
#include "trocar/datasets/key_reader.hpp"

namespace trocar::roslink {
namespace {

namespace fs = std::filesystem;

// One CSV row split at commas outside double quotes.
std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> out(1);
  bool quoted = false;
  for (char c : line) {
    if (c == '"') {
      quoted = !quoted;
    } else if (c == ',' && !quoted) {
      out.emplace_back();
    } else {
      out.back() += c;
    }
  }
  return out;
}

// Rows of a CSV with a header (empty when the file is absent).
std::vector<std::vector<std::string>> ReadCsv(const fs::path& p, std::size_t min_columns) {
  std::vector<std::vector<std::string>> rows;
  std::ifstream f(p);
  if (!f) return rows;
  std::string line;
  std::getline(f, line);  // header
  long n = 1;
  while (std::getline(f, line)) {
    ++n;
    if (line.empty()) continue;
    rows.push_back(SplitCsv(line));
    if (rows.back().size() < min_columns) {
      throw ConfigError(p.string() + ": line " + std::to_string(n) + " has " + std::to_string(rows.back().size()) +
                       " columns, expected " + std::to_string(min_columns));
    }
  }
  return rows;
}

double Num(const std::string& s, const fs::path& p) {
  try {
    std::size_t k = 0;
    const double v = std::stod(s, &k);
    if (k == s.size()) return v;
  } catch (const std::exception&) {
  }
  throw ConfigError(p.string() + ": '" + s + "' is not a number");
}


}  // namespace

OutputBagCounts WriteOutputBag(const fs::path& run_dir, const fs::path& bag, double t0_s) {
  OutputBagCounts n;
  // Written whole: datasets::WriteAllOrNothing removes the temporary file on any failure.
  datasets::WriteAllOrNothing({{bag, [&](const fs::path& tmp) {
    rosbag::Bag out;
    OpenBagForWriting(&out, tmp, bag);
    std::vector<fs::path> frames;
    if (fs::is_directory(run_dir / "frames")) {
      for (const auto& e : fs::directory_iterator(run_dir / "frames")) {
        if (e.is_directory() && fs::exists(e.path() / "frame.json")) frames.push_back(e.path());
      }
    }
    std::sort(frames.begin(), frames.end());
    for (const fs::path& d : frames) {
      const fs::path fj = d / "frame.json";
      const datasets::InputDocument doc = datasets::LoadJsonInput(fj);
      const datasets::KeyNode j(doc);
      const double t = t0_s + j["stamp_s"].Number();
      ++n.frames;
      for (const char* name : {"depth.tiff", "rcm_depth_map.tiff"}) {
        if (!fs::exists(d / name)) continue;
        const cv::Mat m = cv::imread((d / name).string(), cv::IMREAD_UNCHANGED);
        if (m.empty() || m.type() != CV_32FC1) throw ConfigError((d / name).string() + ": not a float TIFF");
        const bool depth = std::string(name) == "depth.tiff";
        out.write(depth ? "/trocar/depth" : "/trocar/rcm_depth_map", ros::Time(t),
                  ToImage(m, depth ? "endoscope_left" : "rcm", t));
        if (depth) ++n.depth;
      }
      std::vector<Capsule> caps;
      if (j.Has("tracks")) {
        const datasets::KeyNode tracks = j["tracks"];
        for (std::size_t i = 0; i < tracks.Size(); ++i) {
          const datasets::KeyNode tr = tracks.At(i);
          caps.push_back({{tr["rcm_W"].Vector3(), tr["tip_W"].Vector3()}, tr["radius_m"].Number()});
        }
      }
      out.write("/trocar/instruments", ros::Time(t), CapsuleMarkers(caps, "world", t, "instruments"));
      ++n.instruments;
    }
    visualization_msgs::MarkerArray paths;
    int id = 0;
    for (const char* which : {"planned", "executed"}) {
      const fs::path csv = run_dir / (std::string("trajectory_") + which + ".csv");
      const auto rows = ReadCsv(csv, 4);
      visualization_msgs::Marker line;
      line.header.frame_id = "world";
      line.ns = which;
      line.id = id++;
      line.type = visualization_msgs::Marker::LINE_STRIP;
      line.action = visualization_msgs::Marker::ADD;
      line.pose.orientation.w = 1.0;
      line.scale.x = 0.0005;
      line.color.a = 1.0f;
      (std::string(which) == "planned" ? line.color.g : line.color.r) = 1.0f;
      double last = t0_s;
      for (const auto& r : rows) {
        const double t = t0_s + Num(r[0], csv);
        const Vec3 p(Num(r[1], csv), Num(r[2], csv), Num(r[3], csv));
        if (!p.allFinite()) continue;  // an executed sample without a measurement
        geometry_msgs::PoseStamped ps;
        ps.header.stamp = ros::Time(t);
        ps.header.frame_id = "world";
        Pose3 T = Pose3::Identity();
        T.translation() = p;
        ps.pose = ToPose(T);
        out.write(std::string("/trocar/") + which + "_tip", ros::Time(t), ps);
        geometry_msgs::Point q;
        q.x = p.x(), q.y = p.y(), q.z = p.z();
        line.points.push_back(q);
        last = std::max(last, t);
        ++(std::string(which) == "planned" ? n.planned : n.executed);
      }
      line.header.stamp = ros::Time(last);
      if (!line.points.empty()) paths.markers.push_back(line);
    }
    double end = t0_s;
    for (const auto& r : ReadCsv(run_dir / "fsm_transitions.csv", 4)) {
      std_msgs::String s;
      s.data = r[1] + " -> " + r[2] + ": " + r[3];
      const double t = t0_s + Num(r[0], run_dir / "fsm_transitions.csv");
      out.write("/trocar/fsm_state", ros::Time(t), s);
      end = std::max(end, t);
      ++n.transitions;
    }
    for (const auto& m : paths.markers) end = std::max(end, m.header.stamp.toSec());
    if (!paths.markers.empty()) out.write("/trocar/paths", ros::Time(end), paths);
    out.close();
  }}});
  return n;
}

}  // namespace trocar::roslink
