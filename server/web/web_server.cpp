#include "web/web_server.hpp"

#include <boost/asio/ip/address.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/http/span_body.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <iostream>
#include <optional>
#include <thread>

#include "ccr/case_io.hpp"
#include "ccr/v1/ccr.pb.h"
#include "web/web_assets.hpp"
#include "web/web_live.hpp"
#include "web/web_protocol.hpp"

namespace ccr::server {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;

namespace web {

void log(const std::string& line) { std::cerr << "ccrd: http: " << line << std::endl; }

class WsSession;
class HttpSession;

}  // namespace web
using web::HttpSession;
using web::log;
using web::WsSession;

struct WebServer::Impl : std::enable_shared_from_this<WebServer::Impl> {
  Impl(const WebOptions& o, SystemRegistry& r, const Engine& e, net::thread_pool& p, bool l)
      : options(o), registry(r), engine(e), pool(p), live(l) {
    limits.max_shape_points = o.max_shape_points;
  }

  WebOptions options;
  SystemRegistry& registry;
  const Engine& engine;
  net::thread_pool& pool;
  bool live;
  RequestLimits limits;

  net::io_context ioc{1};
  tcp::acceptor acceptor{ioc};
  net::steady_timer tick{ioc};
  web::LiveState live_state;
  std::thread thread;

  // --- the web thread's alone ---
  std::vector<std::weak_ptr<WsSession>> sessions;
  std::vector<std::weak_ptr<HttpSession>> http_sessions;
  uint64_t sent_version = ~uint64_t{0};
  uint64_t frame_sequence = 0;
  bool stopping = false;

  void accept();
  void onTick();
  void shutdown();
  size_t openSessions();
};

namespace web {

/// Builds a v1::Case of a system id and an actuation: the gRPC Solve's own
/// input, so that resolveProblem checks it exactly as it checks a client's.
v1::Case caseOf(const web::SolveRequest& request) {
  v1::Case c;
  c.set_system_id(request.system);
  c.set_shape_points(request.shape_points);
  for (const Actuation& q : request.actuation) {
    v1::Actuation* a = c.add_actuation();
    a->set_insertion_mm(q.insertion_mm);
    a->set_rotation_rad(q.rotation_rad);
    a->set_curvature_per_mm(q.curvature_per_mm);
  }
  return c;
}

class WsSession : public std::enable_shared_from_this<WsSession> {
 public:
  WsSession(tcp::socket socket, std::shared_ptr<WebServer::Impl> server)
      : ws_(std::move(socket)), server_(std::move(server)) {
    peer_ = endpointText();
  }

  void start(http::request<http::string_body> request) {
    beast::error_code ec;
    auto& socket = beast::get_lowest_layer(ws_).socket();
    // A small send buffer: what a stalled page holds in the kernel is
    // bounded, and a stall shows as an unfinished write within a frame or two.
    socket.set_option(net::socket_base::send_buffer_size(server_->options.socket_send_bytes), ec);
    socket.set_option(tcp::no_delay(true), ec);
    beast::get_lowest_layer(ws_).expires_never();  // the WebSocket's own timeouts from here on
    ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
    ws_.read_message_max(64 * 1024);
    ws_.async_accept(request, [self = shared_from_this()](beast::error_code error) {
      if (error) return self->fail("WebSocket handshake", error);
      self->open_ = true;
      self->queueReply(std::make_shared<const std::string>(web::helloMessage(
          self->server_->registry.registered(), self->server_->live, self->server_->options.live_rate_hz)));
      self->read();
    });
  }

  /// The newest live frame (web thread): replaces one still waiting.
  void offerLive(const std::shared_ptr<const std::string>& frame) {
    if (!open_ || closed_) return;
    live_waiting_ = frame;
    writeNext();
  }

  /// Drops the page if its last write has been stuck too long.
  void checkStall(Clock::time_point now) {
    if (!closed_ && writing_ &&
        now - write_started_ > std::chrono::duration<double>(server_->options.stall_limit_s))
      drop("has not read for " + web::jsonNumber(server_->options.stall_limit_s) + " s");
  }

  bool closed() const { return closed_; }

  void close() {
    if (closed_) return;
    closed_ = true;
    cancel_.store(true);
    beast::error_code ec;
    beast::get_lowest_layer(ws_).socket().shutdown(tcp::socket::shutdown_both, ec);
    beast::get_lowest_layer(ws_).socket().close(ec);
  }

 private:
  std::string endpointText() {
    beast::error_code ec;
    const tcp::endpoint e = beast::get_lowest_layer(ws_).socket().remote_endpoint(ec);
    return ec ? "?" : e.address().to_string() + ":" + std::to_string(e.port());
  }

  void fail(const char* what, const beast::error_code& ec) {
    if (!closed_ && ec != websocket::error::closed && ec != net::error::operation_aborted &&
        ec != net::error::eof && ec != net::error::connection_reset)
      log("page " + peer_ + ": " + what + ": " + ec.message());
    close();
  }

  void drop(const std::string& why) {
    log("page " + peer_ + " dropped: " + why + " (a slow page is never waited for)");
    close();
  }

  void read() {
    ws_.async_read(in_, [self = shared_from_this()](beast::error_code ec, size_t) {
      if (ec) return self->fail("read", ec);
      const bool text = self->ws_.got_text();
      std::string message = beast::buffers_to_string(self->in_.data());
      self->in_.consume(self->in_.size());
      if (!text)
        self->queueReply(std::make_shared<const std::string>(
            web::errorMessage(std::nullopt, "", "binary messages are not understood; send JSON text")));
      else
        self->handle(message);
      if (!self->closed_) self->read();
    });
  }

  void handle(const std::string& text) {
    std::optional<int64_t> id;
    try {
      web::SolveRequest request = web::parseSolveRequest(text, &id);
      // The limits and the system as the gRPC Solve checks them; only then
      // is anything queued, so a bad message changes nothing.
      Problem problem = resolveProblem(caseOf(request), server_->registry, server_->limits);
      Job job{std::move(request), std::move(problem)};
      if (solving_) {
        if (waiting_)
          queueReply(std::make_shared<const std::string>(web::supersededMessage(waiting_->request.id)));
        waiting_ = std::move(job);
      } else {
        solve(std::move(job));
      }
    } catch (const web::BadMessage& e) {
      queueReply(std::make_shared<const std::string>(web::errorMessage(id, e.field, e.what())));
    } catch (const InvalidInput& e) {
      queueReply(std::make_shared<const std::string>(web::errorMessage(id, e.error().path, e.what())));
    } catch (const SystemNotFound& e) {
      queueReply(std::make_shared<const std::string>(web::errorMessage(id, "system", e.what())));
    }
  }

  struct Job {
    web::SolveRequest request;
    Problem problem;
  };

  void solve(Job job) {
    solving_ = true;
    auto self = shared_from_this();
    net::post(server_->pool, [self, job = std::move(job)]() {
      std::string answer;
      try {
        const Clock::time_point start = Clock::now();
        const Problem& p = job.problem;
        const SolveRun run = self->server_->engine.solve(p, &self->cancel_, start + std::chrono::seconds(30),
                                                         SolveMode::kColdEquivalent);
        if (run.summary.termination == Termination::kCancelled) {
          answer = web::errorMessage(job.request.id, "", "the solve was stopped (page closed, or over 30 s)");
        } else {
          const Solution solution =
              extractSolution(*p.system->system, p.q, p.options, *run.workspace, p.shape_points);
          answer =
              web::solutionMessage(job.request, solutionToJson(solution), run.warm_started,
                                   std::chrono::duration<double, std::micro>(Clock::now() - start).count());
        }
      } catch (const std::exception& e) {
        answer = web::errorMessage(job.request.id, "", std::string("the solve failed: ") + e.what());
      }
      net::post(self->server_->ioc, [self, text = std::make_shared<const std::string>(std::move(answer))]() {
        self->solving_ = false;
        self->queueReply(text);
        if (self->waiting_ && !self->closed_) {
          Job next = std::move(*self->waiting_);
          self->waiting_.reset();
          self->solve(std::move(next));
        }
      });
    });
  }

  void queueReply(std::shared_ptr<const std::string> text) {
    if (closed_) return;
    if (replies_.size() >= server_->options.max_replies)
      return drop("over " + std::to_string(server_->options.max_replies) + " answers unread");
    replies_.push_back(std::move(text));
    writeNext();
  }

  void writeNext() {
    if (writing_ || closed_ || !open_) return;
    if (!replies_.empty()) {
      writing_ = std::move(replies_.front());
      replies_.pop_front();
    } else if (live_waiting_) {
      writing_ = std::move(live_waiting_);
      live_waiting_.reset();
    } else {
      return;
    }
    write_started_ = Clock::now();
    ws_.text(true);
    ws_.async_write(net::buffer(*writing_), [self = shared_from_this()](beast::error_code ec, size_t) {
      self->writing_.reset();
      if (ec) return self->fail("write", ec);
      self->writeNext();
    });
  }

  websocket::stream<beast::tcp_stream> ws_;
  std::shared_ptr<WebServer::Impl> server_;
  std::string peer_;
  beast::flat_buffer in_;
  bool open_ = false, closed_ = false;
  std::shared_ptr<const std::string> writing_, live_waiting_;
  std::deque<std::shared_ptr<const std::string>> replies_;
  Clock::time_point write_started_;
  bool solving_ = false;
  std::optional<Job> waiting_;
  std::atomic<bool> cancel_{false};
};

class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(tcp::socket socket, std::shared_ptr<WebServer::Impl> server)
      : stream_(std::move(socket)), server_(std::move(server)) {}

  void read() {
    parser_.emplace();
    parser_->header_limit(16 * 1024);
    parser_->body_limit(16 * 1024);
    stream_.expires_after(std::chrono::seconds(30));
    http::async_read(stream_, buffer_, *parser_, [self = shared_from_this()](beast::error_code ec, size_t) {
      if (ec) return self->close();
      self->handle(self->parser_->release());
    });
  }

 private:
  void handle(http::request<http::string_body> request) {
    const std::string target(request.target());
    const std::string path = target.substr(0, target.find('?'));
    if (path == "/ws") {
      if (!websocket::is_upgrade(request))
        return respond(request, http::status::bad_request, "/ws is the view's WebSocket: connect with one\n");
      // Another site's page in the same browser must not drive this ccrd:
      // a browser's WebSocket names its page's origin, which must be ours.
      const auto origin = request.find(http::field::origin);
      const auto host = request.find(http::field::host);
      if (origin != request.end() &&
          (host == request.end() || origin->value() != "http://" + std::string(host->value())))
        return respond(request, http::status::forbidden,
                       "a WebSocket from origin " + std::string(origin->value()) + " is not this view's\n");
      if (server_->openSessions() >= server_->options.max_connections)
        return respond(request, http::status::service_unavailable,
                       "too many views open (" + std::to_string(server_->options.max_connections) + ")\n");
      auto session = std::make_shared<WsSession>(stream_.release_socket(), server_);
      server_->sessions.push_back(session);
      session->start(std::move(request));
      return;
    }
    if (request.method() != http::verb::get && request.method() != http::verb::head)
      return respond(request, http::status::method_not_allowed, "only GET and HEAD\n");
    const web::Asset* asset = web::findAsset(path);
    if (!asset) return respond(request, http::status::not_found, "no such file: " + path + "\n");
    auto response =
        std::make_shared<http::response<http::span_body<const char>>>(http::status::ok, request.version());
    response->set(http::field::server, "ccrd");
    response->set(http::field::content_type, asset->content_type);
    response->set(http::field::cache_control, "no-cache");
    response->set("X-Content-Type-Options", "nosniff");
    response->body() = http::span_body<const char>::value_type(asset->begin, asset->size());
    response->keep_alive(request.keep_alive());
    response->prepare_payload();
    if (request.method() == http::verb::head) response->body() = {};
    send(response);
  }

  void respond(const http::request<http::string_body>& request, http::status status,
               const std::string& text) {
    auto response = std::make_shared<http::response<http::string_body>>(status, request.version());
    response->set(http::field::server, "ccrd");
    response->set(http::field::content_type, "text/plain; charset=utf-8");
    if (status == http::status::method_not_allowed) response->set(http::field::allow, "GET, HEAD");
    response->body() = text;
    response->keep_alive(request.keep_alive());
    response->prepare_payload();
    send(response);
  }

  template <class Response>
  void send(const std::shared_ptr<Response>& response) {
    http::async_write(stream_, *response,
                      [self = shared_from_this(), response](beast::error_code ec, size_t) {
                        if (ec || !response->keep_alive()) return self->close();
                        self->read();
                      });
  }

  void close() {
    beast::error_code ec;
    stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
  }

 public:
  /// ccrd stops: the connection goes at once (web thread).
  void abort() {
    beast::error_code ec;
    stream_.socket().close(ec);
  }

 private:
  beast::tcp_stream stream_;
  std::shared_ptr<WebServer::Impl> server_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
};

}  // namespace web

size_t WebServer::Impl::openSessions() {
  size_t open = 0;
  for (const auto& weak : sessions)
    if (auto s = weak.lock(); s && !s->closed()) ++open;
  return open;
}

void WebServer::Impl::accept() {
  acceptor.async_accept([self = shared_from_this()](beast::error_code ec, tcp::socket socket) {
    if (self->stopping) return;
    if (!ec) {
      auto session = std::make_shared<HttpSession>(std::move(socket), self);
      self->http_sessions.erase(
          std::remove_if(self->http_sessions.begin(), self->http_sessions.end(),
                         [](const std::weak_ptr<HttpSession>& w) { return w.expired(); }),
          self->http_sessions.end());
      self->http_sessions.push_back(session);
      session->read();
    }
    self->accept();
  });
}

void WebServer::Impl::onTick() {
  if (stopping) return;
  const Clock::time_point now = Clock::now();
  // Forget the pages that are gone.
  sessions.erase(std::remove_if(sessions.begin(), sessions.end(),
                                [](const std::weak_ptr<WsSession>& w) {
                                  auto s = w.lock();
                                  return !s || s->closed();
                                }),
                 sessions.end());
  for (const auto& weak : sessions)
    if (auto s = weak.lock()) s->checkStall(now);
  const uint64_t version = live_state.version();
  if (version != sent_version && !sessions.empty()) {
    sent_version = version;
    const auto frame = std::make_shared<const std::string>(live_state.frame(++frame_sequence));
    for (const auto& weak : sessions)
      if (auto s = weak.lock()) s->offerLive(frame);
  }
  // The next tick one period after this one's due time, but never less than
  // half a period from now: a late tick does not make a burst of frames
  // (the rate stays at most live_rate_hz, 1.5x for one tick).
  const auto period =
      std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / options.live_rate_hz));
  tick.expires_at(std::max(tick.expiry() + period, now + period / 2));
  tick.async_wait([self = shared_from_this()](beast::error_code ec) {
    if (!ec) self->onTick();
  });
}

WebServer::WebServer(const tcp::endpoint& endpoint, const WebOptions& options, SystemRegistry& registry,
                     const Engine& engine, net::thread_pool& pool, bool live)
    : impl_(std::make_shared<Impl>(options, registry, engine, pool, live)) {
  if (!(options.live_rate_hz >= 1.0 && options.live_rate_hz <= 60.0))
    throw ConfigError("web view: live rate " + web::jsonNumber(options.live_rate_hz) + " Hz is not in 1..60");
  beast::error_code ec;
  const std::string where = endpoint.address().to_string() + ":" + std::to_string(endpoint.port());
  impl_->acceptor.open(endpoint.protocol(), ec);
  if (!ec) impl_->acceptor.set_option(net::socket_base::reuse_address(true), ec);
  if (!ec) impl_->acceptor.bind(endpoint, ec);
  if (!ec) impl_->acceptor.listen(net::socket_base::max_listen_connections, ec);
  if (ec) throw ConfigError("--http " + where + ": cannot listen there (" + ec.message() + ")");
  if (!endpoint.address().is_loopback())
    log("warning: the web view on " + where +
        " is not loopback; it has no login, so whoever reaches it sees the robots and can ask for solves");
  impl_->accept();
  impl_->tick.expires_after(std::chrono::milliseconds(0));
  impl_->tick.async_wait([self = impl_](beast::error_code e) {
    if (!e) self->onTick();
  });
  impl_->thread = std::thread([self = impl_] { self->ioc.run(); });
}

WebServer::~WebServer() {
  stop();
  // The answers of slider solves that finished on the pool after stop()
  // (ccrd joins the pool first): run them now, so that they release their
  // connections.
  impl_->ioc.restart();
  impl_->ioc.poll();
}

int WebServer::port() const { return impl_->acceptor.local_endpoint().port(); }

BridgeListener* WebServer::listener() { return &impl_->live_state; }

void WebServer::Impl::shutdown() {
  stopping = true;
  beast::error_code ec;
  acceptor.close(ec);
  tick.cancel();
  for (const auto& weak : sessions)
    if (auto s = weak.lock()) s->close();
  for (const auto& weak : http_sessions)
    if (auto s = weak.lock()) s->abort();
  sessions.clear();
  http_sessions.clear();
}

void WebServer::stop() {
  if (!impl_->thread.joinable()) return;
  net::post(impl_->ioc, [self = impl_] { self->shutdown(); });
  // Every connection is closed: the thread's run() returns once their
  // handlers have run out.
  impl_->thread.join();
}

tcp::endpoint parseHttpAddress(const std::string& address) {
  auto bad = [&](const std::string& why) -> tcp::endpoint {
    throw ConfigError("--http: \"" + address + "\" " + why +
                      " (give PORT for 127.0.0.1:PORT, or IP:PORT, e.g. 127.0.0.1:8080)");
  };
  std::string host = "127.0.0.1", port_text = address;
  const size_t colon = address.rfind(':');
  if (colon != std::string::npos) {
    host = address.substr(0, colon);
    port_text = address.substr(colon + 1);
    if (host.size() >= 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  }
  if (port_text.empty() || port_text.find_first_not_of("0123456789") != std::string::npos ||
      port_text.size() > 5 || std::atoi(port_text.c_str()) > 65535)
    return bad("has no port number 0..65535");
  beast::error_code ec;
  const net::ip::address ip = net::ip::make_address(host, ec);
  if (ec) return bad("is not a numeric IP address and port");
  return tcp::endpoint(ip, static_cast<unsigned short>(std::atoi(port_text.c_str())));
}

std::string takeHttpFlag(int* argc, char** argv) {
  std::string value;
  int out = 1;
  for (int i = 1; i < *argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--http") {
      if (i + 1 >= *argc || std::string(argv[i + 1]).rfind("--", 0) == 0)
        throw ConfigError("--http: needs an address (PORT, or IP:PORT such as 127.0.0.1:8080)");
      value = argv[++i];
      if (value.empty())
        throw ConfigError("--http: needs an address (PORT, or IP:PORT such as 127.0.0.1:8080)");
      continue;
    }
    if (arg.rfind("--http=", 0) == 0) {
      value = arg.substr(7);
      if (value.empty())
        throw ConfigError("--http: needs an address (PORT, or IP:PORT such as 127.0.0.1:8080)");
      continue;
    }
    argv[out++] = argv[i];
  }
  *argc = out;
  argv[out] = nullptr;
  return value;
}

std::string httpHelpText() {
  return "\n"
         "web view (docs/live.md)\n"
         "  --http [IP:]PORT              serve the 3-D view at http://IP:PORT/ (default off; PORT alone\n"
         "                                means 127.0.0.1:PORT, port 0 picks one; it has no login, so\n"
         "                                keep it on loopback): live shapes from --dds, slider solves\n";
}

}  // namespace ccr::server
