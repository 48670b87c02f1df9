#pragma once
// Module loggers. Library code looks its logger up by name and gets a null logger when the
// application registered none, so the library never writes to stdout/stderr by itself (DIY's
// log.hpp). cli/ registers the real loggers with its sinks and pattern.

#include <spdlog/spdlog.h>

#include <memory>
#include <string>

namespace tessera {

// Returns the logger registered under `name` ("runtime", "render", "composite", "cli"), or a
// shared null logger. Thread-safe.
std::shared_ptr<spdlog::logger> logger(const std::string& name);

}  // namespace tessera
