#include "dds/dds_igtl.hpp"

#include <igtlClientSocket.h>
#include <igtlMessageHeader.h>
#include <igtlTransformMessage.h>

#include <chrono>
#include <cstring>

namespace ccr::server {
namespace {

/// Reads exactly `length` bytes: `length`; 0 when the server closed (or on
/// stop); -1 when the receive timeout passed before any byte came.
int receiveAll(igtl::ClientSocket& socket, void* data, int length, const std::atomic<bool>& stop) {
  char* at = static_cast<char*>(data);
  int done = 0;
  while (done < length) {
    if (stop) return 0;
    const int n = socket.Receive(at + done, length - done, 0);
    if (n == 0) return 0;
    if (n < 0) {
      if (done == 0) return -1;
      continue;  // part of a message came: wait for the rest
    }
    done += n;
  }
  return done;
}

}  // namespace

IgtlTrackerClient::IgtlTrackerClient(std::string host, int port, Sink sink, Log log, int retry_ms)
    : host_(std::move(host)), port_(port), sink_(std::move(sink)), log_(std::move(log)), retry_ms_(retry_ms) {
  thread_ = std::thread([this] { run(); });
}

IgtlTrackerClient::~IgtlTrackerClient() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

void IgtlTrackerClient::run() {
  const std::string where = host_ + ":" + std::to_string(port_);
  bool reported_down = false;
  while (!stop_) {
    igtl::ClientSocket::Pointer socket = igtl::ClientSocket::New();
    if (socket->ConnectToServer(host_.c_str(), port_) != 0) {
      if (!reported_down)
        log_("OpenIGTLink " + where + ": cannot connect; retrying every " + std::to_string(retry_ms_) +
             " ms");
      reported_down = true;
      std::this_thread::sleep_for(std::chrono::milliseconds(retry_ms_));
      continue;
    }
    log_("OpenIGTLink " + where + ": connected");
    reported_down = false;
    // A receive timeout, so that the stop flag is seen within it.
    socket->SetReceiveTimeout(100);
    igtl::MessageHeader::Pointer header = igtl::MessageHeader::New();
    igtl::TransformMessage::Pointer transform = igtl::TransformMessage::New();
    while (!stop_) {
      header->InitPack();
      const int got = receiveAll(*socket, header->GetPackPointer(), header->GetPackSize(), stop_);
      if (got == -1) continue;  // the timeout: nothing came
      if (got == 0) break;      // the server went away
      header->Unpack();
      if (std::strcmp(header->GetDeviceType(), "TRANSFORM") != 0) {
        socket->Skip(header->GetBodySizeToRead(), 1);
        continue;
      }
      transform->SetMessageHeader(header);
      transform->AllocatePack();
      if (receiveAll(*socket, transform->GetPackBodyPointer(), transform->GetPackBodySize(), stop_) !=
          transform->GetPackBodySize())
        break;
      if (!(transform->Unpack(1) & igtl::MessageHeader::UNPACK_BODY)) continue;  // CRC mismatch: dropped
      igtl::Matrix4x4 m;
      transform->GetMatrix(m);
      Mat3 R;
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) R(i, j) = m[i][j];
      const Vec3 p(m[0][3], m[1][3], m[2][3]);
      igtlUint32 sec = 0, nanosec = 0;
      igtl::TimeStamp::Pointer stamp = igtl::TimeStamp::New();
      transform->GetTimeStamp(stamp);
      stamp->GetTimeStamp(&sec, &nanosec);
      // Orthonormalise: a float matrix is orthogonal to about 1e-7 only.
      sink_(transform->GetDeviceName(), p, Quat(R).normalized(),
            static_cast<int64_t>(sec) * 1'000'000'000 + static_cast<int64_t>(nanosec));
    }
    socket->CloseSocket();
    if (!stop_) log_("OpenIGTLink " + where + ": connection lost; reconnecting");
  }
}

}  // namespace ccr::server
