#include "runtime/log.h"

#include <spdlog/sinks/null_sink.h>

namespace tessera {

std::shared_ptr<spdlog::logger> logger(const std::string& name) {
    if (auto found = spdlog::get(name)) return found;
    static const auto null_logger =
        std::make_shared<spdlog::logger>("null", std::make_shared<spdlog::sinks::null_sink_mt>());
    return null_logger;
}

}  // namespace tessera
