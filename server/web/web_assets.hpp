// The web view's files, compiled into ccrd at build time (server/CMakeLists.txt
// writes web_assets.cpp: each file an .incbin of client/web/ or of three.js as
// client/web/package-lock.json pins it). Compiled in rather than installed to a
// data directory: one binary is the whole service (a copied or containerised
// ccrd serves its page, `cmake --install` has nothing more to place, and the
// page always matches the server's protocol), for about 2.2 MB of rodata.
#pragma once

#include <cstddef>
#include <string_view>

namespace ccr::server::web {

struct Asset {
  const char* path;          ///< URL path, e.g. "/vendor/three.module.js"
  const char* content_type;  ///< with charset for text
  const char* begin;
  const char* end;
  size_t size() const { return static_cast<size_t>(end - begin); }
};

/// The asset served at `path` ("/" is "/index.html"), or null.
const Asset* findAsset(std::string_view path);

}  // namespace ccr::server::web
