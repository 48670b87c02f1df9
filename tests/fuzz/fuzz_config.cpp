// Fuzz target: the TOML config and --set overrides (cli/config.h). The input is a config file,
// optionally followed by a line "#--set" and one override per line. A config either loads or is
// refused with InputError; one that loads must give a finite camera for every frame it
// renders and an effective config (to_json) that serializes.

#include "cli/config.h"
#include "runtime/input_error.h"
#include "tests/fuzz/fuzz_util.h"

#include <cmath>
#include <cstdlib>
#include <string>
#include <vector>

namespace {

bool finite(const tessera::render::Vec3& v) {
    return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    using namespace tessera;
    const std::string input(reinterpret_cast<const char*>(data), size);
    const std::string marker = "#--set\n";
    const std::size_t split = input.find(marker);
    const std::string file = input.substr(0, split);
    std::vector<std::string> sets;
    if (split != std::string::npos) {
        std::size_t at = split + marker.size();
        while (at <= input.size()) {
            const std::size_t end = input.find('\n', at);
            sets.push_back(
                input.substr(at, end == std::string::npos ? std::string::npos : end - at));
            if (end == std::string::npos) break;
            at = end + 1;
        }
    }
    const std::string path = fuzz::write_input(
        "config.toml", reinterpret_cast<const std::uint8_t*>(file.data()), file.size());
    try {
        const cli::Config config = cli::load_config(path, sets);
        (void)cli::to_json(config);
        (void)cli::frame_settings(config);
        const int frames = config.orbit ? config.orbit->frames : 1;
        // Every frame up to 64, then a sample of the rest (an orbit may have millions).
        const int stride = frames <= 64 ? 1 : frames / 64;
        for (int f = 0; f < frames; f += stride) {
            const render::Camera camera =
                config.orbit ? render::orbit_camera(config.camera, *config.orbit, f)
                             : config.camera;
            const render::CameraView view(camera, config.width, config.height);
            if (!finite(view.eye()) || !finite(view.forward())) std::abort();
        }
    } catch (const InputError&) {
    }
    return 0;
}
