// Fuzz target: Tessera's bricked .tsb files (header, block table, stored ranges and blocks:
// render/bricked_volume.h).
#include "render/bricked_volume.h"
#include "tests/fuzz/fuzz_volume.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    return tessera::fuzz::fuzz_volume_file(data, size, "input.tsb", [](const std::string& path) {
        return std::make_shared<tessera::render::BrickedVolume>(path);
    });
}
