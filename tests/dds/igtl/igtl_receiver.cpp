// An OpenIGTLink receiver for the --igtl-out tests (tests/dds/igtl_out_test.cpp),
// standing in for 3D Slicer's OpenIGTLinkIF server: it listens on 127.0.0.1
// (its own socket: igtl::ServerSocket binds every interface) and reads the
// messages with libopenigtlink's own header and message classes, CRC checked.
//
//   ccr-test-igtl-receiver --port-file FILE --out FILE.jsonl
//                          [--close-after N] [--stall-after N]
//
// Every POLYDATA becomes a line {"connection", "device", "stamp_ns",
// "points": [[x, y, z], ...] (mm), "diameter_mm": [...]}, every TRANSFORM
// {"connection", "device", "type": "TRANSFORM", "position_mm"}. --close-after
// N: close the first connection after N POLYDATA (the sender must connect
// again). --stall-after N: after N POLYDATA stop reading, keep the
// connection open (a receive buffer of 4 kB fills at once), until killed.
#include <arpa/inet.h>
#include <igtlMessageHeader.h>
#include <igtlPolyDataMessage.h>
#include <igtlTransformMessage.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

namespace {

bool readAll(int fd, void* data, size_t length) {
  char* at = static_cast<char*>(data);
  while (length > 0) {
    const ssize_t n = ::recv(fd, at, length, 0);
    if (n <= 0) return false;
    at += n;
    length -= static_cast<size_t>(n);
  }
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  std::string port_file, out_file;
  long close_after = -1, stall_after = -1;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string flag = argv[i];
    if (flag == "--port-file")
      port_file = argv[i + 1];
    else if (flag == "--out")
      out_file = argv[i + 1];
    else if (flag == "--close-after")
      close_after = std::atol(argv[i + 1]);
    else if (flag == "--stall-after")
      stall_after = std::atol(argv[i + 1]);
    else {
      std::fprintf(stderr, "igtl_receiver: unknown flag %s\n", flag.c_str());
      return 2;
    }
  }
  if (port_file.empty() || out_file.empty()) {
    std::fprintf(stderr,
                 "usage: igtl_receiver --port-file FILE --out FILE [--close-after N] [--stall-after N]\n");
    return 2;
  }
  const int listen_fd = ::socket(AF_INET, SOCK_STREAM, 0);
  const int one = 1;
  ::setsockopt(listen_fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  if (stall_after >= 0) {
    // Small buffers (inherited by accepted sockets): a stalled reader fills them at once.
    const int small = 4096;
    ::setsockopt(listen_fd, SOL_SOCKET, SO_RCVBUF, &small, sizeof small);
  }
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::bind(listen_fd, reinterpret_cast<sockaddr*>(&address), sizeof address) != 0 ||
      ::listen(listen_fd, 4) != 0) {
    std::perror("igtl_receiver: listen on 127.0.0.1");
    return 1;
  }
  socklen_t length = sizeof address;
  ::getsockname(listen_fd, reinterpret_cast<sockaddr*>(&address), &length);
  {
    const std::string temp = port_file + ".tmp";
    std::ofstream(temp) << ntohs(address.sin_port) << "\n";
    std::rename(temp.c_str(), port_file.c_str());
  }
  std::ofstream out(out_file);
  long polydata = 0;
  for (int connection = 0;; ++connection) {
    const int fd = ::accept(listen_fd, nullptr, nullptr);
    if (fd < 0) return 1;
    igtl::MessageHeader::Pointer header = igtl::MessageHeader::New();
    while (true) {
      if (stall_after >= 0 && polydata >= stall_after) {
        // Stop reading; the connection stays open until we are killed.
        while (true) std::this_thread::sleep_for(std::chrono::seconds(1));
      }
      header->InitPack();
      if (!readAll(fd, header->GetPackPointer(), static_cast<size_t>(header->GetPackSize()))) break;
      header->Unpack();
      const std::string type = header->GetDeviceType();
      std::vector<char> body(static_cast<size_t>(header->GetBodySizeToRead()));
      if (!readAll(fd, body.data(), body.size())) break;
      igtlUint32 sec = 0, nanosec = 0;
      igtl::TimeStamp::Pointer stamp = igtl::TimeStamp::New();
      if (type == "POLYDATA") {
        igtl::PolyDataMessage::Pointer message = igtl::PolyDataMessage::New();
        message->SetMessageHeader(header);
        message->AllocatePack();
        std::memcpy(message->GetPackBodyPointer(), body.data(), body.size());
        if (!(message->Unpack(1) & igtl::MessageHeader::UNPACK_BODY)) {
          std::fprintf(stderr, "igtl_receiver: POLYDATA %s failed to unpack (CRC?)\n",
                       header->GetDeviceName());
          return 1;
        }
        message->GetTimeStamp(stamp);
        stamp->GetTimeStamp(&sec, &nanosec);
        out << "{\"connection\":" << connection << ",\"device\":\"" << message->GetDeviceName()
            << "\",\"type\":\"POLYDATA\",\"stamp_ns\":" << (int64_t{sec} * 1'000'000'000 + nanosec)
            << ",\"points\":[";
        igtl::PolyDataPointArray* points = message->GetPoints();
        const int n = points ? points->GetNumberOfPoints() : 0;
        char text[128];
        for (int k = 0; k < n; ++k) {
          igtlFloat32 p[3];
          points->GetPoint(static_cast<unsigned>(k), p);
          std::snprintf(text, sizeof text, "%s[%.9g,%.9g,%.9g]", k ? "," : "", p[0], p[1], p[2]);
          out << text;
        }
        out << "],\"lines\":" << (message->GetLines() ? message->GetLines()->GetNumberOfCells() : 0)
            << ",\"diameter_mm\":[";
        for (int a = 0; a < message->GetNumberOfAttributes(); ++a) {
          igtl::PolyDataAttribute* attribute = message->GetAttribute(static_cast<unsigned>(a));
          if (std::strcmp(attribute->GetName(), "diameter_mm") != 0) continue;
          std::vector<igtlFloat32> values(attribute->GetSize());
          attribute->GetData(values.data());
          for (size_t k = 0; k < values.size(); ++k) {
            std::snprintf(text, sizeof text, "%s%.9g", k ? "," : "", values[k]);
            out << text;
          }
        }
        out << "]}" << std::endl;
        ++polydata;
      } else if (type == "TRANSFORM") {
        igtl::TransformMessage::Pointer message = igtl::TransformMessage::New();
        message->SetMessageHeader(header);
        message->AllocatePack();
        std::memcpy(message->GetPackBodyPointer(), body.data(), body.size());
        if (!(message->Unpack(1) & igtl::MessageHeader::UNPACK_BODY)) {
          std::fprintf(stderr, "igtl_receiver: TRANSFORM %s failed to unpack (CRC?)\n",
                       header->GetDeviceName());
          return 1;
        }
        igtl::Matrix4x4 m;
        message->GetMatrix(m);
        char text[160];
        std::snprintf(text, sizeof text, "[%.9g,%.9g,%.9g]", m[0][3], m[1][3], m[2][3]);
        out << "{\"connection\":" << connection << ",\"device\":\"" << message->GetDeviceName()
            << "\",\"type\":\"TRANSFORM\",\"position_mm\":" << text << "}" << std::endl;
      }
      if (close_after >= 0 && connection == 0 && polydata >= close_after) break;
    }
    ::close(fd);
  }
}
