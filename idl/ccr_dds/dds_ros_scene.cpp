#include "ccr_dds/dds_ros_scene.hpp"

#include <algorithm>
#include <cstdio>
#include <sstream>

#include "ccr_dds/dds_convert.hpp"

namespace ccr::dds {
namespace {

// visualization_msgs/Marker's constants (ROS 2 Humble).
constexpr int32_t kArrow = 0, kCube = 1, kSphere = 2, kLineStrip = 4, kText = 9;
constexpr int32_t kAdd = 0, kDeleteAll = 3;

Transform pose(const PoseResult& p) { return {p.orientation.normalized().toRotationMatrix(), p.position_mm}; }

geometry_msgs_msg_dds__Point_ rosPoint(const Vec3& p_mm) {
  geometry_msgs_msg_dds__Point_ out;
  out.x_ = p_mm.x() * 1e-3;
  out.y_ = p_mm.y() * 1e-3;
  out.z_ = p_mm.z() * 1e-3;
  return out;
}

void setPose(geometry_msgs_msg_dds__Pose_& out, const Vec3& p_mm, const Quat& q) {
  out.position_ = rosPoint(p_mm);
  out.orientation_.x_ = q.x();
  out.orientation_.y_ = q.y();
  out.orientation_.z_ = q.z();
  out.orientation_.w_ = q.w();
}

/// Distinct, readable colours per robot (RViz's default background is dark grey).
std_msgs_msg_dds__ColorRGBA_ robotColour(size_t robot) {
  static const float kColours[][3] = {{0.18f, 0.44f, 0.86f}, {0.12f, 0.62f, 0.35f}, {0.85f, 0.55f, 0.10f},
                                      {0.75f, 0.20f, 0.55f}, {0.20f, 0.70f, 0.75f}, {0.60f, 0.60f, 0.60f}};
  const float* c = kColours[robot % (sizeof kColours / sizeof kColours[0])];
  return {c[0], c[1], c[2], 1.0f};
}

void headerJson(std::ostringstream& out, const std_msgs_msg_dds__Header_& h) {
  out << "{\"stamp\":{\"sec\":" << h.stamp_.sec_ << ",\"nanosec\":" << h.stamp_.nanosec_
      << "},\"frame_id\":" << jsonQuoted(h.frame_id_) << "}";
}

void pointJson(std::ostringstream& out, const geometry_msgs_msg_dds__Point_& p) {
  out << "[" << jsonNumber(p.x_) << "," << jsonNumber(p.y_) << "," << jsonNumber(p.z_) << "]";
}

void poseJson(std::ostringstream& out, const geometry_msgs_msg_dds__Pose_& p) {
  out << "{\"position\":";
  pointJson(out, p.position_);
  out << ",\"orientation_xyzw\":[" << jsonNumber(p.orientation_.x_) << "," << jsonNumber(p.orientation_.y_)
      << "," << jsonNumber(p.orientation_.z_) << "," << jsonNumber(p.orientation_.w_) << "]}";
}

void received(std::ostringstream& out, int64_t received_ns) {
  if (received_ns > 0) out << ",\"received_ns\":" << received_ns;
  out << "}";
}

}  // namespace

std::string robotFrame(const std::string& system_id, const std::string& robot, const std::string& leaf) {
  return system_id + "/" + robot + "/" + leaf;
}

std::string objectFrame(const std::string& system_id, const std::string& object) {
  return system_id + "/" + object;
}

std::string trackerFrame(const std::string& system_id) { return system_id + "/tracker"; }

geometry_msgs_msg_dds__Transform_ rosTransform(const Transform& t) {
  geometry_msgs_msg_dds__Transform_ out;
  out.translation_.x_ = t.p.x() * 1e-3;
  out.translation_.y_ = t.p.y() * 1e-3;
  out.translation_.z_ = t.p.z() * 1e-3;
  const Quat q(t.R);
  out.rotation_.x_ = q.x();
  out.rotation_.y_ = q.y();
  out.rotation_.z_ = q.z();
  out.rotation_.w_ = q.w();
  return out;
}

Transform relative(const PoseResult& a, const PoseResult& b) { return pose(a).inverse() * pose(b); }

std::vector<double> stationArcLengths(const Robot& robot, const Actuation& q, int stations) {
  std::vector<double> out;
  double total = q.insertion_mm;
  for (size_t j = 1; j < robot.segments.size(); ++j) total += robot.segments[j].length_mm;
  if (stations <= 0) {
    double s = q.insertion_mm;
    out.push_back(s);
    for (size_t j = 1; j < robot.segments.size(); ++j) out.push_back(s += robot.segments[j].length_mm);
    out.back() = total;
    return out;
  }
  for (int k = 1; k <= stations; ++k) out.push_back(total * k / stations);
  return out;
}

void TfBuffers::prepare(const System& system, const std::string& system_id, const std::string& frame_id,
                        int stations, const std::optional<Transform>& world_from_tracker) {
  frame_id_ = frame_id;
  tracker_ = world_from_tracker;
  tracker_frame_ = trackerFrame(system_id);
  const size_t robots = system.robots().size();
  bases_.clear();
  base_frames_.clear();
  tip_frames_.clear();
  object_frames_.clear();
  station_frames_.assign(robots, {});
  size_t count = 0;
  for (size_t r = 0; r < robots; ++r) {
    const Robot& robot = system.robots()[r];
    bases_.push_back(robot.base);
    base_frames_.push_back(robotFrame(system_id, robot.name, "base"));
    tip_frames_.push_back(robotFrame(system_id, robot.name, "tip"));
    const int n = stations > 0 ? stations : static_cast<int>(robot.segments.size());
    for (int k = 1; k <= n; ++k)
      station_frames_[r].push_back(robotFrame(system_id, robot.name, "s" + std::to_string(k)));
    count += static_cast<size_t>(n) + 1;
  }
  for (const Object& object : system.objects()) object_frames_.push_back(objectFrame(system_id, object.name));
  count += object_frames_.size();
  // Names and frame ids point into the strings above: they never move again.
  transforms_.assign(count, geometry_msgs_msg_dds__TransformStamped_{});
  msg_ = tf2_msgs_msg_dds__TFMessage_{};
}

void TfBuffers::appendStatic(std::vector<geometry_msgs_msg_dds__TransformStamped_>& out,
                             int64_t stamp_ns) const {
  for (size_t r = 0; r < bases_.size(); ++r) {
    geometry_msgs_msg_dds__TransformStamped_ t{};
    t.header_.stamp_ = rosTime(stamp_ns);
    t.header_.frame_id_ = const_cast<char*>(frame_id_.c_str());
    t.child_frame_id_ = const_cast<char*>(base_frames_[r].c_str());
    t.transform_ = rosTransform(bases_[r]);
    out.push_back(t);
  }
  if (tracker_) {
    geometry_msgs_msg_dds__TransformStamped_ t{};
    t.header_.stamp_ = rosTime(stamp_ns);
    t.header_.frame_id_ = const_cast<char*>(frame_id_.c_str());
    t.child_frame_id_ = const_cast<char*>(tracker_frame_.c_str());
    t.transform_ = rosTransform(*tracker_);
    out.push_back(t);
  }
}

const tf2_msgs_msg_dds__TFMessage_& TfBuffers::fill(const std::vector<std::vector<PoseResult>>& stations,
                                                    const Solution& solution, int64_t stamp_ns) {
  const builtin_interfaces_msg_dds__Time_ stamp = rosTime(stamp_ns);
  size_t next = 0;
  auto put = [&](const std::string& parent, const std::string& child, const Transform& t) {
    geometry_msgs_msg_dds__TransformStamped_& out = transforms_[next++];
    out.header_.stamp_ = stamp;
    out.header_.frame_id_ = const_cast<char*>(parent.c_str());
    out.child_frame_id_ = const_cast<char*>(child.c_str());
    out.transform_ = rosTransform(t);
  };
  for (size_t r = 0; r < base_frames_.size() && r < stations.size() && r < solution.robots.size(); ++r) {
    const std::vector<std::string>& frames = station_frames_[r];
    PoseResult previous{bases_[r].p, Quat(bases_[r].R)};
    const std::string* parent = &base_frames_[r];
    for (size_t k = 0; k < frames.size() && k < stations[r].size(); ++k) {
      put(*parent, frames[k], relative(previous, stations[r][k]));
      previous = stations[r][k];
      parent = &frames[k];
    }
    put(*parent, tip_frames_[r], relative(previous, solution.robots[r].tip));
  }
  for (size_t o = 0; o < object_frames_.size() && o < solution.objects.size(); ++o)
    put(frame_id_, object_frames_[o], pose(solution.objects[o].pose));
  msg_.transforms_._buffer = transforms_.data();
  msg_.transforms_._length = msg_.transforms_._maximum = static_cast<uint32_t>(next);
  msg_.transforms_._release = false;
  return msg_;
}

void MarkerBuffers::prepare(const System& system, const std::string& system_id, const std::string& frame_id,
                            int shape_points) {
  system_ = &system;
  frame_id_ = frame_id;
  tube_ns_ = system_id + "/tube";
  tip_ns_ = system_id + "/tip";
  coupling_ns_ = system_id + "/coupling";
  object_ns_ = system_id + "/object";
  tracker_ns_ = system_id + "/tracker";
  diameters_mm_.clear();
  first_segment_.clear();
  for (const Robot& robot : system.robots()) {
    first_segment_.push_back(static_cast<int>(diameters_mm_.size()));
    for (const Segment& segment : robot.segments)
      diameters_mm_.push_back(segment.outer_diameter_mm > 0.0 ? segment.outer_diameter_mm
                                                              : kDefaultDiameterMm);
  }
  points_.assign(diameters_mm_.size(), {});
  // A tube's samples plus its two ends interpolated.
  for (auto& p : points_) p.reserve(static_cast<size_t>(shape_points) + 2);
  // DELETEALL, the tubes, tips, couplings, objects.
  markers_.assign(
      1 + diameters_mm_.size() + system.robots().size() + system.couplings().size() + system.objects().size(),
      visualization_msgs_msg_dds__Marker_{});
  first_ = true;
  msg_ = visualization_msgs_msg_dds__MarkerArray_{};
}

void MarkerBuffers::setHeader(visualization_msgs_msg_dds__Marker_& m, int64_t stamp_ns) {
  m.header_.stamp_ = rosTime(stamp_ns);
  m.header_.frame_id_ = const_cast<char*>(frame_id_.c_str());
  // The empty strings of the unused fields: a null string is no CDR string.
  static char empty[] = "";
  m.texture_resource_ = empty;
  m.texture_.header_.frame_id_ = empty;
  m.texture_.format_ = empty;
  m.text_ = empty;
  m.mesh_resource_ = empty;
  m.mesh_file_.filename_ = empty;
}

const visualization_msgs_msg_dds__MarkerArray_& MarkerBuffers::fill(const Solution& solution,
                                                                    const std::vector<Vec3>& couplings_mm,
                                                                    int64_t stamp_ns) {
  const System& system = *system_;
  size_t next = 0;
  auto marker = [&](const std::string& ns, int32_t id, int32_t type) -> visualization_msgs_msg_dds__Marker_& {
    visualization_msgs_msg_dds__Marker_& m = markers_[next++];
    m.ns_ = const_cast<char*>(ns.c_str());
    m.id_ = id;
    m.type_ = type;
    m.action_ = kAdd;
    m.pose_ = geometry_msgs_msg_dds__Pose_{};
    m.pose_.orientation_.w_ = 1.0;
    setHeader(m, stamp_ns);
    return m;
  };
  if (first_) {
    // One DELETEALL drops every marker the display holds (an earlier run's,
    // maybe of another shape of system) before the current ones are added:
    // RViz handles a MarkerArray's markers in order.
    marker(tube_ns_, 0, 0).action_ = kDeleteAll;
    first_ = false;
  }
  for (size_t r = 0; r < system.robots().size() && r < solution.robots.size(); ++r) {
    const Robot& robot = system.robots()[r];
    const std::vector<ShapeSample>& shape = solution.robots[r].shape;
    const double insertion_mm = shape.empty() ? 0.0 : shape.back().s_mm - robot.distal_length_mm;
    double start = 0.0;
    for (size_t j = 0; j < robot.segments.size(); ++j) {
      const double end = j == 0 ? insertion_mm : start + robot.segments[j].length_mm;
      const int index = first_segment_[r] + static_cast<int>(j);
      std::vector<geometry_msgs_msg_dds__Point_>& points = points_[static_cast<size_t>(index)];
      points.clear();
      // The samples inside [start, end], the ends interpolated where no
      // sample sits on them.
      auto at = [&](double s) {
        for (size_t k = 1; k < shape.size(); ++k)
          if (s <= shape[k].s_mm) {
            const double span = std::max(shape[k].s_mm - shape[k - 1].s_mm, 1e-12);
            const double w = std::clamp((s - shape[k - 1].s_mm) / span, 0.0, 1.0);
            return Vec3((1.0 - w) * shape[k - 1].position_mm + w * shape[k].position_mm);
          }
        return shape.empty() ? Vec3::Zero() : shape.back().position_mm;
      };
      constexpr double kOn = 1e-9;
      if (!shape.empty() && !(std::abs(shape.front().s_mm - start) < kOn)) {
        bool on_sample = false;
        for (const ShapeSample& s : shape) on_sample = on_sample || std::abs(s.s_mm - start) < kOn;
        if (!on_sample) points.push_back(rosPoint(at(start)));
      }
      for (const ShapeSample& s : shape)
        if (s.s_mm >= start - kOn && s.s_mm <= end + kOn) points.push_back(rosPoint(s.position_mm));
      if (!shape.empty()) {
        bool on_sample = false;
        for (const ShapeSample& s : shape) on_sample = on_sample || std::abs(s.s_mm - end) < kOn;
        if (!on_sample) points.push_back(rosPoint(at(end)));
      }
      visualization_msgs_msg_dds__Marker_& m = marker(tube_ns_, index, kLineStrip);
      m.scale_.x_ = diameters_mm_[static_cast<size_t>(index)] * 1e-3;  // LINE_STRIP: the line's width
      m.color_ = robotColour(r);
      m.points_._buffer = points.data();
      m.points_._length = m.points_._maximum = static_cast<uint32_t>(points.size());
      m.points_._release = false;
      start = end;
    }
  }
  for (size_t r = 0; r < system.robots().size() && r < solution.robots.size(); ++r) {
    const double d =
        diameters_mm_[static_cast<size_t>(first_segment_[r]) + system.robots()[r].segments.size() - 1];
    visualization_msgs_msg_dds__Marker_& m = marker(tip_ns_, static_cast<int32_t>(r), kSphere);
    setPose(m.pose_, solution.robots[r].tip.position_mm, solution.robots[r].tip.orientation.normalized());
    m.scale_.x_ = m.scale_.y_ = m.scale_.z_ = 1.6 * d * 1e-3;
    m.color_ = robotColour(r);
  }
  for (size_t c = 0; c < system.couplings().size() && c < couplings_mm.size(); ++c) {
    const PointRef& b = system.couplings()[c].b;
    const double d = b.isObject() ? kDefaultDiameterMm
                                  : diameters_mm_[static_cast<size_t>(first_segment_[b.robot] + b.segment)];
    visualization_msgs_msg_dds__Marker_& m = marker(coupling_ns_, static_cast<int32_t>(c), kSphere);
    setPose(m.pose_, couplings_mm[c], Quat::Identity());
    m.scale_.x_ = m.scale_.y_ = m.scale_.z_ = 1.25 * d * 1e-3;
    m.color_ = {0.61f, 0.21f, 0.71f, 1.0f};
  }
  for (size_t o = 0; o < system.objects().size() && o < solution.objects.size(); ++o) {
    visualization_msgs_msg_dds__Marker_& m = marker(object_ns_, static_cast<int32_t>(o), kCube);
    setPose(m.pose_, solution.objects[o].pose.position_mm, solution.objects[o].pose.orientation.normalized());
    m.scale_.x_ = m.scale_.y_ = m.scale_.z_ = kObjectSizeMm * 1e-3;
    m.color_ = {0.55f, 0.55f, 0.58f, 0.8f};
  }
  msg_.markers_._buffer = markers_.data();
  msg_.markers_._length = msg_.markers_._maximum = static_cast<uint32_t>(next);
  msg_.markers_._release = false;
  return msg_;
}

const visualization_msgs_msg_dds__MarkerArray_& MarkerBuffers::deleteAll(int64_t stamp_ns) {
  visualization_msgs_msg_dds__Marker_& m = markers_[0];
  m = visualization_msgs_msg_dds__Marker_{};
  m.ns_ = const_cast<char*>(tube_ns_.c_str());
  m.action_ = kDeleteAll;
  m.pose_.orientation_.w_ = 1.0;
  setHeader(m, stamp_ns);
  msg_.markers_._buffer = markers_.data();
  msg_.markers_._length = msg_.markers_._maximum = 1;
  msg_.markers_._release = false;
  return msg_;
}

void MarkerBuffers::prepareTracker(const std::vector<std::string>& sensor_ids) {
  sensor_ids_ = sensor_ids;
  tracker_text_.assign(sensor_ids.size(), std::array<char, 96>{});
}

const visualization_msgs_msg_dds__MarkerArray_& MarkerBuffers::fillTracker(int sensor,
                                                                           const Vec3& measured_mm,
                                                                           const Vec3& model_mm,
                                                                           double error_mm, double error_deg,
                                                                           int64_t stamp_ns) {
  const size_t k = static_cast<size_t>(sensor);
  for (size_t i = 0; i < tracker_markers_.size(); ++i) {
    visualization_msgs_msg_dds__Marker_& m = tracker_markers_[i];
    m = visualization_msgs_msg_dds__Marker_{};
    setHeader(m, stamp_ns);
    m.ns_ = const_cast<char*>(tracker_ns_.c_str());
    m.id_ = static_cast<int32_t>(3 * k + i);
    m.action_ = kAdd;
    m.pose_.orientation_.w_ = 1.0;
    m.color_ = {0.85f, 0.28f, 0.06f, 1.0f};  // the browser view's tracker colour
  }
  // The measured sensor position.
  visualization_msgs_msg_dds__Marker_& measured = tracker_markers_[0];
  measured.type_ = kSphere;
  setPose(measured.pose_, measured_mm, Quat::Identity());
  measured.scale_.x_ = measured.scale_.y_ = measured.scale_.z_ = 2.5e-3;
  // The error: model to measured (ARROW with two points: shaft and head
  // diameters, head length in scale).
  visualization_msgs_msg_dds__Marker_& error = tracker_markers_[1];
  error.type_ = kArrow;
  arrow_[0] = rosPoint(model_mm);
  arrow_[1] = rosPoint(measured_mm);
  error.points_._buffer = arrow_.data();
  error.points_._length = error.points_._maximum = 2;
  error.points_._release = false;
  error.scale_.x_ = 0.4e-3;
  error.scale_.y_ = 0.8e-3;
  error.scale_.z_ = 1.0e-3;
  // The error in words, beside the measured position.
  visualization_msgs_msg_dds__Marker_& text = tracker_markers_[2];
  text.type_ = kText;
  setPose(text.pose_, measured_mm + Vec3(0.0, 0.0, 4.0), Quat::Identity());
  text.scale_.z_ = 3e-3;  // TEXT: the height of a capital
  char* label = tracker_text_[k].data();
  std::snprintf(label, tracker_text_[k].size(), "%s: %.2f mm, %.1f deg", sensor_ids_[k].c_str(), error_mm,
                error_deg);
  text.text_ = label;
  tracker_msg_.markers_._buffer = tracker_markers_.data();
  tracker_msg_.markers_._length = tracker_msg_.markers_._maximum =
      static_cast<uint32_t>(tracker_markers_.size());
  tracker_msg_.markers_._release = false;
  return tracker_msg_;
}

std::string tfToJson(const tf2_msgs_msg_dds__TFMessage_& msg, int64_t received_ns) {
  std::ostringstream out;
  out << "{\"transforms\":[";
  for (uint32_t k = 0; k < msg.transforms_._length; ++k) {
    const geometry_msgs_msg_dds__TransformStamped_& t = msg.transforms_._buffer[k];
    out << (k ? "," : "") << "{\"header\":";
    headerJson(out, t.header_);
    out << ",\"child_frame_id\":" << jsonQuoted(t.child_frame_id_) << ",\"translation\":["
        << jsonNumber(t.transform_.translation_.x_) << "," << jsonNumber(t.transform_.translation_.y_) << ","
        << jsonNumber(t.transform_.translation_.z_) << "],\"rotation_xyzw\":["
        << jsonNumber(t.transform_.rotation_.x_) << "," << jsonNumber(t.transform_.rotation_.y_) << ","
        << jsonNumber(t.transform_.rotation_.z_) << "," << jsonNumber(t.transform_.rotation_.w_) << "]}";
  }
  out << "]";
  received(out, received_ns);
  return out.str();
}

std::string markersToJson(const visualization_msgs_msg_dds__MarkerArray_& msg, int64_t received_ns) {
  static const char* kTypes[] = {"ARROW",      "CUBE",      "SPHERE",    "CYLINDER",
                                 "LINE_STRIP", "LINE_LIST", "CUBE_LIST", "SPHERE_LIST",
                                 "POINTS",     "TEXT",      "MESH",      "TRIANGLE_LIST"};
  static const char* kActions[] = {"ADD", "?", "DELETE", "DELETEALL"};
  std::ostringstream out;
  out << "{\"markers\":[";
  for (uint32_t k = 0; k < msg.markers_._length; ++k) {
    const visualization_msgs_msg_dds__Marker_& m = msg.markers_._buffer[k];
    out << (k ? "," : "") << "{\"header\":";
    headerJson(out, m.header_);
    out << ",\"ns\":" << jsonQuoted(m.ns_) << ",\"id\":" << m.id_ << ",\"type\":\""
        << (m.type_ >= 0 && m.type_ < 12 ? kTypes[m.type_] : "?") << "\",\"action\":\""
        << (m.action_ >= 0 && m.action_ < 4 ? kActions[m.action_] : "?") << "\",\"pose\":";
    poseJson(out, m.pose_);
    out << ",\"scale\":[" << jsonNumber(m.scale_.x_) << "," << jsonNumber(m.scale_.y_) << ","
        << jsonNumber(m.scale_.z_) << "],\"color_rgba\":[" << m.color_.r_ << "," << m.color_.g_ << ","
        << m.color_.b_ << "," << m.color_.a_ << "],\"points\":[";
    for (uint32_t p = 0; p < m.points_._length; ++p) {
      if (p) out << ",";
      pointJson(out, m.points_._buffer[p]);
    }
    out << "]";
    if (m.text_ != nullptr && m.text_[0] != '\0') out << ",\"text\":" << jsonQuoted(m.text_);
    out << "}";
  }
  out << "]";
  received(out, received_ns);
  return out.str();
}

std::string pathToJson(const nav_msgs_msg_dds__Path_& msg, int64_t received_ns) {
  std::ostringstream out;
  out << "{\"header\":";
  headerJson(out, msg.header_);
  out << ",\"poses\":[";
  for (uint32_t k = 0; k < msg.poses_._length; ++k) {
    if (k) out << ",";
    poseJson(out, msg.poses_._buffer[k].pose_);
  }
  out << "]";
  received(out, received_ns);
  return out.str();
}

std::string poseStampedToJson(const geometry_msgs_msg_dds__PoseStamped_& msg, int64_t received_ns) {
  std::ostringstream out;
  out << "{\"header\":";
  headerJson(out, msg.header_);
  out << ",\"pose\":";
  poseJson(out, msg.pose_);
  received(out, received_ns);
  return out.str();
}

}  // namespace ccr::dds
