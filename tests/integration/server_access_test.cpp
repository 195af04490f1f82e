// Who may do what on a real ccrd (docs/server.md): bytes that are not
// a method's request message get INVALID_ARGUMENT naming the message (gRPC's
// own handlers answer a bare UNIMPLEMENTED, or end a stream as if the client
// had closed it); RegisterSystem's limits (per client, per description, all
// descriptions together) give clear errors and change nothing; under mutual
// TLS only allow-listed client certificates may register, while the rest of
// the API stays open to every authenticated client.
#include <grpcpp/generic/generic_stub.h>

#include <future>
#include <regex>
#include <string>

#include "server_harness.hpp"

namespace ccr::test {
namespace {

grpc::ByteBuffer bytesOf(const std::string& text) {
  grpc::Slice slice(text);
  return grpc::ByteBuffer(&slice, 1);
}

std::string textOf(const grpc::ByteBuffer& bytes) {
  std::vector<grpc::Slice> slices;
  EXPECT_TRUE(bytes.Dump(&slices).ok());
  std::string text;
  for (const grpc::Slice& s : slices) text.append(reinterpret_cast<const char*>(s.begin()), s.size());
  return text;
}

/// Field 1, length-delimited, with a length varint that never ends: no
/// protobuf message parses from these bytes.
const std::string kNotAMessage = "\x0a\xff\xff\xff";

/// A call of any method with raw request messages (a streaming one gets
/// them in order, then the end of the client's side): its status and the
/// response messages it got.
struct RawCall {
  grpc::Status status;
  std::vector<std::string> responses;
};

RawCall callRaw(const std::shared_ptr<grpc::Channel>& channel, const std::string& method,
                const std::vector<std::string>& requests) {
  grpc::GenericStub stub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() +
                       std::chrono::seconds(static_cast<int>(60 * slowdown())));
  grpc::CompletionQueue cq;
  auto call = stub.PrepareCall(&context, "/ccr.v1.ModelService/" + method, &cq);
  RawCall result;
  // One operation at a time: each waits for its own tag.
  auto step = [&cq](void* tag) {
    void* got = nullptr;
    bool ok = false;
    EXPECT_TRUE(cq.Next(&got, &ok));
    EXPECT_EQ(got, tag);
    return ok;
  };
  int tag = 0;
  call->StartCall(&tag);
  if (step(&tag)) {
    for (const std::string& request : requests) {
      call->Write(bytesOf(request), &tag);
      if (!step(&tag)) break;
    }
    call->WritesDone(&tag);
    step(&tag);
    for (;;) {
      grpc::ByteBuffer response;
      call->Read(&response, &tag);
      if (!step(&tag)) break;
      result.responses.push_back(textOf(response));
    }
  }
  call->Finish(&result.status, &tag);
  step(&tag);
  cq.Shutdown();
  void* ignored;
  bool ok;
  while (cq.Next(&ignored, &ok)) {
  }
  return result;
}

TEST_F(ServerTest, BytesThatAreNotTheRequestMessageGetInvalidArgumentNamingIt) {
  Ccrd ccrd(dir_, {});
  ASSERT_TRUE(ccrd.ok());
  Client client(ccrd.clientOptions());
  const std::vector<std::pair<std::string, std::string>> methods = {
      {"Solve", "ccr.v1.Case"},
      {"Jacobian", "ccr.v1.JacobianRequest"},
      {"InverseKinematics", "ccr.v1.IkRequest"},
      {"Workspace", "ccr.v1.WorkspaceRequest"},
      {"Dexterity", "ccr.v1.DexterityRequest"},
      {"RegisterSystem", "ccr.v1.RegisterSystemRequest"},
      {"ListSystems", "ccr.v1.ListSystemsRequest"},
      {"SolveStream", "ccr.v1.Case"}};
  for (const auto& [method, message] : methods) {
    const RawCall call = callRaw(client.channel(), method, {kNotAMessage});
    EXPECT_EQ(call.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << method;
    EXPECT_NE(call.status.error_message().find("4 bytes do not parse as " + message), std::string::npos)
        << method << ": " << call.status.error_message();
    EXPECT_TRUE(call.responses.empty()) << method;
  }

  // A stream answers its good messages and stops at the first bad one, saying which
  // (two good ones first: the second result reuses the stream's buffers).
  v1::Case good;
  good.set_system_id("default");
  const std::string good_bytes = good.SerializeAsString();
  const RawCall stream =
      callRaw(client.channel(), "SolveStream", {good_bytes, good_bytes, kNotAMessage, good_bytes});
  EXPECT_EQ(stream.status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(stream.status.error_message().find("message 3 of the stream"), std::string::npos)
      << stream.status.error_message();
  ASSERT_EQ(stream.responses.size(), 2u);
  for (const std::string& response : stream.responses) {
    v1::SolveResult result;
    ASSERT_TRUE(result.ParseFromString(response));
    EXPECT_TRUE(result.converged());
  }

  // Good bytes through the same raw path are answered as the typed client's.
  const RawCall raw_solve = callRaw(client.channel(), "Solve", {good_bytes});
  ASSERT_TRUE(raw_solve.status.ok()) << raw_solve.status.error_message();
  ASSERT_EQ(raw_solve.responses.size(), 1u);
  v1::SolveResult raw_result, typed_result;
  ASSERT_TRUE(raw_result.ParseFromString(raw_solve.responses[0]));
  ASSERT_TRUE(client.solve(good, &typed_result).ok());
  expectSameEquilibrium(typed_result, raw_result, 1e-9, "raw and typed Solve");

  // Nothing changed: the server serves on, with its one system.
  v1::ListSystemsResponse systems;
  ASSERT_TRUE(client.listSystems(&systems).ok());
  EXPECT_EQ(systems.systems_size(), 1);
}

/// The byte count an error message gives ("... is 1234 bytes ...").
long long bytesIn(const std::string& message) {
  std::smatch m;
  if (!std::regex_search(message, m, std::regex("is ([0-9]+) bytes"))) return -1;
  return std::stoll(m[1]);
}

TEST_F(ServerTest, RegistrationLimitsGiveClearErrorsAndChangeNothing) {
  const v1::Case paper = caseMessage("paper-supportive.json");
  const v1::Case weld = caseMessage("public-weld-3d.json");
  const v1::Case comanip = caseMessage("public-comanip.json");
  long long paper_bytes = 0;
  {  // One description over --max-system-bytes: INVALID_ARGUMENT with both sizes.
    Ccrd ccrd(dir_, {"--max-system-bytes", "64"}, "small");
    ASSERT_TRUE(ccrd.ok());
    Client client(ccrd.clientOptions());
    v1::SystemInfo info;
    const grpc::Status status = client.registerSystem("paper", paper, &info);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(status.error_message().find("system: its description is"), std::string::npos)
        << status.error_message();
    EXPECT_NE(status.error_message().find("limit of 64 for one system (--max-system-bytes)"),
              std::string::npos)
        << status.error_message();
    paper_bytes = bytesIn(status.error_message());
    EXPECT_GT(paper_bytes, 64);
    v1::ListSystemsResponse systems;
    ASSERT_TRUE(client.listSystems(&systems).ok());
    EXPECT_EQ(systems.systems_size(), 1);  // the default only
  }
  ASSERT_GT(paper_bytes, 0);
  {  // Per client: its third system is refused, naming the client; the others may go on.
    Ccrd ccrd(dir_, {"--max-systems-per-client", "2"}, "per-client");
    ASSERT_TRUE(ccrd.ok());
    Client client(ccrd.clientOptions());
    v1::SystemInfo info;
    ASSERT_TRUE(client.registerSystem("a", paper, &info).ok());
    ASSERT_TRUE(client.registerSystem("b", weld, &info).ok());
    const grpc::Status third = client.registerSystem("c", comanip, &info);
    EXPECT_EQ(third.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_NE(third.error_message().find("client addr:127.0.0.1 holds its limit of 2 registered systems"),
              std::string::npos)
        << third.error_message();
    // The same description under the same id again is no new system.
    EXPECT_TRUE(client.registerSystem("a", paper, &info).ok());
    v1::ListSystemsResponse systems;
    ASSERT_TRUE(client.listSystems(&systems).ok());
    EXPECT_EQ(systems.systems_size(), 3);  // default, a, b
    v1::Case by_id;
    by_id.set_system_id("c");
    v1::SolveResult result;
    EXPECT_EQ(client.solve(by_id, &result).error_code(), grpc::StatusCode::NOT_FOUND);
  }
  {  // All descriptions together: room for one paper pair, not two.
    const std::string one = std::to_string(paper_bytes), one_and_a_half = std::to_string(paper_bytes * 3 / 2);
    Ccrd ccrd(dir_, {"--max-system-bytes", one, "--max-registered-bytes", one_and_a_half}, "bytes");
    ASSERT_TRUE(ccrd.ok());
    Client client(ccrd.clientOptions());
    v1::SystemInfo info;
    ASSERT_TRUE(client.registerSystem("first", paper, &info).ok());
    const grpc::Status second = client.registerSystem("second", paper, &info);
    EXPECT_EQ(second.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
    EXPECT_NE(second.error_message().find("(--max-registered-bytes)"), std::string::npos)
        << second.error_message();
    v1::ListSystemsResponse systems;
    ASSERT_TRUE(client.listSystems(&systems).ok());
    EXPECT_EQ(systems.systems_size(), 2);  // default, first
  }
  // The limits' own bad values and the allow-list without mTLS are refused at start.
  const ProgramRun zero = runProgram(dir_, {CCRD_BIN, "--max-systems-per-client", "0"});
  EXPECT_EQ(zero.status, 2);
  EXPECT_NE(zero.err.find("--max-systems-per-client: 0 is below 1"), std::string::npos) << zero.err;
  const ProgramRun no_tls = runProgram(dir_, {CCRD_BIN, "--register-client", "planner"});
  EXPECT_EQ(no_tls.status, 2);
  EXPECT_NE(no_tls.err.find("needs mutual TLS"), std::string::npos) << no_tls.err;
}

TEST_F(ServerTest, UnderMutualTlsOnlyAllowListedCertificatesRegister) {
  if (!fs::exists("/usr/bin/openssl")) GTEST_SKIP() << "no /usr/bin/openssl to make a certificate";
  makeCertificate(dir_, "server", "localhost");
  makeCertificate(dir_, "planner", "ccr-planner");
  makeCertificate(dir_, "viewer", "ccr-viewer");
  // Both client certificates are self-signed: the CA file trusts both.
  writeFile(dir_ / "clients.pem", readFile(dir_ / "planner.pem") + readFile(dir_ / "viewer.pem"));
  Ccrd ccrd(dir_,
            {"--tls-cert", (dir_ / "server.pem").string(), "--tls-key", (dir_ / "server.key").string(),
             "--tls-client-ca", (dir_ / "clients.pem").string(), "--register-client", "ccr-planner",
             "--max-systems-per-client", "1"},
            "mtls");
  ASSERT_TRUE(ccrd.ok());
  auto as = [&](const std::string& who) {
    ClientOptions options = ccrd.clientOptions();
    options.tls_ca_file = (dir_ / "server.pem").string();
    options.tls_cert_file = (dir_ / (who + ".pem")).string();
    options.tls_key_file = (dir_ / (who + ".key")).string();
    return options;
  };
  Client planner(as("planner")), viewer(as("viewer"));
  const v1::Case paper = caseMessage("paper-supportive.json");
  v1::SystemInfo info;
  ASSERT_TRUE(planner.registerSystem("planned", paper, &info).ok());
  // Per client is per certificate now.
  const grpc::Status planner_second =
      planner.registerSystem("again", caseMessage("public-weld-3d.json"), &info);
  EXPECT_EQ(planner_second.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(planner_second.error_message().find("client cn:ccr-planner holds its limit of 1"),
            std::string::npos)
      << planner_second.error_message();

  const grpc::Status refused = viewer.registerSystem("viewed", paper, &info);
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::PERMISSION_DENIED);
  EXPECT_NE(refused.error_message().find("(cn:ccr-viewer) is not on ccrd's register allow-list"),
            std::string::npos)
      << refused.error_message();
  // The rest of the API is the viewer's too, the planner's system included.
  v1::Case by_id;
  by_id.set_system_id("planned");
  v1::SolveResult result;
  ASSERT_TRUE(viewer.solve(by_id, &result).ok());
  EXPECT_TRUE(result.converged());
  v1::ListSystemsResponse systems;
  ASSERT_TRUE(viewer.listSystems(&systems).ok());
  EXPECT_EQ(systems.systems_size(), 2);  // default, planned
}

}  // namespace
}  // namespace ccr::test
