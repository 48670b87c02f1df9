// Fuzz target: NRRD files, attached (.nrrd) and detached headers (render/nrrd_volume.h).
#include "render/nrrd_volume.h"
#include "tests/fuzz/fuzz_volume.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    return tessera::fuzz::fuzz_volume_file(data, size, "input.nrrd", [](const std::string& path) {
        return std::make_shared<tessera::render::NrrdVolume>(path);
    });
}
