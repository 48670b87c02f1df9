#include "cli/logging.h"

#include "runtime/input_error.h"

#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>

namespace tessera::cli {

void setup_logging(int rank, const std::string& level_name) {
    spdlog::level::level_enum level = spdlog::level::from_str(level_name);
    if (level == spdlog::level::off && level_name != "off") {
        throw InputError(fmt::format(
            "--log-level {}; expected trace, debug, info, warn, error or off", level_name));
    }
    if (rank != 0 && level < spdlog::level::warn) level = spdlog::level::warn;
    auto sink = std::make_shared<spdlog::sinks::stderr_sink_mt>();
    sink->set_pattern(fmt::format("[%H:%M:%S.%e] [rank {}] [%n] [%l] %v", rank));
    for (const char* name : {"runtime", "render", "composite", "cli"}) {
        spdlog::drop(name);
        auto logger = std::make_shared<spdlog::logger>(name, sink);
        logger->set_level(level);
        logger->flush_on(spdlog::level::warn);
        spdlog::register_logger(logger);
    }
}

}  // namespace tessera::cli
