// trocar's ROS 1 component: message conversions against their inverses over seeded random
// cases, the CameraInfo pair against the calibration it came from, and bags of stereo sequences
// written and read back (images pixel for pixel, stamps, pairing, errors naming the topic).
#include <gtest/gtest.h>
#include <rosbag/bag.h>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <filesystem>
#include <map>
#include <random>
#include <string>

#include <geometry_msgs/PoseStamped.h>
#include <rosbag/view.h>
#include <sensor_msgs/point_cloud2_iterator.h>
#include <std_msgs/String.h>

#include <opencv2/imgcodecs.hpp>

#include <cstdio>
#include <fstream>
#include <iterator>
#include <set>
#include <sstream>

#include <octomap/OcTree.h>

#include "convert.hpp"
#include "output_bag.hpp"
#include "rosbag_sequence.hpp"
#include "trocar/common/status.hpp"
#include "trocar/datasets/synthetic_scene.hpp"

namespace trocar::roslink {
namespace {

namespace fs = std::filesystem;

fs::path TempDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("trocar_ros_test_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

StereoCalibration RandomCalibration(std::mt19937* rng) {
  std::uniform_real_distribution<double> f(400.0, 1200.0), c(-20.0, 20.0), d(-0.2, 0.2), a(-0.03, 0.03), b(0.003, 0.012);
  StereoCalibration s;
  s.width = 640;
  s.height = 512;
  for (CameraIntrinsics* in : {&s.left, &s.right}) {
    const double fx = f(*rng);
    in->K << fx, 0.0, 320.0 + c(*rng), 0.0, fx * (1.0 + 0.01 * d(*rng)), 256.0 + c(*rng), 0.0, 0.0, 1.0;
    in->distortion = {d(*rng), 0.1 * d(*rng), 0.01 * d(*rng), 0.01 * d(*rng), 0.1 * d(*rng)};
  }
  s.R_right_left = (Eigen::AngleAxisd(a(*rng), Vec3::UnitX()) * Eigen::AngleAxisd(a(*rng), Vec3::UnitY()) *
                    Eigen::AngleAxisd(a(*rng), Vec3::UnitZ())).toRotationMatrix();
  s.t_right_left_m = Vec3(-b(*rng), 0.0005 * d(*rng), 0.0005 * d(*rng));
  return s;
}

TEST(RosConvert, PoseAndJointStateRoundTrip) {
  std::mt19937 rng(21);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int k = 0; k < 200; ++k) {
    Pose3 T = Pose3::Identity();
    T.linear() = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized().toRotationMatrix();
    T.translation() = Vec3(u(rng), u(rng), u(rng));
    const Pose3 back = FromPose(ToPose(T));
    EXPECT_LT((back.matrix() - T.matrix()).norm(), 1e-12) << k;
    control::JointState q;
    q.size = 1 + static_cast<std::size_t>(k % 7);
    q.stamp_s = 10.0 + k;
    for (std::size_t i = 0; i < q.size; ++i) q.position[i] = u(rng), q.velocity[i] = u(rng);
    control::JointState r;
    std::string problem;
    ASSERT_TRUE(FromJointState(ToJointState(q, {"yaw", "pitch"}), &r, &problem)) << problem;
    EXPECT_EQ(r.size, q.size);
    EXPECT_NEAR(r.stamp_s, q.stamp_s, 1e-9);
    for (std::size_t i = 0; i < q.size; ++i) EXPECT_EQ(r.position[i], q.position[i]);
  }
  sensor_msgs::JointState bad;
  bad.position = {0.0, NAN};
  control::JointState r;
  std::string problem;
  EXPECT_FALSE(FromJointState(bad, &r, &problem));
  EXPECT_NE(problem.find("position 1"), std::string::npos) << problem;
}

TEST(RosConvert, ImagesRoundTripPixelForPixel) {
  std::mt19937 rng(22);
  cv::Mat bgr(37, 53, CV_8UC3), depth(37, 53, CV_32FC1), labels(37, 53, CV_16UC1);
  cv::randu(bgr, 0, 255);
  cv::randu(depth, 0.01f, 0.3f);
  cv::randu(labels, 0, 5);
  std::string problem;
  EXPECT_EQ(cv::norm(ImageToBgr(ToImage(bgr, "c", 1.0), &problem), bgr, cv::NORM_INF), 0.0) << problem;
  EXPECT_EQ(cv::norm(ImageToDepth(ToImage(depth, "c", 1.0), &problem), depth, cv::NORM_INF), 0.0) << problem;
  // rgb8 is converted to BGR; 16UC1 depth is millimetres, 0 unknown.
  sensor_msgs::Image rgb = ToImage(bgr, "c", 1.0);
  rgb.encoding = "rgb8";
  cv::Mat swapped;
  cv::cvtColor(bgr, swapped, cv::COLOR_RGB2BGR);
  EXPECT_EQ(cv::norm(ImageToBgr(rgb, &problem), swapped, cv::NORM_INF), 0.0);
  cv::Mat mm(2, 2, CV_16UC1, cv::Scalar(0));
  mm.at<std::uint16_t>(0, 1) = 123;
  sensor_msgs::Image mm_msg = ToImage(mm, "c", 1.0);
  mm_msg.encoding = "16UC1";
  const cv::Mat m = ImageToDepth(mm_msg, &problem);
  EXPECT_FLOAT_EQ(m.at<float>(0, 1), 0.123f);
  EXPECT_TRUE(std::isnan(m.at<float>(0, 0)));
  // A truncated message and an unknown encoding are named, not read.
  sensor_msgs::Image cut = ToImage(bgr, "c", 1.0);
  cut.data.resize(cut.data.size() / 2);
  EXPECT_TRUE(ImageToBgr(cut, &problem).empty());
  EXPECT_NE(problem.find("holds"), std::string::npos) << problem;
  cut.encoding = "bayer_rggb8";
  EXPECT_TRUE(ImageToBgr(cut, &problem).empty());
  EXPECT_NE(problem.find("bayer_rggb8"), std::string::npos) << problem;
}

TEST(RosConvert, CameraInfoPairGivesBackTheCalibration) {
  std::mt19937 rng(23);
  for (int k = 0; k < 50; ++k) {
    const StereoCalibration c = RandomCalibration(&rng);
    sensor_msgs::CameraInfo l, r;
    ToCameraInfo(c, "left", "right", &l, &r);
    EXPECT_EQ(l.distortion_model, "plumb_bob");
    EXPECT_LT(r.P[3], 0.0);  // Tx = -fx' B for a right camera on the +x side
    const StereoCalibration b = FromCameraInfo(l, r);
    EXPECT_EQ(b.width, c.width);
    EXPECT_LT((b.left.K - c.left.K).norm(), 1e-12) << k;
    EXPECT_LT((b.right.K - c.right.K).norm(), 1e-12) << k;
    EXPECT_EQ(b.left.distortion, c.left.distortion);
    EXPECT_LT((b.R_right_left - c.R_right_left).norm(), 1e-9) << k;
    EXPECT_LT((b.t_right_left_m - c.t_right_left_m).norm(), 1e-9) << k;
  }
  sensor_msgs::CameraInfo l, r;
  ToCameraInfo(RandomCalibration(&rng), "left", "right", &l, &r);
  r.width = 320;
  EXPECT_THROW(FromCameraInfo(l, r), ConfigError);
  r.width = l.width;
  r.P[3] = 0.0;
  try {
    (void)FromCameraInfo(l, r);
    ADD_FAILURE() << "no baseline accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("baseline"), std::string::npos) << e.what();
  }
}

// The tissue cloud for RViz: seeded random points read back through ROS's own iterators equal the
// input to float precision (7 significant digits: 1e-7 relative on 0.2 m coordinates).
TEST(Convert, PointCloud2RoundTripsThroughRosIterators) {
  std::mt19937 rng(20261217);
  std::uniform_real_distribution<double> u(-0.2, 0.2);
  std::vector<Vec3> pts(1000);
  for (auto& p : pts) p = Vec3(u(rng), u(rng), u(rng));
  const sensor_msgs::PointCloud2 c = ToPointCloud2(pts, "world", 3.5);
  EXPECT_EQ(c.width * c.height, pts.size());
  EXPECT_EQ(c.header.frame_id, "world");
  EXPECT_NEAR(c.header.stamp.toSec(), 3.5, 1e-9);
  sensor_msgs::PointCloud2ConstIterator<float> x(c, "x"), y(c, "y"), z(c, "z");
  for (const Vec3& p : pts) {
    EXPECT_NEAR(*x, p.x(), 3e-8);
    EXPECT_NEAR(*y, p.y(), 3e-8);
    EXPECT_NEAR(*z, p.z(), 3e-8);
    ++x, ++y, ++z;
  }
  EXPECT_EQ(ToPointCloud2({}, "world", 0.0).width, 0u);
}

datasets::Scenario SmallScenario() {
  datasets::Scenario s = datasets::DefaultScenario();
  s.endoscope.width = 160;
  s.endoscope.height = 128;
  return s;
}

// `frames` rendered frames of SmallScenario at 20 Hz as a recording dir/rec; returns its path.
fs::path RenderRecording(const fs::path& dir, long frames) {
  datasets::SyntheticRenderer renderer(SmallScenario());
  const fs::path rec = dir / "rec";
  datasets::RecordingWriter w(rec, renderer.calibration());
  for (long i = 0; i < frames; ++i) w.Append(renderer.Render(i, 0.05 * static_cast<double>(i)));
  return rec;
}

TEST(RosBag, AStereoSequenceReadsBackPixelForPixelRawAndCompressed) {
  const fs::path dir = TempDir("roundtrip");
  const fs::path rec = RenderRecording(dir, 5);
  for (const std::string chunks : {"none", "bz2", "lz4"}) {
  for (const bool compressed : {false, true}) {
    SCOPED_TRACE(chunks);
    const fs::path bag = dir / ((compressed ? "c_" : "r_") + chunks + ".bag");
    auto src = datasets::OpenSequence(rec);
    ASSERT_EQ(WriteStereoBag(src.get(), bag, compressed, 1.0, chunks), 5);
    EXPECT_FALSE(fs::exists(dir / ("." + bag.stem().string() + ".tmp.bag")));  // WriteAllOrNothing's temporary
    auto a = datasets::OpenSequence(rec);
    auto b = OpenRosbagSequence(bag);
    EXPECT_EQ(b->size(), 5);
    EXPECT_LT((b->calibration().R_right_left - a->calibration().R_right_left).norm(), 1e-9);
    EXPECT_LT((b->calibration().t_right_left_m - a->calibration().t_right_left_m).norm(), 1e-9);
    datasets::StereoFrame fa, fb;
    std::string problem;
    for (long i = 0; i < 5; ++i) {
      ASSERT_EQ(a->Next(&fa, &problem), datasets::ReadResult::kFrame);
      ASSERT_EQ(b->Next(&fb, &problem), datasets::ReadResult::kFrame) << problem;
      EXPECT_EQ(fb.index, i);
      EXPECT_NEAR(fb.stamp_s, fa.stamp_s - 0.0, 1e-6);
      EXPECT_EQ(cv::norm(fa.left, fb.left, cv::NORM_INF), 0.0) << i;
      EXPECT_EQ(cv::norm(fa.right, fb.right, cv::NORM_INF), 0.0) << i;
    }
    EXPECT_EQ(b->Next(&fb, &problem), datasets::ReadResult::kEnd);
  }
  }
  fs::remove_all(dir);
}

// The structure check in front of rosbag (bag_check.hpp): a bag with any one byte changed, or cut
// anywhere, reads or is refused with a ConfigError naming the bag; never another exception or a
// crash (rosbag alone allocates what a corrupted length says, e.g. 2.3 GB for one flipped byte).
TEST(RosBag, CorruptedBagsAreReadOrRefusedByName) {
  const fs::path dir = TempDir("corrupt");
  const fs::path rec = RenderRecording(dir, 2);
  const auto read_all = [](const fs::path& bag) {
    auto s = OpenRosbagSequence(bag);
    datasets::StereoFrame f;
    std::string problem;
    for (int i = 0; i < 100 && s->Next(&f, &problem) != datasets::ReadResult::kEnd; ++i) {
    }
  };
  for (const std::string chunks : {"none", "bz2", "lz4"}) {
    SCOPED_TRACE(chunks);
    const fs::path good = dir / ("good_" + chunks + ".bag");
    auto src = datasets::OpenSequence(rec);
    ASSERT_EQ(WriteStereoBag(src.get(), good, true, 1.0, chunks), 2);
    ASSERT_NO_THROW(read_all(good));
    std::ifstream in(good, std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const fs::path bad = dir / "bad.bag";
    const auto write = [&](const std::string& b) { std::ofstream(bad, std::ios::binary).write(b.data(), static_cast<std::streamsize>(b.size())); };
    std::mt19937 rng(20261217);
    int refused = 0, read = 0;
    for (int k = 0; k < 300; ++k) {
      std::string b = bytes;
      if (k % 3 == 0) {
        b.resize(std::uniform_int_distribution<std::size_t>(0, bytes.size() - 1)(rng));  // cut
      } else {  // one byte changed; in the first 4 kB (headers, lengths) two times in three
        const std::size_t span = k % 3 == 1 ? std::min<std::size_t>(4096, bytes.size()) : bytes.size();
        b[std::uniform_int_distribution<std::size_t>(0, span - 1)(rng)] ^=
            static_cast<char>(std::uniform_int_distribution<int>(1, 255)(rng));
      }
      write(b);
      try {
        read_all(bad);
        ++read;
      } catch (const ConfigError& e) {
        ++refused;
        EXPECT_NE(std::string(e.what()).find("bad.bag"), std::string::npos) << e.what();
      } catch (const std::exception& e) {
        ADD_FAILURE() << "case " << k << ": not a ConfigError: " << e.what();
      }
    }
    EXPECT_GT(refused, 100);  // every cut is refused (the index is at the end)
    // The first record's header length set to 4 GB: refused before rosbag allocates it.
    std::string b = bytes;
    b[13] = b[14] = b[15] = '\xff';
    b[16] = '\x7f';
    write(b);
    try {
      read_all(bad);
      ADD_FAILURE() << "a 2 GB record header accepted";
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find("byte 13"), std::string::npos) << e.what();
    }
    std::printf("[ bag corruption, %s chunks ] 300 cases: %d read, %d refused\n", chunks.c_str(), read, refused);
  }
  fs::remove_all(dir);
}

TEST(RosBag, PairsByStampAndNamesWhatItCannotRead) {
  const fs::path dir = TempDir("pairing");
  datasets::SyntheticRenderer renderer(SmallScenario());
  const datasets::StereoFrame f = renderer.Render(0, 0.0);
  sensor_msgs::CameraInfo li, ri;
  ToCameraInfo(renderer.calibration(), "l", "r", &li, &ri);
  const fs::path bag = dir / "cam.bag";
  {
    rosbag::Bag out(bag.string(), rosbag::bagmode::Write);
    out.write("/endo/left/camera_info", ros::Time(1.0), li);
    out.write("/endo/right/camera_info", ros::Time(1.0), ri);
    // Five left images at 20 Hz; rights 1 ms late except the third, which is missing.
    for (int i = 0; i < 5; ++i) {
      const double t = 1.0 + 0.05 * i;
      out.write("/endo/left/image_raw", ros::Time(t), ToImage(f.left, "l", t));
      if (i != 2) out.write("/endo/right/image_raw", ros::Time(t + 0.001), ToImage(f.right, "r", t + 0.001));
    }
  }
  auto s = OpenRosbagSequence(bag);
  datasets::StereoFrame g;
  std::string problem;
  std::vector<datasets::ReadResult> got;
  for (datasets::ReadResult r; (r = s->Next(&g, &problem)) != datasets::ReadResult::kEnd;) {
    got.push_back(r);
    if (r == datasets::ReadResult::kFrame) {
      EXPECT_NEAR(g.stamp_s, 0.05 * static_cast<double>(g.index), 1e-6);
    }
    if (r == datasets::ReadResult::kSkipped) {  // the third left image, its right missing
      EXPECT_NE(problem.find("#2"), std::string::npos) << problem;
      EXPECT_NE(problem.find("/endo/right/image_raw"), std::string::npos) << problem;
    }
  }
  using R = datasets::ReadResult;
  EXPECT_EQ(got, (std::vector<R>{R::kFrame, R::kFrame, R::kSkipped, R::kFrame, R::kFrame}));
  // A tolerance below the 1 ms offset pairs nothing.
  RosbagOptions tight;
  tight.pair_tolerance_s = 0.0005;
  auto t = OpenRosbagSequence(bag, tight);
  EXPECT_EQ(t->Next(&g, &problem), datasets::ReadResult::kSkipped);
  // Errors name the bag and the topic.
  RosbagOptions wrong;
  wrong.topics.left_image = "/nope";
  try {
    (void)OpenRosbagSequence(bag, wrong);
    ADD_FAILURE();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("/nope"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("cam.bag"), std::string::npos) << e.what();
  }
  const fs::path no_info = dir / "no_info.bag";
  {
    rosbag::Bag out(no_info.string(), rosbag::bagmode::Write);
    out.write("/endo/left/image_raw", ros::Time(1.0), ToImage(f.left, "l", 1.0));
    out.write("/endo/right/image_raw", ros::Time(1.0), ToImage(f.right, "r", 1.0));
  }
  try {
    (void)OpenRosbagSequence(no_info);
    ADD_FAILURE();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("CameraInfo"), std::string::npos) << e.what();
  }
  EXPECT_THROW((void)OpenRosbagSequence(dir / "missing.bag"), ConfigError);
  fs::remove_all(dir);
}

TEST(RosBag, RunOutputsReadBackFromTheOutputBag) {
  // A run folder as trocar offline writes it (two frames, one tracked instrument, trajectories,
  // transitions), written as a bag and read back message by message.
  const fs::path dir = TempDir("outputs");
  cv::Mat depth(4, 5, CV_32FC1);
  cv::randu(depth, 0.05f, 0.2f);
  depth.at<float>(1, 2) = NAN;
  for (int i = 0; i < 2; ++i) {
    const fs::path f = dir / "frames" / ("00000" + std::to_string(i));
    fs::create_directories(f);
    ASSERT_TRUE(cv::imwrite((f / "depth.tiff").string(), depth));
    std::ofstream(f / "frame.json") << "{\"stamp_s\": " << 0.05 * i
                                    << ", \"tracks\": [{\"id\": 1, \"rcm_W\": [0, 0, 0.1], \"tip_W\": [0.01, 0.02, 0.03],"
                                       " \"radius_m\": 0.004, \"tip_velocity_W\": [0, 0, 0], \"stamp_s\": 0}]}";
  }
  std::ofstream(dir / "trajectory_planned.csv") << "t,x,y,z,state,status\n0,0.1,0.2,0.3,Idle,ok\n0.005,0.1,0.2,0.31,Appro,ok\n";
  std::ofstream(dir / "trajectory_executed.csv") << "t,x,y,z,state,command\n0,0.1,0.2,0.3,Idle,ok\n0.05,nan,nan,nan,Appro,ok\n";
  std::ofstream(dir / "fsm_transitions.csv") << "t,from,to,reason\n0.5,Idle,Appro,\"start: goals reachable, all three\"\n";
  const OutputBagCounts n = WriteOutputBag(dir, dir / "out.bag");
  EXPECT_EQ(n.frames, 2);
  EXPECT_EQ(n.depth, 2);
  EXPECT_EQ(n.planned, 2);
  EXPECT_EQ(n.executed, 1);  // the sample without a measurement is left out
  EXPECT_EQ(n.transitions, 1);
  rosbag::Bag bag((dir / "out.bag").string(), rosbag::bagmode::Read);
  std::map<std::string, int> count;
  for (const rosbag::MessageInstance& m : rosbag::View(bag)) {
    ++count[m.getTopic()];
    if (m.getTopic() == "/trocar/depth") {
      std::string problem;
      const cv::Mat back = ImageToDepth(*m.instantiate<sensor_msgs::Image>(), &problem);
      EXPECT_EQ(cv::norm(back == back, depth == depth, cv::NORM_INF), 0.0);  // NaN where it was
      cv::Mat a = back.clone(), b = depth.clone();
      a.setTo(0, back != back);
      b.setTo(0, depth != depth);
      EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
    } else if (m.getTopic() == "/trocar/instruments") {
      const auto arr = m.instantiate<visualization_msgs::MarkerArray>();
      ASSERT_EQ(arr->markers.size(), 4u);  // DELETEALL, the cylinder, two end spheres
      EXPECT_NEAR(arr->markers[1].pose.position.z, 0.5 * (0.1 + 0.03), 1e-12);
      EXPECT_NEAR(arr->markers[1].scale.x, 0.008, 1e-12);
      EXPECT_NEAR(arr->markers[3].pose.position.y, 0.02, 1e-12);
    } else if (m.getTopic() == "/trocar/planned_tip") {
      EXPECT_NEAR(m.instantiate<geometry_msgs::PoseStamped>()->pose.position.x, 0.1, 1e-12);
    } else if (m.getTopic() == "/trocar/fsm_state") {
      EXPECT_EQ(m.instantiate<std_msgs::String>()->data, "Idle -> Appro: start: goals reachable, all three");
      EXPECT_NEAR(m.getTime().toSec(), 1.5, 1e-9);
    } else if (m.getTopic() == "/trocar/paths") {
      EXPECT_EQ(m.instantiate<visualization_msgs::MarkerArray>()->markers.size(), 2u);
    }
  }
  EXPECT_EQ(count["/trocar/depth"], 2);
  EXPECT_EQ(count["/trocar/instruments"], 2);
  EXPECT_EQ(count["/trocar/planned_tip"], 2);
  EXPECT_EQ(count["/trocar/executed_tip"], 1);
  EXPECT_EQ(count["/trocar/fsm_state"], 1);
  EXPECT_EQ(count["/trocar/paths"], 1);
  // A malformed file is named.
  std::ofstream(dir / "fsm_transitions.csv") << "t,from,to,reason\nsoon,Idle,Appro,x\n";
  try {
    (void)WriteOutputBag(dir, dir / "bad.bag");
    ADD_FAILURE();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("fsm_transitions.csv"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir / "bad.bag"));
  EXPECT_FALSE(fs::exists(dir / ".bad.tmp.bag"));
  fs::remove_all(dir);
}

// Tracks → MarkerArray → tracks over 200 seeded random sets (0–5 tracks, ids 0–40): what the planner
// node reads is what the perception node had, to double precision (the velocity is the arrow's
// end minus its start: 1e-12 m/s), and markers of another namespace are ignored.
TEST(RosConvert, TrackMarkersRoundTrip) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> x(-0.2, 0.2), r(0.001, 0.006), v(-0.05, 0.05);
  std::uniform_int_distribution<int> count(0, 5), id(0, 40);
  for (int k = 0; k < 200; ++k) {
    std::vector<mapping::InstrumentTrack> tracks;
    std::set<int> used;
    for (int n = count(rng); n > 0; --n) {
      mapping::InstrumentTrack t;
      do t.id = id(rng); while (!used.insert(t.id).second);
      t.rcm_W = Vec3(x(rng), x(rng), x(rng));
      t.tip_W = Vec3(x(rng), x(rng), x(rng));
      t.radius_m = r(rng);
      t.tip_velocity_W = Vec3(v(rng), v(rng), v(rng));
      tracks.push_back(t);
    }
    visualization_msgs::MarkerArray m = TrackMarkers(tracks, "world", 12.5, "instruments");
    visualization_msgs::Marker other = m.markers.back();
    other.ns = "elsewhere";
    other.id = 999;
    m.markers.push_back(other);
    std::vector<mapping::InstrumentTrack> back;
    std::string problem;
    ASSERT_TRUE(FromTrackMarkers(m, "instruments", &back, &problem)) << problem;
    ASSERT_EQ(back.size(), tracks.size());
    std::sort(tracks.begin(), tracks.end(), [](const auto& a, const auto& b) { return a.id < b.id; });
    for (std::size_t i = 0; i < tracks.size(); ++i) {
      EXPECT_EQ(back[i].id, tracks[i].id);
      EXPECT_LE((back[i].rcm_W - tracks[i].rcm_W).norm(), 1e-15);
      EXPECT_LE((back[i].tip_W - tracks[i].tip_W).norm(), 1e-15);
      EXPECT_DOUBLE_EQ(back[i].radius_m, tracks[i].radius_m);
      EXPECT_LE((back[i].tip_velocity_W - tracks[i].tip_velocity_W).norm(), 1e-12);
      EXPECT_DOUBLE_EQ(back[i].stamp_s, 12.5);
    }
  }
}

// The planner's display markers over seeded random plans: the tool's cylinder spans RCM → tip
// (its centre the midpoint, its z axis along the shaft, its length the distance), every point of
// the plan, the goals and the trail is the input's, in order; a plan of fewer than two points has
// no line strip; the state is the text.
TEST(RosConvert, PlanMarkersShowTheToolItsPlanAndTheGoals) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> x(-0.2, 0.2);
  std::uniform_int_distribution<int> count(0, 12);
  const auto random_points = [&](int n) {
    std::vector<Vec3> ps;
    for (int i = 0; i < n; ++i) ps.emplace_back(x(rng), x(rng), x(rng));
    return ps;
  };
  const auto same = [](const std::vector<geometry_msgs::Point>& got, const std::vector<Vec3>& want) {
    if (got.size() != want.size()) return false;
    for (std::size_t i = 0; i < got.size(); ++i) {
      if ((Vec3(got[i].x, got[i].y, got[i].z) - want[i]).norm() > 1e-15) return false;
    }
    return true;
  };
  for (int k = 0; k < 300; ++k) {
    PlanDisplay d;
    d.state = k % 2 ? "Appro" : "Push";
    d.rcm_W = Vec3(x(rng), x(rng), x(rng));
    d.tip_W = Vec3(x(rng), x(rng), x(rng));
    d.shaft_radius_m = 0.004;
    d.reference_tip_W = Vec3(x(rng), x(rng), x(rng));
    d.path_W = random_points(count(rng));
    d.trail_W = random_points(count(rng));
    d.approach_W = Vec3(x(rng), x(rng), x(rng)), d.push_W = Vec3(x(rng), x(rng), x(rng)), d.safe_W = Vec3(x(rng), x(rng), x(rng));
    const visualization_msgs::MarkerArray m = PlanMarkers(d, "world", 3.0);
    ASSERT_FALSE(m.markers.empty());
    EXPECT_EQ(m.markers[0].action, visualization_msgs::Marker::DELETEALL);
    std::map<int, const visualization_msgs::Marker*> by_id;
    for (std::size_t i = 1; i < m.markers.size(); ++i) {
      const visualization_msgs::Marker& mk = m.markers[i];
      EXPECT_EQ(mk.ns, "plan");
      EXPECT_EQ(mk.header.frame_id, "world");
      EXPECT_EQ(mk.action, visualization_msgs::Marker::ADD);
      EXPECT_TRUE(by_id.emplace(mk.id, &mk).second) << "duplicate id " << mk.id;
    }
    const visualization_msgs::Marker& tool = *by_id.at(kPlanTool);
    EXPECT_EQ(tool.type, visualization_msgs::Marker::CYLINDER);
    const Pose3 T = FromPose(tool.pose);
    EXPECT_LT((T.translation() - 0.5 * (d.rcm_W + d.tip_W)).norm(), 1e-12);
    EXPECT_LT((T.linear().col(2) - (d.tip_W - d.rcm_W).normalized()).norm(), 1e-9);
    EXPECT_NEAR(tool.scale.z, (d.tip_W - d.rcm_W).norm(), 1e-15);
    EXPECT_DOUBLE_EQ(tool.scale.x, 0.008);
    EXPECT_LT((FromPose(by_id.at(kPlanTip)->pose).translation() - d.tip_W).norm(), 1e-15);
    EXPECT_LT((FromPose(by_id.at(kPlanReference)->pose).translation() - d.reference_tip_W).norm(), 1e-15);
    EXPECT_EQ(by_id.count(kPlanPath), d.path_W.size() >= 2 ? 1u : 0u);
    if (d.path_W.size() >= 2) {
      EXPECT_TRUE(same(by_id.at(kPlanPath)->points, d.path_W));
    }
    EXPECT_EQ(by_id.count(kPlanPathPoints), d.path_W.empty() ? 0u : 1u);
    if (!d.path_W.empty()) {
      EXPECT_TRUE(same(by_id.at(kPlanPathPoints)->points, d.path_W));
    }
    EXPECT_TRUE(same(by_id.at(kPlanGoals)->points, {d.approach_W, d.push_W, d.safe_W}));
    EXPECT_EQ(by_id.count(kPlanTrail), d.trail_W.size() >= 2 ? 1u : 0u);
    if (d.trail_W.size() >= 2) {
      EXPECT_TRUE(same(by_id.at(kPlanTrail)->points, d.trail_W));
    }
    EXPECT_EQ(by_id.at(kPlanState)->text, d.state);
  }
}

TEST(RosConvert, TrackMarkersWithAPartMissingAreNamed) {
  mapping::InstrumentTrack t;
  t.id = 3;
  t.tip_W = Vec3(0.0, 0.0, 0.1);
  visualization_msgs::MarkerArray m = TrackMarkers({t}, "world", 1.0, "instruments");
  m.markers.pop_back();  // the velocity arrow
  std::vector<mapping::InstrumentTrack> back;
  std::string problem;
  EXPECT_FALSE(FromTrackMarkers(m, "instruments", &back, &problem));
  EXPECT_NE(problem.find("instruments/12"), std::string::npos) << problem;
  t.id = -1;
  EXPECT_THROW(TrackMarkers({t}, "world", 1.0, "instruments"), ConfigError);
}

// The tissue map's message against OctoMap itself: a tree of 2,000 seeded random hits and misses
// goes through octomap_msgs/Octomap, binary (the stream of writeBinaryData, what octomap_msgs'
// binaryMapToMsg carries) and full (writeData, fullMapToMsg); the tree read back has exactly the
// original's occupied leaves (binary: its maximum-likelihood occupancy).
TEST(RosConvert, OctomapMessageKeepsEveryOccupiedLeaf) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> x(-0.05, 0.05);
  octomap::OcTree tree(0.002);
  for (int i = 0; i < 2000; ++i) tree.updateNode(octomap::point3d(x(rng), x(rng), x(rng)), i % 3 != 0);
  tree.updateInnerOccupancy();
  const auto occupied = [](const octomap::OcTree& t) {
    std::set<std::tuple<double, double, double, double>> s;
    for (auto it = t.begin_leafs(); it != t.end_leafs(); ++it) {
      if (t.isNodeOccupied(*it)) s.insert({it.getX(), it.getY(), it.getZ(), it.getSize()});
    }
    return s;
  };
  const auto expected = occupied(tree);
  ASSERT_GT(expected.size(), 500u);
  std::ostringstream bin;
  tree.writeBinaryData(bin);
  const octomap_msgs::Octomap m = ToOctomapMsg(bin.str(), tree.getResolution(), "world", 2.0);
  EXPECT_TRUE(m.binary);
  EXPECT_EQ(m.id, "OcTree");
  EXPECT_EQ(m.resolution, 0.002);
  std::ostringstream full;
  tree.writeData(full);
  octomap_msgs::Octomap mf = m;
  mf.binary = false;
  const std::string fs_ = full.str();
  mf.data.assign(fs_.begin(), fs_.end());
  for (const octomap_msgs::Octomap* msg : {&m, const_cast<const octomap_msgs::Octomap*>(&mf)}) {
    std::string data, problem;
    double res = 0.0;
    ASSERT_TRUE(FromOctomapMsg(*msg, &data, &res, &problem)) << problem;
    EXPECT_EQ(res, 0.002);
    octomap::OcTree back(res);
    std::istringstream in(data);
    ASSERT_TRUE(back.readBinaryData(in));
    EXPECT_EQ(occupied(back), expected) << (msg->binary ? "binary" : "full");
  }
  std::string data, problem;
  double res = 0.0;
  octomap_msgs::Octomap bad = m;
  bad.id = "ColorOcTree";
  EXPECT_FALSE(FromOctomapMsg(bad, &data, &res, &problem));
  EXPECT_NE(problem.find("ColorOcTree"), std::string::npos) << problem;
  bad = m;
  bad.resolution = 0.0;
  EXPECT_FALSE(FromOctomapMsg(bad, &data, &res, &problem));
  EXPECT_NE(problem.find("resolution"), std::string::npos) << problem;
  bad = m;
  bad.data.resize(bad.data.size() / 3);
  EXPECT_FALSE(FromOctomapMsg(bad, &data, &res, &problem));
  EXPECT_NE(problem.find("cannot read"), std::string::npos) << problem;
}

}  // namespace
}  // namespace trocar::roslink
