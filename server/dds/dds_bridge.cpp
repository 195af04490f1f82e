#include "dds/dds_bridge.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <mutex>
#include <optional>
#include <sstream>
#include <thread>
#include <vector>

#include "ccr/case_io.hpp"
#include "ccr/solver.hpp"
#include "ccr/tracker.hpp"
#include "ccr/warm_then_cold.hpp"
#include "ccr_dds/dds_convert.hpp"
#include "ccr_dds/dds_topics.hpp"
#include "dds/dds_igtl.hpp"
#include "dds/dds_igtl_out.hpp"
#include "dds/dds_ros_publisher.hpp"
#include "engine/systems.hpp"

namespace ccr::server {
namespace {

using Clock = std::chrono::steady_clock;

void log(const std::string& line) { std::cerr << "ccrd: dds: " << line << std::endl; }

int64_t steadyNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count();
}

/// The newest accepted input of one robot.
struct RobotSlot {
  Actuation q;
  int64_t source_ns = 0;
  uint64_t sequence = 0;
  int64_t arrival_steady_ns = 0;
  bool has = false;      ///< ever received since ccrd started
  bool pending = false;  ///< not yet used by a solve
  dds_instance_handle_t writer = 0;
  bool writer_lost = false;
};

struct Sensor {
  std::string id;
  int robot = 0;
  Transform on_tip;         ///< the sensor's pose in the tip frame: the case's mount, else the config's
  Transform config_on_tip;  ///< the dds config's position_mm / orientation_wxyz
};

/// One solved tip per robot at an actuation time: the history the tracker
/// comparison interpolates in.
struct TipRecord {
  int64_t t_ns = 0;
  std::vector<PoseResult> tips;
  std::vector<Actuation> q;  ///< the actuation solved, per robot: what a recording pairs the tracker with
};

/// A tracker sample waiting for its comparison.
struct TrackerSample {
  int system = 0;
  int sensor = 0;
  Vec3 position_mm;
  Quat orientation;
  int64_t t_ns = 0;
  uint64_t sequence = 0;
  int64_t arrival_steady_ns = 0;
};

/// A burst of bad samples is logged once, when it starts; its length when it ends.
struct BurstLog {
  bool active = false;
  uint64_t suppressed = 0;
  void bad(const std::string& what, const std::string& message) {
    if (!active) {
      log(what + ": " + message + " (further ones counted, not logged, until a good sample)");
      active = true;
      suppressed = 0;
    } else {
      ++suppressed;
    }
  }
  void good(const std::string& what) {
    if (active && suppressed > 0)
      log(what + ": " + std::to_string(suppressed + 1) + " bad samples in that burst");
    active = false;
  }
};

struct Counters {
  std::atomic<uint64_t> received{0}, rejected{0}, solved{0}, superseded{0}, consumed{0}, published{0},
      not_converged{0}, went_cold{0}, tracker_received{0}, tracker_dropouts{0}, tracker_unmatched{0},
      errors_published{0};
};

constexpr size_t kTipHistory = 512;              // solved tips kept (0.5 s at 1 kHz)
constexpr size_t kTrackerQueue = 256;            // tracker samples between the listener and the worker
constexpr int64_t kTrackerWaitNs = 500'000'000;  // a tracker sample waits this long for shapes after it

/// The tracker frame a case states (its registration), none when it states none.
std::optional<Transform> statedRegistration(const TrackerSetupSpec& tracker) {
  if (!tracker.registration) return std::nullopt;
  return trackerRegistration(tracker);
}

}  // namespace

struct LiveSystem {
  std::string id;
  std::shared_ptr<const SystemEntry> entry;
  const System& system() const { return *entry->system; }
  std::vector<std::string> driver_ids;  ///< per robot
  std::vector<Sensor> sensors;
  /// The tracker frame in the world (the case's tracker registration):
  /// tracker poses arrive in the tracker's frame, the model is in the world.
  /// Written by the worker holding Impl::mutex (read by the listeners under it).
  Transform world_from_tracker;

  // --- input, guarded by Impl::mutex ---
  std::vector<RobotSlot> slots;
  std::vector<Actuation> joint_q;  ///< JointState scratch: each robot's last value, then the joints applied
  std::vector<char> joint_touched;
  BurstLog reject_log;
  std::string last_problem;
  Counters counters;

  // --- the worker's alone ---
  Workspace ws;
  SolveOptions options;
  SolverState live;  ///< the last converged live solution: the next warm seed
  std::vector<Actuation> q;
  std::vector<RobotSlot> used;  ///< the inputs of the solve being published
  uint64_t shape_sequence = 0;
  std::vector<TipRecord> history;  ///< ring of kTipHistory
  size_t history_next = 0, history_size = 0;
  ccr_BridgeState state = ccr_NO_INPUT;
  std::string state_reason;
  dds::ShapeBuffers shape_out;
  dds::RosPathBuffers ros_out;
  LiveSample record;     ///< the matched sample handed to the recordings (sized once)
  int index = -1;        ///< its index in Impl::systems
  int ros_index = -1;    ///< its index in Impl::ros_scene
  IgtlShape igtl_shape;  ///< what --igtl-out senders are offered (the worker's scratch)
  /// The versions this system was before: kept alive, as the --igtl-out
  /// senders name robots and objects from the description they were given
  /// at start (a new version keeps the robot count; calibration keeps the
  /// names).
  std::vector<std::shared_ptr<const SystemEntry>> earlier_versions;

  // --- ROS 2 entities of this system ---
  std::vector<std::unique_ptr<dds::Topic>> ros_topics;
  std::vector<dds::Writer<nav_msgs_msg_dds__Path_>> path_writers;
  dds::Writer<geometry_msgs_msg_dds__PoseStamped_> tip_writer;
  dds::Reader<sensor_msgs_msg_dds__JointState_> joint_reader;

  explicit LiveSystem(std::shared_ptr<const SystemEntry> e) : entry(std::move(e)), ws(*entry->system) {}
};

struct DdsBridge::Impl {
  ccrd::DdsConfig config;
  SystemRegistry& registry;
  /// registry.generation() when the systems were last looked up: a replaced
  /// system (an applied calibration) is taken up when it moves.
  uint64_t registry_generation = 0;
  int64_t stale_after_ns = 0;

  std::mutex mutex;
  std::condition_variable wake;
  bool dirty = false;
  bool stop = false;
  std::vector<TrackerSample> tracker_queue;  ///< bounded (kTrackerQueue), guarded by mutex
  std::atomic<uint64_t> unknown_ids{0};
  BurstLog unknown_log;

  // Declared before the DDS entities: destroyed after them, so that no
  // listener can run on a destroyed system.
  std::vector<std::unique_ptr<LiveSystem>> systems;
  struct DriverId {
    std::string id;
    int system, robot;
  };
  std::vector<DriverId> driver_ids;
  struct SensorId {
    std::string id;
    int system, sensor;
  };
  std::vector<SensorId> sensor_ids;

  std::unique_ptr<dds::Participant> participant;
  std::unique_ptr<dds::Topic> actuator_topic, tracker_topic, shape_topic, error_topic, status_topic;
  dds::Writer<ccr_SolvedShape> shape_writer;
  dds::Writer<ccr_ModelError> error_writer;
  dds::Writer<ccr_BridgeStatus> status_writer;
  dds::Reader<ccr_ActuatorState> actuator_reader;
  dds::Reader<ccr_TrackerPose> tracker_reader;

  std::unique_ptr<RosScenePublisher> ros_scene;  ///< TF and markers, with ros2 on

  std::vector<std::unique_ptr<IgtlShapeSender>> igtl_out;  ///< --igtl-out, one per address

  std::thread worker;
  std::unique_ptr<IgtlTrackerClient> igtl;
  std::atomic<BridgeListener*> listener{nullptr};  ///< ccrd's web view, if any
  LiveRecordings* recordings = nullptr;            ///< matched samples for Calibrate / --record, if any

  Impl(const ccrd::Config& full, SystemRegistry& registry, LiveRecordings* recordings);
  ~Impl();
  void resolveSystems(SystemRegistry& registry);
  void startDds();

  // Cyclone's receive threads.
  void onActuators();
  void onJointStates(int system);
  void onTrackers();
  /// One tracker sample from DDS or OpenIGTLink; caller holds mutex. True if queued.
  bool acceptTracker(const char* sensor_id, const Vec3& p, const Quat& o, bool visible, int64_t t_ns,
                     uint64_t sequence, const char* source);
  void onWriterLost(dds_instance_handle_t writer);
  /// Validates q for robot `robot` of `sys`; empty when good. Caller holds mutex.
  std::string checkInput(const LiveSystem& sys, int robot, const Actuation& q) const;
  void accept(LiveSystem& sys, int robot, const Actuation& q, int64_t source_ns, uint64_t sequence,
              dds_instance_handle_t writer);
  void reject(LiveSystem& sys, const std::string& message);

  // The worker.
  void run();
  ccr_BridgeState evaluate(LiveSystem& sys, int64_t now, std::string* reason) const;
  void solveAndPublish(LiveSystem& sys);
  void compareTracker(const TrackerSample& sample, int64_t now_steady, std::vector<TrackerSample>& keep);
  void publishStatus(LiveSystem& sys);
  /// Takes up the registry's newest version of every bridged system; the
  /// worker, holding mutex.
  void followRegistry();
  /// The registered case's tracker registration and sensor mounts into sys.
  void applyCaseTracker(LiveSystem& sys) const;
};

namespace {

std::string readCycloneConfig(const std::string& path) {
  if (!std::filesystem::exists(path)) throw ConfigError("dds.cyclone_config " + path + ": no such file");
  return "file://" + std::filesystem::absolute(path).string();
}

}  // namespace

DdsBridge::Impl::Impl(const ccrd::Config& full, SystemRegistry& reg, LiveRecordings* rec)
    : config(full.dds()), registry(reg), recordings(rec) {
  stale_after_ns = int64_t{config.stale_after_ms()} * 1'000'000;
  registry_generation = registry.generation();
  resolveSystems(registry);
  startDds();
  if (config.igtl_out_size() > 0) {
    std::vector<std::pair<std::string, const System*>> out_systems;
    for (const auto& sys : systems) {
      const std::string problem = igtlNameProblem(sys->id, sys->system());
      if (!problem.empty()) throw ConfigError("--igtl-out: " + problem);
      out_systems.emplace_back(sys->id, &sys->system());
    }
    for (const std::string& address : config.igtl_out()) {
      std::string host;
      int port = 0;
      if (!splitHostPort(address, &host, &port))
        throw ConfigError("--igtl-out: \"" + address + "\" is not HOST:PORT with a port in 1..65535");
      igtl_out.push_back(std::make_unique<IgtlShapeSender>(host, port, config.igtl_out_rate_hz(), out_systems,
                                                           [](const std::string& line) { log(line); }));
    }
  }
  worker = std::thread([this] { run(); });
  if (!config.igtl().empty()) {
    const std::string& address = config.igtl();
    const size_t colon = address.rfind(':');
    const int port = std::atoi(address.c_str() + colon + 1);
    if (port <= 0 || port > 65535) throw ConfigError("--igtl: \"" + address + "\" has no valid port");
    uint64_t igtl_sequence = 0;
    igtl = std::make_unique<IgtlTrackerClient>(
        address.substr(0, colon), port,
        [this, igtl_sequence](const std::string& device, const Vec3& p, const Quat& o, int64_t t_ns) mutable {
          bool queued;
          {
            std::lock_guard<std::mutex> lock(mutex);
            queued =
                acceptTracker(device.c_str(), p, o, true, t_ns, ++igtl_sequence, "OpenIGTLink TRANSFORM");
          }
          if (queued) wake.notify_one();
        },
        [](const std::string& line) { log(line); });
  }
}

DdsBridge::Impl::~Impl() {
  igtl.reset();  // its sink uses everything below
  {
    std::lock_guard<std::mutex> lock(mutex);
    stop = true;
  }
  wake.notify_all();
  if (worker.joinable()) worker.join();
  igtl_out.clear();  // after the worker, its only caller
  // Let reliable readers have the last shapes and states before the writers go.
  if (shape_writer) shape_writer.waitForAcks(DDS_MSECS(200));
  if (status_writer) status_writer.waitForAcks(DDS_MSECS(200));
  // Readers (and their listeners) first, then everything else with the participant.
  actuator_reader = {};
  tracker_reader = {};
  for (auto& s : systems) s->joint_reader = {};
  ros_scene.reset();  // its last markers (a DELETEALL) while the participant is there
  for (auto& s : systems) {
    s->path_writers.clear();
    s->tip_writer = {};
    s->ros_topics.clear();
  }
  shape_writer = {};
  error_writer = {};
  status_writer = {};
  actuator_topic.reset();
  tracker_topic.reset();
  shape_topic.reset();
  error_topic.reset();
  status_topic.reset();
  participant.reset();
}

void DdsBridge::Impl::resolveSystems(SystemRegistry& registry) {
  auto addDriver = [&](const std::string& id, int system, int robot, const std::string& at) {
    if (id.empty()) throw ConfigError(at + ".driver_id: must not be empty");
    for (const DriverId& d : driver_ids)
      if (d.id == id) throw ConfigError(at + ".driver_id: \"" + id + "\" is already mapped");
    driver_ids.push_back({id, system, robot});
  };
  auto makeSystem = [&](const std::string& id, const std::string& at) {
    std::shared_ptr<const SystemEntry> entry = registry.find(id);
    if (!entry) throw ConfigError(at + ".system: \"" + id + "\" is not a registered system");
    for (const auto& s : systems)
      if (s->id == id) throw ConfigError(at + ".system: \"" + id + "\" appears twice");
    auto sys = std::make_unique<LiveSystem>(entry);
    sys->id = id;
    sys->options = entry->spec.solver;
    const size_t robots = sys->system().robots().size();
    sys->slots.resize(robots);
    sys->used.resize(robots);
    sys->joint_q.resize(robots);
    sys->joint_touched.resize(robots);
    sys->driver_ids.resize(robots);
    sys->q = sys->system().nominalActuation();
    for (size_t r = 0; r < robots; ++r) sys->slots[r].q = sys->q[r];
    sys->history.resize(kTipHistory);
    for (TipRecord& t : sys->history) {
      t.tips.resize(robots);
      t.q.resize(robots);
    }
    sys->record.actuation.resize(robots);
    return sys;
  };

  if (config.systems_size() == 0) {
    auto sys = makeSystem("default", "dds.systems(default)");
    for (size_t r = 0; r < sys->slots.size(); ++r) {
      sys->driver_ids[r] = sys->system().robots()[r].name;
      addDriver(sys->driver_ids[r], 0, static_cast<int>(r), "dds.systems(default)");
    }
    systems.push_back(std::move(sys));
    return;
  }
  for (int i = 0; i < config.systems_size(); ++i) {
    const ccrd::DdsSystem& spec = config.systems(i);
    const std::string at = "dds.systems[" + std::to_string(i) + "]";
    if (!spec.case_file().empty() && !registry.find(spec.system())) {
      try {
        SystemRegistry::Outcome outcome;
        registry.registerSystem(spec.system(), loadCaseFile(spec.case_file()), false, &outcome);
        if (outcome != SystemRegistry::Outcome::kRegistered &&
            outcome != SystemRegistry::Outcome::kAlreadyRegistered)
          throw ConfigError(
              at + ".case_file " + spec.case_file() + ": cannot register it as \"" + spec.system() + "\" (" +
              (outcome == SystemRegistry::Outcome::kBadId
                   ? "the id " + rosNameProblem(spec.system()) + ": it names ROS 2 topics and TF frames"
                   : std::string("id taken or registry full")) +
              ")");
      } catch (const InvalidInput& e) {
        throw ConfigError(at + ".case_file " + spec.case_file() + ": " + e.what());
      }
    }
    auto sys = makeSystem(spec.system(), at);
    const System& system = sys->system();
    if (spec.robots_size() == 0) {
      // No robot map: driver ids are the robot names.
      for (size_t r = 0; r < sys->slots.size(); ++r) {
        sys->driver_ids[r] = system.robots()[r].name;
        addDriver(sys->driver_ids[r], i, static_cast<int>(r), at + ".robots");
      }
    } else {
      for (int j = 0; j < spec.robots_size(); ++j) {
        const std::string rat = at + ".robots[" + std::to_string(j) + "]";
        const int r = system.robotIndex(spec.robots(j).robot());
        if (r < 0)
          throw ConfigError(rat + ".robot: \"" + spec.robots(j).robot() + "\" is not a robot of " +
                            spec.system());
        if (!sys->driver_ids[r].empty())
          throw ConfigError(rat + ".robot: \"" + spec.robots(j).robot() + "\" is mapped twice");
        sys->driver_ids[r] = spec.robots(j).driver_id();
        addDriver(spec.robots(j).driver_id(), i, r, rat);
      }
      for (size_t r = 0; r < sys->driver_ids.size(); ++r)
        if (sys->driver_ids[r].empty())
          throw ConfigError(at + ".robots: robot \"" + system.robots()[r].name +
                            "\" has no driver_id (every robot needs one)");
    }
    for (int j = 0; j < spec.sensors_size(); ++j) {
      const ccrd::DdsSensor& s = spec.sensors(j);
      const std::string sat = at + ".sensors[" + std::to_string(j) + "]";
      if (s.sensor_id().empty()) throw ConfigError(sat + ".sensor_id: must not be empty");
      for (const SensorId& other : sensor_ids)
        if (other.id == s.sensor_id())
          throw ConfigError(sat + ".sensor_id: \"" + s.sensor_id() + "\" is already mapped");
      Sensor sensor;
      sensor.id = s.sensor_id();
      sensor.robot = s.robot().empty() ? 0 : system.robotIndex(s.robot());
      if (sensor.robot < 0)
        throw ConfigError(sat + ".robot: \"" + s.robot() + "\" is not a robot of " + spec.system());
      if (s.position_mm_size() == 3)
        sensor.config_on_tip.p = Vec3(s.position_mm(0), s.position_mm(1), s.position_mm(2));
      if (s.orientation_wxyz_size() == 4) {
        Quat q(s.orientation_wxyz(0), s.orientation_wxyz(1), s.orientation_wxyz(2), s.orientation_wxyz(3));
        if (!(q.norm() > 1e-9)) throw ConfigError(sat + ".orientation_wxyz: must not be zero");
        sensor.config_on_tip.R = q.normalized().toRotationMatrix();
      }
      sensor.on_tip = sensor.config_on_tip;
      if (recordings != nullptr)
        recordings->setConfigMount(sys->id, sys->system().robots()[sensor.robot].name, sensor.config_on_tip);
      sensor_ids.push_back({sensor.id, i, static_cast<int>(sys->sensors.size())});
      sys->sensors.push_back(sensor);
    }
    applyCaseTracker(*sys);
    systems.push_back(std::move(sys));
  }
}

void DdsBridge::Impl::startDds() {
  if (config.ros2()) {
    // The fixed frame is a ROS name: tokens separated by '/', no leading '/'
    // (tf2 refuses one).
    const std::string& frame = config.frame_id();
    size_t start = 0;
    while (true) {
      const size_t slash = frame.find('/', start);
      const std::string token =
          frame.substr(start, slash == std::string::npos ? std::string::npos : slash - start);
      const std::string problem = rosNameProblem(token);
      if (!problem.empty())
        throw ConfigError("dds.frame_id: \"" + frame + "\" is no ROS frame name (token \"" + token + "\" " +
                          problem + ")");
      if (slash == std::string::npos) break;
      start = slash + 1;
    }
  }
  const dds_domainid_t domain = static_cast<dds_domainid_t>(config.domain());
  if (!config.cyclone_config().empty()) {
    const std::string uri = readCycloneConfig(config.cyclone_config());
    const dds_entity_t d = dds_create_domain(domain, uri.c_str());
    if (d < 0)
      throw ConfigError("dds.cyclone_config " + config.cyclone_config() + ": Cyclone refused it (" +
                        dds_strretcode(d) + ")");
  }
  participant = std::make_unique<dds::Participant>(domain);
  const dds::Participant& p = *participant;
  actuator_topic = std::make_unique<dds::Topic>(p, ccr_ActuatorState_desc, dds::kActuatorTopic);
  tracker_topic = std::make_unique<dds::Topic>(p, ccr_TrackerPose_desc, dds::kTrackerTopic);
  shape_topic = std::make_unique<dds::Topic>(p, ccr_SolvedShape_desc, dds::kShapeTopic);
  error_topic = std::make_unique<dds::Topic>(p, ccr_ModelError_desc, dds::kErrorTopic);
  status_topic = std::make_unique<dds::Topic>(p, ccr_BridgeStatus_desc, dds::kStatusTopic);
  shape_writer = dds::Writer<ccr_SolvedShape>(p, *shape_topic, dds::shapeQos());
  error_writer = dds::Writer<ccr_ModelError>(p, *error_topic, dds::errorQos());
  status_writer = dds::Writer<ccr_BridgeStatus>(p, *status_topic, dds::statusQos());

  if (config.ros2() && (config.tf() || config.markers())) {
    RosSceneOptions scene;
    scene.frame_id = config.frame_id();
    scene.tf = config.tf();
    scene.markers = config.markers();
    scene.stations = config.tf_stations();
    scene.shape_points = config.shape_points();
    ros_scene = std::make_unique<RosScenePublisher>(p, scene);
  }
  for (size_t i = 0; i < systems.size(); ++i) {
    LiveSystem& sys = *systems[i];
    sys.index = static_cast<int>(i);
    sys.shape_out.prepare(sys.system(), sys.id, config.shape_points());
    if (!config.ros2()) continue;
    if (ros_scene) {
      std::vector<std::string> sensor_ids;
      for (const Sensor& sensor : sys.sensors) sensor_ids.push_back(sensor.id);
      sys.ros_index =
          ros_scene->addSystem(sys.id, sys.system(), sensor_ids, statedRegistration(sys.entry->spec.tracker));
    }
    sys.ros_out.prepare(sys.system(), config.frame_id(), config.shape_points());
    for (const Robot& robot : sys.system().robots()) {
      sys.ros_topics.push_back(std::make_unique<dds::Topic>(p, nav_msgs_msg_dds__Path__desc,
                                                            dds::rosPathTopic(sys.id, robot.name)));
      sys.path_writers.emplace_back(p, *sys.ros_topics.back(), dds::ros2Qos());
    }
    sys.ros_topics.push_back(
        std::make_unique<dds::Topic>(p, geometry_msgs_msg_dds__PoseStamped__desc, dds::rosTipTopic(sys.id)));
    sys.tip_writer =
        dds::Writer<geometry_msgs_msg_dds__PoseStamped_>(p, *sys.ros_topics.back(), dds::ros2Qos());
    sys.ros_topics.push_back(std::make_unique<dds::Topic>(p, sensor_msgs_msg_dds__JointState__desc,
                                                          dds::rosJointStateTopic(sys.id)));
    sys.joint_reader =
        dds::Reader<sensor_msgs_msg_dds__JointState_>(p, *sys.ros_topics.back(), dds::ros2Qos());
  }
  if (ros_scene) ros_scene->start(dds::nowNs());
  // Listeners last: everything they touch exists.
  actuator_reader = dds::Reader<ccr_ActuatorState>(p, *actuator_topic, dds::actuatorQos());
  tracker_reader = dds::Reader<ccr_TrackerPose>(p, *tracker_topic, dds::trackerQos());
  actuator_reader.listen([this] { onActuators(); }, [this](dds_instance_handle_t w) { onWriterLost(w); });
  tracker_reader.listen([this] { onTrackers(); });
  for (size_t i = 0; i < systems.size(); ++i)
    if (config.ros2())
      systems[i]->joint_reader.listen([this, i] { onJointStates(static_cast<int>(i)); },
                                      [this](dds_instance_handle_t w) { onWriterLost(w); });
}

// ---- receive side (Cyclone's threads): validate, keep the newest, wake ----

std::string DdsBridge::Impl::checkInput(const LiveSystem& sys, int robot, const Actuation& q) const {
  const Robot& r = sys.system().robots()[robot];
  auto check = [&](const char* field, double value, const Range& range) -> std::string {
    std::ostringstream m;
    m.precision(10);
    if (!std::isfinite(value)) {
      m << field << ": " << value << " is not finite";
    } else if (value < range.lo) {
      m << field << ": " << value << " is below " << range.lo;
    } else if (value > range.hi) {
      m << field << ": " << value << " is above " << range.hi;
    } else {
      return {};
    }
    return m.str();
  };
  std::string problem = check("insertion_mm", q.insertion_mm, r.limits.insertion_mm);
  if (problem.empty()) problem = check("rotation_rad", q.rotation_rad, r.limits.rotation_rad);
  if (problem.empty()) problem = check("curvature_per_mm", q.curvature_per_mm, r.limits.curvature_per_mm);
  if (!problem.empty())
    return sys.id + " robot " + r.name + " (driver id \"" + sys.driver_ids[robot] + "\"): " + problem;
  return {};
}

void DdsBridge::Impl::accept(LiveSystem& sys, int robot, const Actuation& q, int64_t source_ns,
                             uint64_t sequence, dds_instance_handle_t writer) {
  RobotSlot& slot = sys.slots[robot];
  if (slot.pending) sys.counters.superseded.fetch_add(1, std::memory_order_relaxed);
  slot.q = q;
  slot.source_ns = source_ns;
  slot.sequence = sequence;
  slot.arrival_steady_ns = steadyNs();
  slot.has = true;
  slot.pending = true;
  slot.writer = writer;
  slot.writer_lost = false;
  sys.reject_log.good(sys.id);
  dirty = true;
}

void DdsBridge::Impl::reject(LiveSystem& sys, const std::string& message) {
  sys.counters.rejected.fetch_add(1, std::memory_order_relaxed);
  sys.last_problem = message;
  sys.reject_log.bad(sys.id + ": rejected", message);
  dirty = true;  // the status shows it
}

void DdsBridge::Impl::onActuators() {
  bool any = false;
  {
    std::lock_guard<std::mutex> lock(mutex);
    actuator_reader.takeEach(
        [&](const ccr_ActuatorState& s, const dds_sample_info_t& info) {
          const DriverId* d = nullptr;
          for (const DriverId& candidate : driver_ids)
            if (s.robot_id != nullptr && std::strcmp(candidate.id.c_str(), s.robot_id) == 0) {
              d = &candidate;
              break;
            }
          if (d == nullptr) {
            unknown_ids.fetch_add(1, std::memory_order_relaxed);
            unknown_log.bad("ignored", std::string("ActuatorState from robot_id \"") +
                                           (s.robot_id ? s.robot_id : "") +
                                           "\", which the config does not map");
            return;
          }
          unknown_log.active = false;
          LiveSystem& sys = *systems[d->system];
          sys.counters.received.fetch_add(1, std::memory_order_relaxed);
          const Actuation q{s.insertion_mm, s.rotation_rad, s.curvature_per_mm};
          const std::string problem = checkInput(sys, d->robot, q);
          if (!problem.empty()) {
            reject(sys, problem);
            return;
          }
          accept(sys, d->robot, q, s.source_timestamp_ns, s.sequence_number, info.publication_handle);
          any = true;
        },
        1 << 20);
  }
  if (any) wake.notify_one();
}

void DdsBridge::Impl::onJointStates(int index) {
  LiveSystem& sys = *systems[index];
  bool any = false;
  {
    std::lock_guard<std::mutex> lock(mutex);
    sys.joint_reader.takeEach(
        [&](const sensor_msgs_msg_dds__JointState_& js, const dds_sample_info_t& info) {
          sys.counters.received.fetch_add(1, std::memory_order_relaxed);
          if (js.position_._length < js.name_._length) {
            reject(sys, sys.id + " JointState: position has " + std::to_string(js.position_._length) +
                            " entries for " + std::to_string(js.name_._length) + " names");
            return;
          }
          const size_t robots = sys.slots.size();
          // Start from each robot's last value (the nominal actuation before any).
          std::vector<Actuation>& q = sys.joint_q;
          std::vector<char>& touched = sys.joint_touched;
          for (size_t r = 0; r < robots; ++r) {
            q[r] = sys.slots[r].q;
            touched[r] = 0;
          }
          for (uint32_t k = 0; k < js.name_._length; ++k) {
            const dds::JointName joint = dds::parseJointName(sys.system(), js.name_._buffer[k]);
            if (joint.robot < 0) {
              unknown_ids.fetch_add(1, std::memory_order_relaxed);
              reject(sys, sys.id + " JointState: name[" + std::to_string(k) + "] \"" +
                              (js.name_._buffer[k] ? js.name_._buffer[k] : "") +
                              "\" is not <robot>/insertion|rotation|knob_curvature of this system");
              return;
            }
            dds::applyJoint(q[joint.robot], joint.input, js.position_._buffer[k]);
            touched[joint.robot] = 1;
          }
          for (size_t r = 0; r < robots; ++r) {
            if (!touched[r]) continue;
            const std::string problem = checkInput(sys, static_cast<int>(r), q[r]);
            if (!problem.empty()) {
              reject(sys, problem + " (JointState, SI units converted)");
              return;
            }
          }
          const int64_t stamp = int64_t{js.header_.stamp_.sec_} * 1'000'000'000 + js.header_.stamp_.nanosec_;
          for (size_t r = 0; r < robots; ++r)
            if (touched[r]) accept(sys, static_cast<int>(r), q[r], stamp, 0, info.publication_handle);
          any = true;
        },
        1 << 20);
  }
  if (any) wake.notify_one();
}

void DdsBridge::Impl::onWriterLost(dds_instance_handle_t writer) {
  {
    std::lock_guard<std::mutex> lock(mutex);
    for (auto& sys : systems)
      for (RobotSlot& slot : sys->slots)
        if (slot.writer == writer) slot.writer_lost = true;
    dirty = true;
  }
  wake.notify_one();
}

bool DdsBridge::Impl::acceptTracker(const char* sensor_id, const Vec3& p, const Quat& o, bool visible,
                                    int64_t t_ns, uint64_t sequence, const char* source) {
  const SensorId* id = nullptr;
  for (const SensorId& candidate : sensor_ids)
    if (sensor_id != nullptr && std::strcmp(candidate.id.c_str(), sensor_id) == 0) {
      id = &candidate;
      break;
    }
  if (id == nullptr) {
    unknown_ids.fetch_add(1, std::memory_order_relaxed);
    unknown_log.bad("ignored", std::string(source) + " from sensor \"" + (sensor_id ? sensor_id : "") +
                                   "\", which the config does not map");
    return false;
  }
  LiveSystem& sys = *systems[id->system];
  sys.counters.tracker_received.fetch_add(1, std::memory_order_relaxed);
  if (!visible) {
    // A dropout: no comparison, and nothing else changes.
    sys.counters.tracker_dropouts.fetch_add(1, std::memory_order_relaxed);
    return false;
  }
  if (!p.allFinite() || !o.coeffs().allFinite() || !(o.norm() > 0.5 && o.norm() < 1.5)) {
    reject(sys, sys.id + " " + source + " " + id->id +
                    ": position_mm or orientation_wxyz not finite / not a unit quaternion");
    return false;
  }
  if (tracker_queue.size() >= kTrackerQueue) {
    // The worker is far behind: the oldest goes (counted as unmatched).
    tracker_queue.erase(tracker_queue.begin());
    sys.counters.tracker_unmatched.fetch_add(1, std::memory_order_relaxed);
  }
  tracker_queue.push_back({id->system, id->sensor, p, o.normalized(), t_ns, sequence, steadyNs()});
  if (BridgeListener* l = listener.load(std::memory_order_acquire)) {
    // The view draws it beside the model: in the world frame.
    const Transform& w = sys.world_from_tracker;
    l->trackerPose(sys.id, id->id, w.R * p + w.p, Quat(w.R * o.normalized().toRotationMatrix()), t_ns);
  }
  return true;
}

void DdsBridge::Impl::onTrackers() {
  bool any = false;
  {
    std::lock_guard<std::mutex> lock(mutex);
    tracker_reader.takeEach(
        [&](const ccr_TrackerPose& s, const dds_sample_info_t&) {
          const Vec3 p(s.position_mm[0], s.position_mm[1], s.position_mm[2]);
          const Quat o(s.orientation_wxyz[0], s.orientation_wxyz[1], s.orientation_wxyz[2],
                       s.orientation_wxyz[3]);
          any =
              acceptTracker(s.sensor_id, p, o, s.visible, s.timestamp_ns, s.sequence_number, "TrackerPose") ||
              any;
        },
        1 << 20);
  }
  if (any) wake.notify_one();
}

// ---- the worker ----

ccr_BridgeState DdsBridge::Impl::evaluate(LiveSystem& sys, int64_t now, std::string* reason) const {
  for (size_t r = 0; r < sys.slots.size(); ++r) {
    const RobotSlot& slot = sys.slots[r];
    const std::string& name = sys.system().robots()[r].name;
    if (!slot.has) {
      *reason = "no sample yet from robot " + name + " (driver id \"" + sys.driver_ids[r] + "\")";
      return ccr_NO_INPUT;
    }
  }
  for (size_t r = 0; r < sys.slots.size(); ++r) {
    const RobotSlot& slot = sys.slots[r];
    const std::string& name = sys.system().robots()[r].name;
    if (slot.writer_lost) {
      *reason = "the driver of robot " + name + " went away (liveliness lost)";
      return ccr_STALE;
    }
    if (now - slot.arrival_steady_ns > stale_after_ns) {
      *reason =
          "no sample from robot " + name + " for over " + std::to_string(config.stale_after_ms()) + " ms";
      return ccr_STALE;
    }
  }
  reason->clear();
  return ccr_RUNNING;
}

void DdsBridge::Impl::run() {
  const int64_t status_period_ns = int64_t{config.status_period_ms()} * 1'000'000;
  const int64_t coalesce_ns = int64_t{config.coalesce_us()} * 1000;
  int64_t next_status = 0;
  std::vector<TrackerSample> trackers, waiting;
  trackers.reserve(kTrackerQueue);
  waiting.reserve(kTrackerQueue);
  std::vector<char> changed(systems.size(), 0);
  std::unique_lock<std::mutex> lock(mutex);
  while (!stop) {
    dirty = false;
    if (registry.generation() != registry_generation) followRegistry();
    const int64_t now = steadyNs();
    int64_t wake_at = now + 20'000'000;  // staleness is checked at least every 20 ms
    for (size_t i = 0; i < systems.size(); ++i) {
      LiveSystem& sys = *systems[i];
      std::string reason;
      const ccr_BridgeState state = evaluate(sys, now, &reason);
      if (state != sys.state) {
        log(sys.id + ": " +
            (state == ccr_RUNNING ? "RUNNING"
             : state == ccr_STALE ? "STALE"
                                  : "NO_INPUT") +
            (reason.empty() ? "" : " (" + reason + ")"));
        sys.state = state;
        if (!reason.empty()) sys.last_problem = reason;
        changed[i] = 1;
      }
      if (state != ccr_RUNNING) continue;
      bool all_pending = true, any_pending = false;
      int64_t oldest_pending = now;
      for (const RobotSlot& slot : sys.slots) {
        all_pending = all_pending && slot.pending;
        if (slot.pending) {
          any_pending = true;
          oldest_pending = std::min(oldest_pending, slot.arrival_steady_ns);
        }
      }
      if (!any_pending) continue;
      if (!all_pending && now - oldest_pending < coalesce_ns) {
        wake_at = std::min(wake_at, oldest_pending + coalesce_ns);
        continue;
      }
      for (size_t r = 0; r < sys.slots.size(); ++r) {
        sys.used[r] = sys.slots[r];
        if (sys.slots[r].pending) sys.counters.consumed.fetch_add(1, std::memory_order_relaxed);
        sys.slots[r].pending = false;
      }
      lock.unlock();
      solveAndPublish(sys);
      lock.lock();
      dirty = true;  // look again at once: input may have come meanwhile
    }
    trackers.swap(tracker_queue);
    const bool status_due = now >= next_status;
    bool any_changed = false;
    for (char c : changed) any_changed = any_changed || c;
    lock.unlock();

    const int64_t now_steady = steadyNs();
    for (const TrackerSample& t : waiting) trackers.push_back(t);
    waiting.clear();
    for (const TrackerSample& t : trackers) compareTracker(t, now_steady, waiting);
    trackers.clear();
    if (!waiting.empty()) wake_at = std::min(wake_at, now_steady + 2'000'000);
    if (status_due || any_changed) {
      for (size_t i = 0; i < systems.size(); ++i)
        if (status_due || changed[i]) publishStatus(*systems[i]);
      std::fill(changed.begin(), changed.end(), 0);
      if (status_due) next_status = now + status_period_ns;
    }
    wake_at = std::min(wake_at, next_status);

    lock.lock();
    if (!dirty && !stop && tracker_queue.empty()) {
      const int64_t wait_ns = std::max<int64_t>(0, wake_at - steadyNs());
      wake.wait_for(lock, std::chrono::nanoseconds(wait_ns));
    }
  }
}

void DdsBridge::Impl::applyCaseTracker(LiveSystem& sys) const {
  // The case states what a calibration fits (and a newer version changes);
  // the dds config's sensor pose stands where the case has no mount.
  const TrackerSetupSpec& tracker = sys.entry->spec.tracker;
  sys.world_from_tracker = trackerRegistration(tracker);
  for (Sensor& sensor : sys.sensors) {
    const std::string& robot = sys.system().robots()[sensor.robot].name;
    sensor.on_tip = tracker.sensorOf(robot) ? sensorMount(tracker, robot) : sensor.config_on_tip;
  }
}

void DdsBridge::Impl::followRegistry() {
  registry_generation = registry.generation();
  for (auto& owned : systems) {
    LiveSystem& sys = *owned;
    std::shared_ptr<const SystemEntry> newest = registry.find(sys.id);
    if (!newest || newest == sys.entry) continue;
    if (newest->system->robots().size() != sys.slots.size()) {
      log(sys.id + ": version " + std::to_string(newest->version) +
          " has another robot count; kept version " + std::to_string(sys.entry->version));
      continue;
    }
    sys.earlier_versions.push_back(std::move(sys.entry));
    sys.entry = std::move(newest);
    sys.ws = Workspace(sys.system());
    sys.options = sys.entry->spec.solver;
    // The last live equilibrium stays the seed (the robot has not moved, and
    // it keeps the branch); the solved tips were the old model's, so the
    // tracker is compared with the new one's only.
    sys.history_size = 0;
    sys.history_next = 0;
    applyCaseTracker(sys);
    sys.shape_out.prepare(sys.system(), sys.id, config.shape_points());
    if (config.ros2()) sys.ros_out.prepare(sys.system(), config.frame_id(), config.shape_points());
    // The TF tree and markers follow: new base and tracker frames on
    // /tf_static, the old markers cleared (they held the old system too).
    if (ros_scene && sys.ros_index >= 0)
      ros_scene->replaceSystem(sys.ros_index, sys.system(), statedRegistration(sys.entry->spec.tracker),
                               dds::nowNs());
    log(sys.id + ": now version " + std::to_string(sys.entry->version) + " (system " + sys.entry->hash + ")");
  }
}

void DdsBridge::Impl::solveAndPublish(LiveSystem& sys) {
  const System& system = sys.system();
  int64_t actuation_ns = 0;
  for (size_t r = 0; r < sys.used.size(); ++r) {
    sys.q[r] = sys.used[r].q;
    actuation_ns = std::max(actuation_ns, sys.used[r].source_ns);
  }
  // Warm from the last converged live solution; cold (the assembly path) if
  // there is none or the warm solve fails.
  const WarmThenCold answer =
      solveWarmThenCold(system, sys.q, sys.options, sys.ws, sys.live.valid() ? &sys.live : nullptr);
  if (answer.went_cold) sys.counters.went_cold.fetch_add(1, std::memory_order_relaxed);
  const SolveSummary& summary = answer.summary;
  sys.counters.solved.fetch_add(1, std::memory_order_relaxed);
  if (summary.converged) {
    sys.ws.saveState(sys.live);
  } else {
    // Published, flagged: subscribers see the model's trouble. Never a seed.
    sys.counters.not_converged.fetch_add(1, std::memory_order_relaxed);
  }
  // The full answer allocates (extractSolution); the solve above does not.
  const Solution solution = extractSolution(system, sys.q, sys.options, sys.ws, config.shape_points());
  for (size_t r = 0; r < sys.used.size(); ++r)
    sys.shape_out.setInput(static_cast<int>(r), {sys.used[r].q, sys.used[r].source_ns, sys.used[r].sequence});
  ccr_SolvedShape& msg = sys.shape_out.fill(solution, summary, actuation_ns, ++sys.shape_sequence);
  msg.published_ns = dds::nowNs();
  if (shape_writer.write(msg) == DDS_RETCODE_OK)
    sys.counters.published.fetch_add(1, std::memory_order_relaxed);
  if (BridgeListener* l = listener.load(std::memory_order_acquire))
    l->solvedShape(msg, solution, sys.entry->version);

  if (config.ros2()) {
    for (size_t r = 0; r < sys.path_writers.size(); ++r)
      sys.path_writers[r].write(sys.ros_out.fillPath(solution, static_cast<int>(r), actuation_ns));
    sys.tip_writer.write(sys.ros_out.fillTip(solution, 0, actuation_ns));
    if (ros_scene) ros_scene->publish(sys.ros_index, sys.q, sys.options, sys.ws, solution, actuation_ns);
  }
  if (!igtl_out.empty()) {
    fillIgtlShape(system, solution, actuation_ns, dds::MarkerBuffers::kDefaultDiameterMm, sys.igtl_shape);
    for (const auto& sender : igtl_out) sender->offer(sys.index, sys.igtl_shape);
  }

  if (summary.converged && !sys.sensors.empty()) {
    TipRecord& record = sys.history[sys.history_next];
    record.t_ns = actuation_ns;
    for (size_t r = 0; r < solution.robots.size(); ++r) {
      record.tips[r] = solution.robots[r].tip;
      record.q[r] = sys.q[r];
    }
    sys.history_next = (sys.history_next + 1) % kTipHistory;
    sys.history_size = std::min(sys.history_size + 1, kTipHistory);
  }
}

void DdsBridge::Impl::compareTracker(const TrackerSample& sample, int64_t now_steady,
                                     std::vector<TrackerSample>& keep) {
  LiveSystem& sys = *systems[sample.system];
  const Sensor& sensor = sys.sensors[sample.sensor];
  // The solved shapes just before and just after the tracker's time.
  const TipRecord* before = nullptr;
  const TipRecord* after = nullptr;
  for (size_t k = 0; k < sys.history_size; ++k) {
    const TipRecord& rec = sys.history[(sys.history_next + kTipHistory - 1 - k) % kTipHistory];
    if (rec.t_ns >= sample.t_ns) {
      if (after == nullptr || rec.t_ns <= after->t_ns) after = &rec;
    } else if (before == nullptr || rec.t_ns > before->t_ns) {
      before = &rec;
      break;  // newest first: the first older one is the nearest
    }
  }
  if (after == nullptr) {
    // No shape at or after its time yet: wait for one, a while.
    if (now_steady - sample.arrival_steady_ns < kTrackerWaitNs && sys.state == ccr_RUNNING)
      keep.push_back(sample);
    else
      sys.counters.tracker_unmatched.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  if (before == nullptr && after->t_ns != sample.t_ns) {
    sys.counters.tracker_unmatched.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  const PoseResult& a = (before ? before : after)->tips[sensor.robot];
  const PoseResult& b = after->tips[sensor.robot];
  double w = 0.0;
  if (before != nullptr && after->t_ns > before->t_ns)
    w = static_cast<double>(sample.t_ns - before->t_ns) / static_cast<double>(after->t_ns - before->t_ns);
  if (before == nullptr) w = 1.0;
  // Position linear, orientation slerp between the two solved tips.
  const Vec3 tip_p = (1.0 - w) * a.position_mm + w * b.position_mm;
  const Quat tip_q = a.orientation.slerp(w, b.orientation);
  const Mat3 tip_R = tip_q.toRotationMatrix();
  const Vec3 model_p = tip_R * sensor.on_tip.p + tip_p;
  const Quat model_q(tip_R * sensor.on_tip.R);
  // The tracker's pose in the model's world frame.
  const Vec3 tracked_p = sys.world_from_tracker.R * sample.position_mm + sys.world_from_tracker.p;
  const Quat tracked_q(sys.world_from_tracker.R * sample.orientation.toRotationMatrix());
  const double position_error = (model_p - tracked_p).norm();
  const double orientation_error = model_q.angularDistance(tracked_q) * 180.0 / M_PI;

  ccr_ModelError msg{};
  msg.sensor_id = const_cast<char*>(sensor.id.c_str());
  msg.system_id = const_cast<char*>(sys.id.c_str());
  msg.robot = const_cast<char*>(sys.system().robots()[sensor.robot].name.c_str());
  msg.position_error_mm = position_error;
  msg.orientation_error_deg = orientation_error;
  for (int k = 0; k < 3; ++k) {
    msg.model_position_mm[k] = model_p[k];
    msg.tracker_position_mm[k] = tracked_p[k];
  }
  msg.tracker_timestamp_ns = sample.t_ns;
  msg.model_before_ns = before ? before->t_ns : after->t_ns;
  msg.model_after_ns = after->t_ns;
  msg.tracker_sequence = sample.sequence;
  if (error_writer.write(msg) == DDS_RETCODE_OK)
    sys.counters.errors_published.fetch_add(1, std::memory_order_relaxed);
  if (BridgeListener* l = listener.load(std::memory_order_acquire)) l->modelError(msg, sys.entry->version);

  if (recordings != nullptr) {
    // The actuation at the tracker's time, interpolated as the tip was; the
    // pose as the tracker gave it (its own frame), which a fit registers.
    LiveSample& rec = sys.record;
    const TipRecord& qa = before ? *before : *after;
    for (size_t r = 0; r < rec.actuation.size(); ++r) {
      const Actuation& x = qa.q[r];
      const Actuation& y = after->q[r];
      rec.actuation[r] = {(1.0 - w) * x.insertion_mm + w * y.insertion_mm,
                          (1.0 - w) * x.rotation_rad + w * y.rotation_rad,
                          (1.0 - w) * x.curvature_per_mm + w * y.curvature_per_mm};
    }
    rec.time_s = static_cast<double>(sample.t_ns) * 1e-9;
    rec.robot.assign(sys.system().robots()[sensor.robot].name);
    rec.position_mm = sample.position_mm;
    rec.orientation = sample.orientation;
    rec.has_orientation = true;
    recordings->add(sys.id, rec);
  }
  // The markers are in the fixed frame: the measured position registered
  // into it, as the error compares it.
  if (ros_scene)
    ros_scene->publishTracker(sys.ros_index, sample.sensor, tracked_p, model_p, position_error,
                              orientation_error, sample.t_ns);
}

void DdsBridge::Impl::publishStatus(LiveSystem& sys) {
  ccr_BridgeStatus msg{};
  std::string problem;
  {
    std::lock_guard<std::mutex> lock(mutex);
    problem = sys.last_problem;
  }
  msg.system_id = const_cast<char*>(sys.id.c_str());
  msg.state = sys.state;
  const Counters& c = sys.counters;
  msg.received = c.received.load();
  msg.rejected = c.rejected.load();
  msg.unknown_ids = unknown_ids.load();
  msg.solved = c.solved.load();
  msg.superseded = c.superseded.load();
  msg.consumed = c.consumed.load();
  msg.published = c.published.load();
  msg.not_converged = c.not_converged.load();
  msg.cold_fallbacks = c.went_cold.load();  // the wire's name, kept for subscribers
  msg.tracker_received = c.tracker_received.load();
  msg.tracker_dropouts = c.tracker_dropouts.load();
  msg.tracker_unmatched = c.tracker_unmatched.load();
  msg.errors_published = c.errors_published.load();
  msg.timestamp_ns = dds::nowNs();
  msg.last_problem = const_cast<char*>(problem.c_str());
  status_writer.write(msg);
  if (BridgeListener* l = listener.load(std::memory_order_acquire)) l->bridgeStatus(msg);
}

DdsBridge::DdsBridge(const ccrd::Config& config, SystemRegistry& registry, LiveRecordings* recordings)
    : impl_(std::make_unique<Impl>(config, registry, recordings)) {}

DdsBridge::~DdsBridge() = default;

void DdsBridge::setListener(BridgeListener* listener) {
  impl_->listener.store(listener, std::memory_order_release);
}

std::vector<std::string> DdsBridge::systemIds() const {
  std::vector<std::string> ids;
  for (const auto& sys : impl_->systems) ids.push_back(sys->id);
  return ids;
}

std::string DdsBridge::describe() const {
  std::ostringstream out;
  out << "DDS bridge on domain " << impl_->config.domain() << ":";
  for (const auto& sys : impl_->systems) {
    out << " " << sys->id << " (drivers";
    for (const std::string& id : sys->driver_ids) out << " " << id;
    if (!sys->sensors.empty()) {
      out << "; sensors";
      for (const Sensor& s : sys->sensors) out << " " << s.id;
    }
    out << ")";
  }
  if (impl_->config.ros2()) out << ", ROS 2 topics under rt/ccr/";
  return out.str();
}

}  // namespace ccr::server
