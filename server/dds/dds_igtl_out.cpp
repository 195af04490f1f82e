#include "dds/dds_igtl_out.hpp"

#include <fcntl.h>
#include <igtlPolyDataMessage.h>
#include <igtlTransformMessage.h>
#include <netdb.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <memory>

namespace ccr::server {
namespace {

int64_t steadyNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

void setStamp(igtl::MessageBase& message, int64_t stamp_ns) {
  igtl::TimeStamp::Pointer stamp = igtl::TimeStamp::New();
  stamp->SetTime(static_cast<igtlUint32>(stamp_ns / 1'000'000'000),
                 static_cast<igtlUint32>(stamp_ns % 1'000'000'000));
  message.SetTimeStamp(stamp);
}

/// A TCP connection of our own (libopenigtlink's ClientSocket blocks in
/// connect and send without end, and the sender must stop promptly): a
/// connect and every send bounded in time, the stop flag seen every 100 ms.
class Connection {
 public:
  Connection(const std::string& host, int port, const bool& stop, std::mutex& mutex)
      : stop_(stop), mutex_(mutex) {
    addrinfo hints{};
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    addrinfo* found = nullptr;
    if (::getaddrinfo(host.c_str(), std::to_string(port).c_str(), &hints, &found) != 0) return;
    for (addrinfo* a = found; a != nullptr && fd_ < 0; a = a->ai_next) {
      const int fd = ::socket(a->ai_family, a->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, a->ai_protocol);
      if (fd < 0) continue;
      // A bounded send buffer (no autotuning): what a slow receiver has
      // not read stays a fraction of a second of shapes, so newest wins
      // also on the wire and a stalled one is noticed within kSendTimeoutMs.
      const int send_buffer = 32 * 1024;
      ::setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &send_buffer, sizeof send_buffer);
      if (::connect(fd, a->ai_addr, a->ai_addrlen) == 0 || (errno == EINPROGRESS && waitWritable(fd, 1000))) {
        int error = 0;
        socklen_t length = sizeof error;
        ::getsockopt(fd, SOL_SOCKET, SO_ERROR, &error, &length);
        if (error == 0) {
          fd_ = fd;
          break;
        }
      }
      ::close(fd);
    }
    ::freeaddrinfo(found);
  }
  ~Connection() {
    if (fd_ >= 0) ::close(fd_);
  }
  bool connected() const { return fd_ >= 0; }
  /// All of `data`, or false: the peer went away, or took nothing for
  /// `stall_ms`, or the sender stops.
  bool send(const void* data, size_t length, int stall_ms) {
    const char* at = static_cast<const char*>(data);
    int idle_ms = 0;
    while (length > 0) {
      const ssize_t n = ::send(fd_, at, length, MSG_NOSIGNAL);
      if (n > 0) {
        at += n;
        length -= static_cast<size_t>(n);
        idle_ms = 0;
        continue;
      }
      if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) return false;
      if (stopping() || idle_ms >= stall_ms) return false;
      waitWritable(fd_, 100);
      idle_ms += 100;
    }
    return true;
  }

 private:
  bool stopping() {
    std::lock_guard<std::mutex> lock(mutex_);
    return stop_;
  }
  static bool waitWritable(int fd, int ms) {
    pollfd p{fd, POLLOUT, 0};
    return ::poll(&p, 1, ms) == 1;
  }
  int fd_ = -1;
  const bool& stop_;
  std::mutex& mutex_;
};

bool sendTransform(Connection& socket, const std::string& name, const PoseResult& pose, int64_t stamp_ns,
                   int stall_ms) {
  igtl::TransformMessage::Pointer message = igtl::TransformMessage::New();
  message->SetDeviceName(name.c_str());
  const Mat3 R = pose.orientation.normalized().toRotationMatrix();
  igtl::Matrix4x4 m;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) m[i][j] = static_cast<float>(R(i, j));
    m[i][3] = static_cast<float>(pose.position_mm[i]);
  }
  m[3][0] = m[3][1] = m[3][2] = 0.0f;
  m[3][3] = 1.0f;
  message->SetMatrix(m);
  setStamp(*message, stamp_ns);
  message->Pack();
  return socket.send(message->GetPackPointer(), message->GetPackSize(), stall_ms);
}

bool sendPolyline(Connection& socket, const std::string& name, const std::vector<Vec3>& points_mm,
                  const std::vector<float>& diameters_mm, int64_t stamp_ns, int stall_ms) {
  igtl::PolyDataMessage::Pointer message = igtl::PolyDataMessage::New();
  message->SetDeviceName(name.c_str());
  igtl::PolyDataPointArray::Pointer points = igtl::PolyDataPointArray::New();
  for (const Vec3& p : points_mm)
    points->AddPoint(static_cast<igtlFloat32>(p.x()), static_cast<igtlFloat32>(p.y()),
                     static_cast<igtlFloat32>(p.z()));
  message->SetPoints(points);
  igtl::PolyDataCellArray::Pointer lines = igtl::PolyDataCellArray::New();
  std::vector<igtlUint32> line(points_mm.size());
  for (size_t k = 0; k < line.size(); ++k) line[k] = static_cast<igtlUint32>(k);
  lines->AddCell(static_cast<int>(line.size()), line.data());
  message->SetLines(lines);
  igtl::PolyDataAttribute::Pointer diameter = igtl::PolyDataAttribute::New();
  diameter->SetType(igtl::PolyDataAttribute::POINT_SCALAR);
  diameter->SetName("diameter_mm");
  diameter->SetSize(static_cast<igtlUint32>(diameters_mm.size()));
  std::vector<igtlFloat32> values(diameters_mm.begin(), diameters_mm.end());
  diameter->SetData(values.data());
  message->AddAttribute(diameter);
  setStamp(*message, stamp_ns);
  message->Pack();
  return socket.send(message->GetPackPointer(), message->GetPackSize(), stall_ms);
}

}  // namespace

std::string igtlNameProblem(const std::string& system_id, const System& system) {
  auto check = [&](const std::string& leaf) -> std::string {
    const std::string name = system_id + "/" + leaf;
    if (name.size() <= kIgtlDeviceNameMax) return {};
    return "OpenIGTLink device name \"" + name + "\" is " + std::to_string(name.size()) +
           " characters; the format allows " + std::to_string(kIgtlDeviceNameMax) +
           " (shorten the system id or the name)";
  };
  for (const Robot& robot : system.robots())
    if (std::string problem = check(robot.name); !problem.empty()) return problem;
  for (const Object& object : system.objects())
    if (std::string problem = check(object.name); !problem.empty()) return problem;
  return {};
}

void fillIgtlShape(const System& system, const Solution& solution, int64_t stamp_ns,
                   double default_diameter_mm, IgtlShape& out) {
  out.stamp_ns = stamp_ns;
  const size_t robots = std::min(system.robots().size(), solution.robots.size());
  out.points_mm.resize(robots);
  out.diameters_mm.resize(robots);
  out.tips.resize(robots);
  for (size_t r = 0; r < robots; ++r) {
    const Robot& robot = system.robots()[r];
    const std::vector<ShapeSample>& shape = solution.robots[r].shape;
    const double insertion_mm = shape.empty() ? 0.0 : shape.back().s_mm - robot.distal_length_mm;
    out.points_mm[r].resize(shape.size());
    out.diameters_mm[r].resize(shape.size());
    for (size_t k = 0; k < shape.size(); ++k) {
      out.points_mm[r][k] = shape[k].position_mm;
      // The segment a sample lies in (a sample on a joint: the proximal one).
      size_t segment = 0;
      double end = insertion_mm;
      while (segment + 1 < robot.segments.size() && shape[k].s_mm > end + 1e-9)
        end += robot.segments[++segment].length_mm;
      const double d = robot.segments[segment].outer_diameter_mm;
      out.diameters_mm[r][k] = static_cast<float>(d > 0.0 ? d : default_diameter_mm);
    }
    out.tips[r] = solution.robots[r].tip;
  }
  out.objects.resize(solution.objects.size());
  for (size_t o = 0; o < solution.objects.size(); ++o) out.objects[o] = solution.objects[o].pose;
}

IgtlShapeSender::IgtlShapeSender(std::string host, int port, double rate_hz,
                                 std::vector<std::pair<std::string, const System*>> systems, Log log,
                                 int retry_ms)
    : host_(std::move(host)),
      port_(port),
      period_ns_(static_cast<int64_t>(1e9 / rate_hz)),
      systems_(std::move(systems)),
      log_(std::move(log)),
      retry_ms_(retry_ms),
      slots_(systems_.size()),
      pending_(systems_.size(), 0) {
  thread_ = std::thread([this] { run(); });
}

IgtlShapeSender::~IgtlShapeSender() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void IgtlShapeSender::offer(int index, const IgtlShape& shape) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (pending_[static_cast<size_t>(index)]) replaced_.fetch_add(1, std::memory_order_relaxed);
    slots_[static_cast<size_t>(index)] = shape;  // reuses the slot's buffers
    pending_[static_cast<size_t>(index)] = 1;
  }
  wake_.notify_one();
}

void IgtlShapeSender::run() {
  const std::string where = host_ + ":" + std::to_string(port_);
  bool reported_down = false;
  std::vector<int64_t> last_sent(systems_.size(), 0);
  IgtlShape shape;  // the one being sent, outside the lock
  std::unique_lock<std::mutex> lock(mutex_);
  while (!stop_) {
    lock.unlock();
    auto socket = std::make_unique<Connection>(host_, port_, stop_, mutex_);
    const bool connected = socket->connected();
    lock.lock();
    if (!connected) {
      if (!reported_down)
        log_("OpenIGTLink out " + where + ": cannot connect; retrying every " + std::to_string(retry_ms_) +
             " ms");
      reported_down = true;
      wake_.wait_for(lock, std::chrono::milliseconds(retry_ms_), [this] { return stop_; });
      continue;
    }
    log_("OpenIGTLink out " + where + ": connected");
    reported_down = false;
    bool lost = false;
    while (!stop_ && !lost) {
      // The next system due: pending and its period since the last send passed.
      const int64_t now = steadyNs();
      int64_t wait_ns = 100'000'000;
      int due = -1;
      for (size_t i = 0; i < systems_.size(); ++i) {
        if (!pending_[i]) continue;
        const int64_t next = last_sent[i] + period_ns_;
        if (next <= now) {
          due = static_cast<int>(i);
          break;
        }
        wait_ns = std::min(wait_ns, next - now);
      }
      if (due < 0) {
        wake_.wait_for(lock, std::chrono::nanoseconds(wait_ns));
        continue;
      }
      std::swap(shape, slots_[static_cast<size_t>(due)]);
      pending_[static_cast<size_t>(due)] = 0;
      last_sent[static_cast<size_t>(due)] = now;
      lock.unlock();
      const std::string& id = systems_[static_cast<size_t>(due)].first;
      const System& system = *systems_[static_cast<size_t>(due)].second;
      bool ok = true;
      for (size_t r = 0; ok && r < shape.points_mm.size(); ++r) {
        const std::string name = id + "/" + system.robots()[r].name;
        ok = sendPolyline(*socket, name, shape.points_mm[r], shape.diameters_mm[r], shape.stamp_ns,
                          kSendTimeoutMs) &&
             sendTransform(*socket, name, shape.tips[r], shape.stamp_ns, kSendTimeoutMs);
      }
      for (size_t o = 0; ok && o < shape.objects.size() && o < system.objects().size(); ++o)
        ok = sendTransform(*socket, id + "/" + system.objects()[o].name, shape.objects[o], shape.stamp_ns,
                           kSendTimeoutMs);
      if (ok) sent_.fetch_add(1, std::memory_order_relaxed);
      lock.lock();
      lost = !ok;
    }
    lock.unlock();
    socket.reset();
    lock.lock();
    if (lost && !stop_)
      log_("OpenIGTLink out " + where + ": the receiver went away or read nothing for " +
           std::to_string(kSendTimeoutMs) + " ms; reconnecting");
  }
}

}  // namespace ccr::server
