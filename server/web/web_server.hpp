// ccrd's web view (docs/live.md, `--http 127.0.0.1:PORT`): one HTTP/1.1 server
// (Boost.Beast on Boost.Asio) serving the page and its assets, compiled into
// ccrd (web_assets.hpp), and a WebSocket at /ws per page:
//  - live: the DDS bridge's newest shapes, tracker poses, model errors and
//    states (LiveState), one frame per tick of WebOptions::live_rate_hz and only when
//    something changed; per connection one frame waits at most, replaced by
//    a newer one (newest wins);
//  - slider solves: a page's "solve" is validated on the web thread, solved on
//    ccrd's worker pool by the gRPC service's own Engine in its
//    cold-equivalent mode (the answer of `ccr solve` for that actuation), one
//    at a time per page (a newer request supersedes a waiting one).
// A page that does not read is dropped, never waited for: its replies are
// bounded (WebOptions::max_replies) and a write that has not finished within
// WebOptions::stall_limit_s closes it. One thread runs all of it; nothing here is shared with the
// bridge's worker but LiveState's pointer swap.
#pragma once

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/thread_pool.hpp>
#include <memory>
#include <string>

#include "config/config.hpp"
#include "engine/engine.hpp"
#include "engine/systems.hpp"

namespace ccr::server {

class BridgeListener;

/// `--http ADDRESS`: "PORT" (loopback, 127.0.0.1), "IPv4:PORT" or "[IPv6]:PORT";
/// port 0 picks a free one. Throws ConfigError naming the flag.
boost::asio::ip::tcp::endpoint parseHttpAddress(const std::string& address);

/// Takes `--http ADDRESS` / `--http=ADDRESS` out of the command line
/// (ccrd's other flags are config.proto's); "" if not given. Throws
/// ConfigError when it has no value.
std::string takeHttpFlag(int* argc, char** argv);

/// The --http lines of ccrd --help.
std::string httpHelpText();

struct WebOptions {
  double live_rate_hz = 30.0;     ///< live frames per second at most (30..60 is what a browser needs)
  size_t max_connections = 32;    ///< WebSockets at once; more get HTTP 503
  size_t max_replies = 16;        ///< answers waiting to be written per page; more: the page is dropped
  double stall_limit_s = 5.0;     ///< a write to a page unfinished this long: the page is dropped
  int socket_send_bytes = 65536;  ///< SO_SNDBUF of a page's socket: bounds what a stalled page holds
  int max_shape_points = 2000;    ///< ccrd's --max-shape-points
};

class WebServer {
 public:
  /// Binds and starts serving (its own thread). Throws ConfigError when the
  /// address cannot be bound.
  WebServer(const boost::asio::ip::tcp::endpoint& endpoint, const WebOptions& options,
            SystemRegistry& registry, const Engine& engine, boost::asio::thread_pool& pool, bool live);
  ~WebServer();
  WebServer(const WebServer&) = delete;
  WebServer& operator=(const WebServer&) = delete;

  /// The bound port (the one picked for port 0).
  int port() const;
  /// What the DDS bridge calls (DdsBridge::setListener); outlives stop().
  BridgeListener* listener();
  /// Closes every connection and stops the thread; slider solves already on
  /// the pool still finish there (their answers are dropped).
  void stop();

  struct Impl;

 private:
  std::shared_ptr<Impl> impl_;
};

}  // namespace ccr::server
