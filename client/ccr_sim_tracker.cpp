// ccr-sim-tracker: a simulated electromagnetic tracker (NDI Aurora class) on
// one robot's tip. It listens to the drivers' ActuatorState like ccrd does,
// solves the system itself (its own workspace: an independent solve), puts
// the sensor on the tip with a known extra offset (the "perturbation" of the
// model that the bridge's ModelError must report) and Gaussian noise, and
// publishes TrackerPose at the tracker's rate, stamped with the time of the
// actuation it measured.
//
//   ccr-sim-tracker [--dds-domain N] [--rate-hz 40] [--duration-s 10] [--case CASE.json]
//                   [--true-case TRUE.json] [--robot-ids a,b] [--sensor-id tip] [--robot NAME]
//                   [--sensor-position-mm X,Y,Z] [--sensor-orientation-wxyz W,X,Y,Z]
//                   [--perturb-mm X,Y,Z] [--perturb-deg A]
//                   [--noise aurora] [--position-noise-mm S] [--orientation-noise-deg S]
//                   [--noise-mm S] [--noise-deg S]
//                   [--seed N] [--dropout-s FROM:TO] [--igtl-listen PORT [--igtl-port-file FILE]]
//
// --sensor-* is the sensor's pose on the tip as ccrd's config has it;
// --perturb-mm (sensor frame, default 0.5,0,0) and --perturb-deg (about the
// sensor's x axis, default 0) move the simulated sensor away from it, so the
// expected ModelError is |perturb-mm| and perturb-deg.
//
// --true-case: the robot as it really is, a case of the same robots as
// --case (which names the drivers): its stiffnesses, knob mapping, encoder
// zeros and bases are solved, its sensor mount (tracker.sensors, for the
// sensor's robot) puts the sensor on the tip, and its tracker registration
// (tracker.registration: the tracker frame in the world) gives the frame
// the pose is published in, the tracker's own (p_tracker = R^T (p_world - t)).
// The perturbation then defaults to none: the truth is the difference.
//
// Noise, normal and independent per sample: --position-noise-mm S and
// --orientation-noise-deg S are the RMS of the 3-D position error and of the
// rotation angle (split evenly over the three axes); --noise aurora sets
// them to an NDI Aurora 6-DoF sensor's 0.48 mm and 0.30 deg. --noise-mm and
// --noise-deg give the standard deviation per axis instead (default 0.25 mm
// and 0.1 deg per axis when no noise option is given).
// Between --dropout-s FROM and TO (seconds after start) samples go out with
// visible = false.
//
// --igtl-listen PORT: instead of DDS, be an OpenIGTLink server (as PlusServer
// is) on 127.0.0.1:PORT (0: a free port, written to --igtl-port-file) and
// send each sample as a TRANSFORM message named after the sensor id to every
// connected client; nothing is sent during a dropout.
#include <arpa/inet.h>
#include <fcntl.h>
#include <igtlTransformMessage.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <mutex>
#include <random>
#include <thread>

#include "ccr/solver.hpp"
#include "ccr/system.hpp"
#include "ccr/tracker.hpp"
#include "ccr/warm_then_cold.hpp"
#include "ccr_dds/dds_convert.hpp"
#include "ccr_dds/dds_topics.hpp"
#include "dds_tool.hpp"

namespace {

using namespace ccr;

constexpr const char* kUsage =
    "usage: ccr-sim-tracker [--dds-domain N] [--rate-hz 40] [--duration-s 10] [--case CASE.json]\n"
    "                       [--true-case TRUE.json] [--robot-ids a,b] [--sensor-id tip] [--robot NAME]\n"
    "                       [--sensor-position-mm X,Y,Z] [--sensor-orientation-wxyz W,X,Y,Z]\n"
    "                       [--perturb-mm X,Y,Z] [--perturb-deg A]\n"
    "                       [--noise aurora] [--position-noise-mm S] [--orientation-noise-deg S]\n"
    "                       [--noise-mm 0.25] [--noise-deg 0.1]\n"
    "                       [--seed N] [--dropout-s FROM:TO] [--igtl-listen PORT [--igtl-port-file F]]\n"
    "A simulated EM tracker on a robot's tip: solves the system at the drivers' actuation itself,\n"
    "moves the sensor (configured pose on the tip) by the perturbation (sensor frame; about its x\n"
    "axis), adds normal noise, and publishes TrackerPose (ccr/tracker_pose) stamped with the\n"
    "actuation's time; visible = false during the dropout. --igtl-listen: be an OpenIGTLink\n"
    "server on 127.0.0.1:PORT instead (TRANSFORM messages named after the sensor id).\n"
    "--true-case: solve this case (the robot as it really is: stiffness, knob gain and offset,\n"
    "encoder zeros, bases), mount the sensor as its tracker.sensors says and publish in the frame\n"
    "of its tracker.registration (the tracker's own); the perturbation then defaults to none.\n"
    "Noise: --position-noise-mm / --orientation-noise-deg are RMS of the 3-D error and of the angle;\n"
    "--noise aurora is 0.48 mm and 0.30 deg (NDI Aurora 6-DoF); --noise-mm / --noise-deg are per axis\n"
    "(default 0.25 mm, 0.1 deg). --seed N (default 1) makes the noise reproducible.\n";

/// An OpenIGTLink server on the loopback interface only (igtl::ServerSocket
/// binds every interface): the socket is ours, the messages the library's.
class IgtlServer {
 public:
  explicit IgtlServer(int port) {
    listen_fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    const int one = 1;
    ::setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_port = htons(static_cast<uint16_t>(port));
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (listen_fd_ < 0 || ::bind(listen_fd_, reinterpret_cast<sockaddr*>(&address), sizeof address) != 0 ||
        ::listen(listen_fd_, 8) != 0)
      throw std::runtime_error("--igtl-listen " + std::to_string(port) + ": cannot listen on 127.0.0.1");
    ::fcntl(listen_fd_, F_SETFL, O_NONBLOCK);
    socklen_t length = sizeof address;
    ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&address), &length);
    port_ = ntohs(address.sin_port);
  }
  ~IgtlServer() {
    for (int fd : clients_) ::close(fd);
    ::close(listen_fd_);
  }
  int port() const { return port_; }
  /// Accepts whoever is waiting, then sends the message to every client.
  void send(igtl::TransformMessage& message) {
    for (int fd; (fd = ::accept(listen_fd_, nullptr, nullptr)) >= 0;) clients_.push_back(fd);
    for (size_t k = 0; k < clients_.size();) {
      const ssize_t n = ::send(clients_[k], message.GetPackPointer(), message.GetPackSize(), MSG_NOSIGNAL);
      if (n != static_cast<ssize_t>(message.GetPackSize())) {
        ::close(clients_[k]);
        clients_.erase(clients_.begin() + static_cast<long>(k));
      } else {
        ++k;
      }
    }
  }

 private:
  int listen_fd_ = -1;
  int port_ = 0;
  std::vector<int> clients_;
};

Vec3 vectorOption(const cli::CommandLine& line, const std::string& option, const Vec3& fallback) {
  auto text = line.option(option);
  if (!text) return fallback;
  const std::vector<double> v = cli::parseNumbers(option, *text, 3, "X,Y,Z");
  return Vec3(v[0], v[1], v[2]);
}

/// The tracker's noise as standard deviations per axis (position, and the
/// rotation vector of the orientation error).
struct Noise {
  double per_axis_mm = 0.25;
  double per_axis_deg = 0.1;
};

/// NDI's accuracy figures of the Aurora with a 6-DoF sensor (RMS over the
/// measurement volume): of the 3-D position error and of the rotation angle.
constexpr double kAuroraPositionRmsMm = 0.48;
constexpr double kAuroraOrientationRmsDeg = 0.30;

Noise noiseOptions(const cli::CommandLine& line) {
  Noise noise;
  const bool rms =
      line.has("--noise") || line.has("--position-noise-mm") || line.has("--orientation-noise-deg");
  if (rms && (line.has("--noise-mm") || line.has("--noise-deg")))
    throw cli::UsageError{
        "--noise-mm / --noise-deg (per axis) and --noise / --position-noise-mm / --orientation-noise-deg "
        "(RMS): give one kind"};
  if (!rms) {
    noise.per_axis_mm = tool::positiveNumber(line, "--noise-mm", noise.per_axis_mm, true);
    noise.per_axis_deg = tool::positiveNumber(line, "--noise-deg", noise.per_axis_deg, true);
    return noise;
  }
  double position_rms_mm = 0.0, orientation_rms_deg = 0.0;
  if (auto kind = line.option("--noise")) {
    if (*kind != "aurora") throw cli::UsageError{"--noise: \"" + *kind + "\" is not aurora"};
    position_rms_mm = kAuroraPositionRmsMm;
    orientation_rms_deg = kAuroraOrientationRmsDeg;
  }
  position_rms_mm = tool::positiveNumber(line, "--position-noise-mm", position_rms_mm, true);
  orientation_rms_deg = tool::positiveNumber(line, "--orientation-noise-deg", orientation_rms_deg, true);
  // Three independent axes of deviation s give an RMS of sqrt(3) s.
  noise.per_axis_mm = position_rms_mm / std::sqrt(3.0);
  noise.per_axis_deg = orientation_rms_deg / std::sqrt(3.0);
  return noise;
}

/// The true case's tracker: its sensor mount on `robot` replaces the
/// --sensor-* pose, its registration gives the tracker frame in the world.
void trueTracker(const CaseSpec& spec, const std::string& robot, Transform* on_tip,
                 Transform* world_from_tracker) {
  if (spec.tracker.sensorOf(robot)) *on_tip = sensorMount(spec.tracker, robot);
  *world_from_tracker = trackerRegistration(spec.tracker);
}

int run(int argc, char** argv) {
  if (tool::printedHelp(argc, argv, kUsage)) return 0;
  const cli::CommandLine line = cli::parseCommandLine(argc, argv, {});
  cli::rejectUnknownOptions(line, {"--dds-domain",
                                   "--rate-hz",
                                   "--duration-s",
                                   "--case",
                                   "--robot-ids",
                                   "--sensor-id",
                                   "--robot",
                                   "--sensor-position-mm",
                                   "--sensor-orientation-wxyz",
                                   "--perturb-mm",
                                   "--perturb-deg",
                                   "--noise-mm",
                                   "--noise-deg",
                                   "--noise",
                                   "--position-noise-mm",
                                   "--orientation-noise-deg",
                                   "--true-case",
                                   "--seed",
                                   "--dropout-s",
                                   "--igtl-listen",
                                   "--igtl-port-file"});
  if (!line.command.empty()) throw cli::UsageError{"unexpected argument \"" + line.command + "\""};
  const int domain = cli::parseCount("--dds-domain", line.option("--dds-domain").value_or("0"), 0, 232);
  const double rate_hz = tool::positiveNumber(line, "--rate-hz", 40.0);
  const double duration_s = tool::positiveNumber(line, "--duration-s", 10.0, true);
  const CaseSpec spec = tool::loadSystemCase(line);
  const System system = System::build(spec);
  const std::vector<std::string> ids = tool::driverIds(line, spec);
  // The robot as it really is: the solve and the sensor's truth.
  const CaseSpec true_spec = line.has("--true-case") ? loadCaseFile(*line.option("--true-case")) : spec;
  const System truth = System::build(true_spec);
  if (truth.robots().size() != system.robots().size())
    throw cli::UsageError{"--true-case: " + std::to_string(truth.robots().size()) + " robots, --case has " +
                          std::to_string(system.robots().size())};
  for (size_t r = 0; r < truth.robots().size(); ++r)
    if (truth.robots()[r].name != system.robots()[r].name)
      throw cli::UsageError{"--true-case: robot " + std::to_string(r) + " is \"" + truth.robots()[r].name +
                            "\", --case has \"" + system.robots()[r].name + "\""};
  const std::string sensor_id = line.option("--sensor-id").value_or("tip");
  int robot = 0;
  if (auto name = line.option("--robot")) {
    robot = system.robotIndex(*name);
    if (robot < 0) throw cli::UsageError{"--robot: \"" + *name + "\" is not a robot of the case"};
  }
  Transform on_tip;
  on_tip.p = vectorOption(line, "--sensor-position-mm", Vec3::Zero());
  if (auto text = line.option("--sensor-orientation-wxyz")) {
    const std::vector<double> v = cli::parseNumbers("--sensor-orientation-wxyz", *text, 4, "W,X,Y,Z");
    on_tip.R = Quat(v[0], v[1], v[2], v[3]).normalized().toRotationMatrix();
  }
  // The tracker frame in the world: poses go out in the tracker's own frame.
  Transform world_from_tracker;
  trueTracker(true_spec, system.robots()[robot].name, &on_tip, &world_from_tracker);
  Transform perturb;
  perturb.p =
      vectorOption(line, "--perturb-mm", line.has("--true-case") ? Vec3::Zero() : Vec3(0.5, 0.0, 0.0));
  const double perturb_deg =
      line.has("--perturb-deg") ? cli::parseNumbers("--perturb-deg", *line.option("--perturb-deg"), 1, "A")[0]
                                : 0.0;
  perturb.R = so3Exp(Vec3(perturb_deg * M_PI / 180.0, 0.0, 0.0));
  const Noise noise = noiseOptions(line);
  const int seed = cli::parseCount("--seed", line.option("--seed").value_or("1"), 0, 1 << 30);
  double dropout_from = -1.0, dropout_to = -1.0;
  if (auto text = line.option("--dropout-s")) {
    const size_t colon = text->find(':');
    if (colon == std::string::npos) throw cli::UsageError{"--dropout-s: \"" + *text + "\" is not FROM:TO"};
    dropout_from = cli::parseNumbers("--dropout-s", text->substr(0, colon), 1, "FROM")[0];
    dropout_to = cli::parseNumbers("--dropout-s", text->substr(colon + 1), 1, "TO")[0];
  }

  std::unique_ptr<IgtlServer> igtl_server;
  if (auto port = line.option("--igtl-listen")) {
    igtl_server = std::make_unique<IgtlServer>(cli::parseCount("--igtl-listen", *port, 0, 65535));
    if (auto file = line.option("--igtl-port-file")) {
      const std::string temp = *file + ".tmp";
      std::ofstream(temp) << igtl_server->port() << "\n";
      std::rename(temp.c_str(), file->c_str());
    }
  }
  igtl::TransformMessage::Pointer transform = igtl::TransformMessage::New();
  transform->SetDeviceName(sensor_id.c_str());

  // The newest actuation per robot, from the drivers.
  std::mutex mutex;
  std::vector<Actuation> latest = system.nominalActuation();
  std::vector<int64_t> latest_ns(latest.size(), 0);
  std::vector<char> has(latest.size(), 0);

  tool::stopOnSignals();
  const dds::Participant participant(static_cast<dds_domainid_t>(domain));
  const dds::Topic actuator_topic(participant, ccr_ActuatorState_desc, dds::kActuatorTopic);
  const dds::Topic tracker_topic(participant, ccr_TrackerPose_desc, dds::kTrackerTopic);
  const dds::Writer<ccr_TrackerPose> writer(participant, tracker_topic, dds::trackerQos());
  dds::Reader<ccr_ActuatorState> reader(participant, actuator_topic, dds::actuatorQos());
  reader.listen([&] {
    std::lock_guard<std::mutex> lock(mutex);
    reader.takeEach(
        [&](const ccr_ActuatorState& s, const dds_sample_info_t&) {
          for (size_t r = 0; r < ids.size(); ++r)
            if (s.robot_id && ids[r] == s.robot_id) {
              latest[r] = {s.insertion_mm, s.rotation_rad, s.curvature_per_mm};
              latest_ns[r] = s.source_timestamp_ns;
              has[r] = 1;
            }
        },
        1 << 20);
  });

  std::cerr << "ccr-sim-tracker: domain " << domain << ", sensor \"" << sensor_id << "\" on "
            << system.robots()[robot].name << "'s tip, " << rate_hz << " Hz, perturbation "
            << perturb.p.norm() << " mm / " << perturb_deg << " deg, noise " << noise.per_axis_mm << " mm / "
            << noise.per_axis_deg << " deg per axis" << std::endl;
  std::mt19937_64 random(static_cast<uint64_t>(seed));
  std::normal_distribution<double> normal(0.0, 1.0);
  Workspace ws(truth);
  SolverState warm;
  std::vector<Actuation> q;
  using Clock = std::chrono::steady_clock;
  const Clock::time_point start = Clock::now();
  const auto period =
      std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / rate_hz));
  uint64_t sequence = 0, published = 0;
  for (Clock::time_point tick = start; !tool::g_stop; tick += period) {
    const double t = std::chrono::duration<double>(tick - start).count();
    if (duration_s > 0 && t > duration_s) break;
    std::this_thread::sleep_until(tick);
    int64_t stamp = 0;
    {
      std::lock_guard<std::mutex> lock(mutex);
      bool all = true;
      for (char h : has) all = all && h;
      if (!all) continue;
      q = latest;
      for (int64_t ns : latest_ns) stamp = std::max(stamp, ns);
    }
    // The robot follows its branch, as the bridge's model does.
    const WarmThenCold answer =
        solveWarmThenCold(truth, q, true_spec.solver, ws, warm.valid() ? &warm : nullptr);
    if (!answer.summary.converged) continue;  // no measurement of a shape the model cannot give
    ws.saveState(warm);
    const PoseResult tip = tipPose(truth, ws, robot);
    Transform sensor;
    sensor.R = tip.orientation.toRotationMatrix();
    sensor.p = tip.position_mm;
    sensor = world_from_tracker.inverse() * sensor * on_tip * perturb;
    const Vec3 p = sensor.p + noise.per_axis_mm * Vec3(normal(random), normal(random), normal(random));
    const Mat3 R = sensor.R * so3Exp(noise.per_axis_deg * M_PI / 180.0 *
                                     Vec3(normal(random), normal(random), normal(random)));
    const Quat o(R);
    ccr_TrackerPose s{};
    s.sensor_id = const_cast<char*>(sensor_id.c_str());
    for (int k = 0; k < 3; ++k) s.position_mm[k] = p[k];
    s.orientation_wxyz[0] = o.w();
    s.orientation_wxyz[1] = o.x();
    s.orientation_wxyz[2] = o.y();
    s.orientation_wxyz[3] = o.z();
    s.rms_error_mm = noise.per_axis_mm * std::sqrt(3.0);
    s.visible = !(t >= dropout_from && t < dropout_to);
    s.timestamp_ns = stamp;
    s.sequence_number = ++sequence;
    if (igtl_server) {
      if (!s.visible) continue;
      igtl::Matrix4x4 m;
      igtl::IdentityMatrix(m);
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) m[i][j] = static_cast<float>(R(i, j));
        m[i][3] = static_cast<float>(p[i]);
      }
      transform->SetMatrix(m);
      igtl::TimeStamp::Pointer ts = igtl::TimeStamp::New();
      ts->SetTime(static_cast<igtlUint32>(stamp / 1'000'000'000),
                  static_cast<igtlUint32>(stamp % 1'000'000'000));
      transform->SetTimeStamp(ts);
      transform->Pack();
      igtl_server->send(*transform);
      ++published;
    } else if (writer.write(s) == DDS_RETCODE_OK) {
      ++published;
    }
  }
  writer.waitForAcks(DDS_MSECS(500));
  std::cerr << "ccr-sim-tracker: " << published << " samples published" << std::endl;
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return ccr::tool::guarded("ccr-sim-tracker", [&] { return run(argc, argv); });
}
